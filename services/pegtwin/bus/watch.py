"""Watch heartbeats: whoever wants a game's frames says so every ``ttl_s / 2`` seconds.

The renderer draws a game only while a ``pegtwin.watch`` on it is alive, so the gateway (while an MJPEG or
frame client is connected), ``pegtwin watch --frames``, ``pegtwin demo`` and any other client keep one
:class:`WatchHeartbeat` running for the games they show. A game added is announced at once, so its first frame
does not wait for the next beat; a game removed simply stops being announced and runs out after its TTL.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterable

from ..contracts import topics as t
from ..contracts.frame import DEFAULT_WATCH_TTL_S, Watch
from .client import Bus, BusError

log = logging.getLogger("pegtwin.bus.watch")


class WatchHeartbeat:
    """Sends a watch for each game in its set, at once when added and then every ``ttl_s / 2`` seconds."""

    def __init__(self, bus: Bus, games: Iterable[str] = (), *, ttl_s: float = DEFAULT_WATCH_TTL_S,
                 watcher: str = "") -> None:
        if ttl_s <= 0:
            raise ValueError(f"ttl_s must be positive, not {ttl_s}")
        self.bus = bus
        self.ttl_s = ttl_s
        self.watcher = watcher
        self.sent = 0  # heartbeats published
        self._lock = threading.Lock()
        self._games: dict[str, int] = {}  # game -> how many holders want it (the gateway counts its clients)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        for game_id in games:
            self.add(game_id, announce=False)

    def add(self, game_id: str, *, announce: bool = True) -> None:
        """One more holder wants ``game_id``'s frames; the first one announces it at once."""
        t.game(game_id, "watch")  # ValueError for a bad id, before anything is kept
        with self._lock:
            first = game_id not in self._games
            self._games[game_id] = self._games.get(game_id, 0) + 1
        if first and announce:
            self.beat(game_id)

    def discard(self, game_id: str) -> None:
        """One holder less; the last one leaving stops the beats (the renderer stops at the TTL)."""
        with self._lock:
            left = self._games.get(game_id, 0) - 1
            if left > 0:
                self._games[game_id] = left
            else:
                self._games.pop(game_id, None)

    @property
    def games(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._games)

    def beat(self, game_id: str) -> None:
        """One heartbeat for ``game_id`` now; none while the bus is not started or closing (the next beat comes)."""
        try:
            self.bus.publish(t.game(game_id, "watch"), Watch(game_id=game_id, ttl_s=self.ttl_s,
                                                              watcher=self.watcher))
        except BusError as exc:
            log.debug("watch heartbeat for %s not sent: %s", game_id, exc)
            return
        with self._lock:
            self.sent += 1

    def beat_all(self) -> None:
        for game_id in sorted(self.games):
            self.beat(game_id)

    def start(self) -> WatchHeartbeat:
        """Announce every game now, then every ``ttl_s / 2`` seconds on a thread of its own until :meth:`close`."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="pegtwin-watch", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while True:
            self.beat_all()
            if self._stop.wait(self.ttl_s / 2):
                return

    def close(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(5.0)

    def __enter__(self) -> WatchHeartbeat:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
