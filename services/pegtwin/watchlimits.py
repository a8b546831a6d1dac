"""The numbers of watch heartbeats (``pegtwin.watch``): how long one keeps a game rendered, the highest
frame-rate cap one may ask for, and the cap the gateway asks for a frame client that names none.

Plain numbers with no imports: the command line's parser shows them as defaults, and building it must not
import pydantic or the bus (the contract :class:`pegtwin.contracts.frame.Watch` and
:mod:`pegtwin.bus.watch` take them from here).
"""

from __future__ import annotations

DEFAULT_WATCH_TTL_S = 5.0  # seconds a heartbeat keeps its game rendered when it names no ttl_s
MAX_WATCH_FPS = 240.0  # frames a second a watch may ask for at most (Watch.max_fps)
DEFAULT_FRAME_FPS = 30.0  # frames a second the gateway asks for a frame client that names no cap (--frame-fps)
