"""The numbers of watch heartbeats (``pegtwin.watch``): how long one keeps a game rendered, the highest
frame-rate cap one may ask for, and the cap the gateway asks for a frame client that names none; and the one
rule of a cap (:func:`due`), which the renderer applies to poses and the gateway to each MJPEG client's frames.

Plain numbers with no imports: the command line's parser shows them as defaults, and building it must not
import pydantic or the bus (the contract :class:`pegtwin.contracts.frame.Watch` and
:mod:`pegtwin.bus.watch` take them from here).
"""

from __future__ import annotations

DEFAULT_WATCH_TTL_S = 5.0  # seconds a heartbeat keeps its game rendered when it names no ttl_s
MAX_WATCH_FPS = 240.0  # frames a second a watch may ask for at most (Watch.max_fps)
DEFAULT_FRAME_FPS = 30.0  # frames a second the gateway asks for a frame client that names no cap (--frame-fps)
CAP_SLACK = 1e-3  # a sample this fraction of the cap's interval early still counts as due (t = frame / fps rounds)


def due(t: float, kept_t: float | None, cap: float | None) -> bool:
    """Whether a sample at ``t`` (seconds on the game's clock) is due under ``cap`` frames a second, when the
    latest one kept was at ``kept_t``: always with no cap or nothing kept yet, and when t goes back (a new run
    or a replay); else once 1/cap seconds of t have passed."""
    if cap is None or kept_t is None:
        return True
    elapsed = t - kept_t
    return elapsed < 0 or elapsed >= (1.0 - CAP_SLACK) / cap
