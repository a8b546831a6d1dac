"""Per-frame profile like the paper's Tables VI and VII: CPU ms, encode ms, draw calls, triangles, memory."""

from __future__ import annotations

import os
import resource
import time
from collections import deque
from dataclasses import dataclass

from ..contracts.frame import RenderStats

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_mb() -> float:
    """Resident memory now, MB (from /proc; the peak where /proc is missing)."""
    try:
        with open("/proc/self/statm", "rb") as fh:
            return int(fh.read().split()[1]) * _PAGE / 2**20
    except (OSError, IndexError, ValueError):
        return peak_rss_mb()


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class RateMeter:
    """Frames per second over a sliding window of the last completions."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._times: deque[float] = deque()

    def tick(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        self._times.append(now)
        while len(self._times) > 2 and now - self._times[0] > self.window_s:
            self._times.popleft()
        return self.rate

    @property
    def rate(self) -> float:
        if len(self._times) < 2:
            return 0.0
        span = self._times[-1] - self._times[0]
        return (len(self._times) - 1) / span if span > 0 else 0.0


@dataclass(frozen=True)
class FrameCost:
    """What producing one frame took."""

    cpu_ms: float  # pose to pixels in memory: FK, uploads, draw, read back
    encode_ms: float
    draw_calls: int
    triangles: int


def render_stats(game_id: str, frame: int, cost: FrameCost, fps: float, dropped: int, backend: str, *,
                 capped: int = 0) -> RenderStats:
    """``dropped``: poses the drawing could not keep up with; ``capped``: poses the watches' frame-rate cap left
    out (both running totals for the game)."""
    return RenderStats(
        game_id=game_id, frame=frame, cpu_ms=round(cost.cpu_ms, 3), encode_ms=round(cost.encode_ms, 3),
        draw_calls=cost.draw_calls, triangles=cost.triangles, rss_mb=round(rss_mb(), 1), fps=round(fps, 2),
        dropped=dropped, capped=capped, backend=backend,
    )
