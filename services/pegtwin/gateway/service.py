"""Wires the gateway to the bus: game requests out, every game channel in.

The bus calls handlers on its own dispatch thread; this module decodes and
validates there (so a bad payload is dead-lettered without touching the web
loop) and hands each good message to the aiohttp loop with
``call_soon_threadsafe``. The web server runs on its own thread and loop, so
``attach`` returns at once like every other service's.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from aiohttp import web

from ..bus import Bus
from ..contracts import BoardCensus, DecodeError, GameRequest, decode, model_for
from ..contracts import topics as t
from ..loopthread import LoopThread
from .app import make_app
from .census import Census
from .hub import Hub
from .metrics import Metrics
from .ratelimit import DEFAULT_BURST, RateLimit, RateLimiter
from .state import Games

log = logging.getLogger("pegtwin.gateway")
DEFAULT_RATE_LIMIT = RateLimit(5.0, DEFAULT_BURST)  # game requests per client: 5 a second, 10 at once

SUBSCRIPTIONS = (
    f"{t.ROOT}/games/+/+",
    t.SCENE,
    t.CENSUS,
    t.service_status("+", "+"),
    t.dead_letter("+"),
)


class GatewayService:
    """The aiohttp server on a thread of its own, fed by a :class:`Bus`."""

    def __init__(self, bus: Bus, host: str = "127.0.0.1", port: int = 8080, *, max_games: int = 256,
                 census: Census | None = None, rate_limit: RateLimit | None = DEFAULT_RATE_LIMIT) -> None:
        self.bus = bus
        self.limiter = RateLimiter(rate_limit) if rate_limit is not None else None
        self.host = host
        self.port = port
        self.games = Games(max_games)
        self.metrics = Metrics()
        self.census = census or Census()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._web: LoopThread | None = None
        self.hub: Hub | None = None
        self._closing = False

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}"

    def start(self, timeout: float = 10.0) -> None:
        """Start serving, then subscribe (so no message arrives before the loop can take it)."""
        self._web = LoopThread("gateway-http", self._serve, self._shutdown)
        try:
            self._web.start(timeout)
        except TimeoutError:
            raise RuntimeError(f"gateway did not start listening on {self.host}:{self.port} in {timeout} s") from None
        except Exception as exc:
            raise RuntimeError(f"gateway cannot listen on {self.host}:{self.port}: {exc}") from exc
        self._loop = self._web.loop
        for topic_filter in SUBSCRIPTIONS:
            self.bus.subscribe_raw(topic_filter, self._on_raw)
        log.info("gateway serving %s", self.url)

    async def _serve(self) -> None:
        self.hub = Hub(self.games, self.metrics, self._publish_request)
        app = make_app(self.hub, self.census, lambda: self.bus.connected, lambda: self.bus.stats.dropped,
                       self.limiter)
        self._runner = web.AppRunner(app, handle_signals=False, access_log=None, shutdown_timeout=2.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port, reuse_address=True)
        await site.start()
        if self.port == 0:
            self.port = int(self._runner.addresses[0][1])

    async def _shutdown(self) -> None:
        if self._runner is not None:
            await self._runner.cleanup()
        pending = [task for task in asyncio.all_tasks() if task is not asyncio.current_task()]
        for task in pending:
            task.cancel()
        await asyncio.gather(*pending, return_exceptions=True)

    def _publish_request(self, request: GameRequest) -> None:
        self.bus.publish(t.REQUESTS_GAME, request)

    def _on_raw(self, topic: str, payload: bytes) -> None:
        """Bus thread: decode and check, then hand over to the web loop."""
        if not payload:
            return  # a cleared retained message
        loop, hub = self._loop, self.hub
        if loop is None or hub is None or self._closing:
            return
        channel = t.channel_for(topic)
        expected = model_for(channel.message) if channel else None
        try:
            msg = decode(payload, expected) if expected else decode(payload)
            game_id = t.game_id_of(topic)
            named = getattr(msg, "game_id", game_id)
            if game_id is not None and named != game_id:
                raise DecodeError(f"message of game {named!r} on a topic of game {game_id!r}")
        except DecodeError as exc:
            if channel is not None and channel.name == "deadletter":
                return  # never answer a bad dead letter with another
            self.bus.reject(topic, payload, str(exc))
            self._hand_over(loop, hub.count_invalid)
            return
        if isinstance(msg, BoardCensus):
            self._hand_over(loop, self.census.update, msg)
            return
        self._hand_over(loop, hub.deliver, topic, msg, payload)

    def _hand_over(self, loop: asyncio.AbstractEventLoop, fn: Callable[..., None], *args: object) -> None:
        try:
            loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:
            if not self._closing:  # the loop is gone only while closing
                raise

    def close(self) -> None:
        self._closing = True
        if self._web is not None:
            self._web.stop(10)


def attach(bus: Bus, host: str = "127.0.0.1", port: int = 8080, max_games: int = 256,
           rate_limit: RateLimit | None = DEFAULT_RATE_LIMIT) -> GatewayService:
    """Start the gateway on ``bus``; the returned object's ``close()`` stops it."""
    service = GatewayService(bus, host, port, max_games=max_games, rate_limit=rate_limit)
    service.start()
    return service
