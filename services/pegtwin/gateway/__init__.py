"""The gateway: HTTP and WebSocket front door of pegtwin, and the browser viewer it serves."""

from .service import GatewayService, attach

__all__ = ["GatewayService", "attach"]
