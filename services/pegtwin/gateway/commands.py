"""``pegtwin gateway``, ``pegtwin demo`` and ``pegtwin replay``."""

from __future__ import annotations

import argparse
import logging
import os

from ..cli import CliError
from ..runtime.serve import add_bus_args, serve
from .ratelimit import DEFAULT_BURST, DEFAULT_SPEC, parse_rate_limit

DEFAULT_PORT = 8080
log = logging.getLogger("pegtwin.gateway")


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port must be a number, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, got {port}")
    return port


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be greater than 0, got {text}")
    return value


def add_commands(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    g = sub.add_parser("gateway", help="serve the HTTP/WebSocket API and the browser viewer")
    add_bus_args(g)
    g.add_argument("--host", default=os.environ.get("PEGTWIN_GATEWAY_HOST", "127.0.0.1"),
                   help="address to listen on (env PEGTWIN_GATEWAY_HOST; 0.0.0.0 in a container)")
    g.add_argument("--port", type=_port, default=None,
                   help=f"port to listen on (env PEGTWIN_GATEWAY_PORT, default {DEFAULT_PORT})")
    g.add_argument("--max-games", type=int, default=256, help="games kept in memory for late joiners")
    g.add_argument("--rate-limit", default=os.environ.get("PEGTWIN_GATEWAY_RATE_LIMIT", DEFAULT_SPEC),
                   help=f"game requests (POST /api/games) per client address, e.g. 5/s, 300/min or off; "
                        f"more get 429 with Retry-After (env PEGTWIN_GATEWAY_RATE_LIMIT, default {DEFAULT_SPEC})")
    g.add_argument("--rate-burst", type=int, default=None,
                   help=f"game requests a client may send back to back (env PEGTWIN_GATEWAY_RATE_BURST, "
                        f"default {DEFAULT_BURST} or one second's worth, whichever is more)")
    g.add_argument("--discovery-prefix", default=os.environ.get("PEGTWIN_DISCOVERY_PREFIX", "homeassistant"),
                   help="Home Assistant MQTT discovery prefix (env PEGTWIN_DISCOVERY_PREFIX, default homeassistant)")
    g.add_argument("--no-discovery", action="store_true", help="publish no Home Assistant discovery configs")
    g.add_argument("--foxglove-port", default=None,
                   help="port of the live Foxglove WebSocket endpoint on --host, or off (env PEGTWIN_FOXGLOVE_PORT, "
                        "default 8765; when the default is taken the gateway runs without it)")
    g.set_defaults(handler=_gateway)

    d = sub.add_parser("demo", help="start a broker and every service, play a game live, write CSV, MP4, MCAP")
    what = d.add_mutually_exclusive_group()
    what.add_argument("--score", type=int, default=None, help="target number of pegs left (default 1)")
    what.add_argument("--board", default=None,
                      help="comma-separated occupied cells of a board to continue from, e.g. 10,17,24")
    d.add_argument("--out", default="pegtwin-demo", help="directory for game.csv, game.mp4, recording.mcap")
    d.add_argument("--no-browser", action="store_true", help="do not open the viewer in a browser")
    d.add_argument("--broker", default=None, help="mqtt://host:port; without it an embedded broker is started")
    d.add_argument("--port", type=_port, default=DEFAULT_PORT, help="gateway port (a free one when this is taken)")
    d.add_argument("--fps", type=int, default=30, help="pose and frame rate of the game (1..240)")
    d.add_argument("--fast", action="store_true", help="play as fast as possible instead of in real time")
    d.add_argument("--timeout", type=_positive, default=900.0, help="give up after this many seconds")
    d.add_argument("--video", choices=("auto", "stream", "render"), default="auto",
                   help="game.mp4 from the frames streamed live (quick), or rendered again from every recorded "
                        "pose with pegtwin render (every frame, slower); auto: stream in real time, render "
                        "with --fast (the live renderer skips poses that arrive faster than it draws)")
    d.set_defaults(handler=_demo)

    r = sub.add_parser("replay", help="publish a recording again at its original pace")
    r.add_argument("recording", help="an MCAP file written by pegtwin demo")
    add_bus_args(r, instance=False)
    r.add_argument("--speed", type=_positive, default=1.0, help="pace multiplier (2 = twice as fast)")
    r.add_argument("--as-game", default=None, help="publish under this game id instead of the recorded one")
    r.add_argument("--channels", default=None,
                   help="comma-separated channels to publish (default: scene and every game channel)")
    r.set_defaults(handler=_replay)


def _valid_prefix(prefix: str) -> bool:
    return bool(prefix) and not any(c in prefix for c in "+#\0") and not prefix.startswith("/")


def _gateway(args: argparse.Namespace) -> int:
    from ..bus import Bus
    from .service import GatewayService

    burst_env = os.environ.get("PEGTWIN_GATEWAY_RATE_BURST")
    if args.rate_burst is None and burst_env:
        try:
            args.rate_burst = int(burst_env)
        except ValueError:
            raise CliError(f"PEGTWIN_GATEWAY_RATE_BURST must be a whole number, not {burst_env!r}") from None
    try:
        rate_limit = parse_rate_limit(args.rate_limit, args.rate_burst)
    except ValueError as exc:
        raise CliError(f"--rate-limit: {exc}") from None

    fox_port, fox_explicit = _foxglove_port(args.foxglove_port)

    def attach(bus: Bus) -> GatewayService:
        from ..foxglove.live import FoxgloveEndpoint

        def service_with(endpoint: FoxgloveEndpoint | None) -> GatewayService:
            service = GatewayService(bus, args.host, args.port, max_games=args.max_games, rate_limit=rate_limit,
                                     foxglove=endpoint,
                                     discovery_prefix=None if args.no_discovery else args.discovery_prefix)
            service.start()
            return service

        endpoint = FoxgloveEndpoint(args.host, fox_port, max_games=args.max_games) if fox_port is not None else None
        try:
            return service_with(endpoint)
        except RuntimeError as exc:
            if endpoint is None or fox_explicit or "Foxglove" not in str(exc):
                raise CliError(str(exc), code=1) from None
            log.warning("%s; serving without it (pass --foxglove-port to choose another)", exc)
        try:
            return service_with(None)
        except RuntimeError as exc:
            raise CliError(str(exc), code=1) from None

    if args.max_games < 1:
        raise CliError("--max-games must be at least 1")
    if not args.no_discovery and not _valid_prefix(args.discovery_prefix):
        raise CliError(f"--discovery-prefix {args.discovery_prefix!r} must be a topic prefix without + or #")
    if args.port is None:
        env = os.environ.get("PEGTWIN_GATEWAY_PORT", str(DEFAULT_PORT))
        try:
            args.port = _port(env)
        except argparse.ArgumentTypeError as exc:
            raise CliError(f"PEGTWIN_GATEWAY_PORT: {exc}") from None
    return serve("gateway", args, attach)


def _foxglove_port(text: str | None) -> tuple[int | None, bool]:
    """The Foxglove endpoint's port (None: off) and whether it was chosen rather than defaulted."""
    from ..foxglove.live import DEFAULT_PORT as FOXGLOVE_PORT

    value = text if text is not None else os.environ.get("PEGTWIN_FOXGLOVE_PORT")
    if value is None:
        return FOXGLOVE_PORT, False
    if value.strip().lower() == "off":
        return None, True
    try:
        return _port(value), True
    except argparse.ArgumentTypeError as exc:
        raise CliError(f"--foxglove-port: {exc} (or off)") from None


def _demo(args: argparse.Namespace) -> int:
    from .demo import DemoOptions, run_demo

    return run_demo(DemoOptions.from_args(args))


def _replay(args: argparse.Namespace) -> int:
    from .replay import replay_command

    return replay_command(args)
