"""Which instance of a service handles which game.

MQTT shared subscriptions split messages one by one, but a game must stay with
one planner, one animator, one renderer from its first message to its last.
So every instance sees every game's messages and keeps only its own: the owner
of a game is the live instance with the highest rendezvous hash of
(game, instance), recorded as a retained claim so that an instance joining
mid-game leaves the game where it is, and a game whose owner went offline
(its last will) is taken over by the next rendezvous winner.
"""

from __future__ import annotations

import hashlib
import threading

from ..contracts import GameClaim, ServiceStatus
from ..contracts import topics as t
from .client import Bus


def rendezvous(key: str, members: set[str] | frozenset[str]) -> str:
    """Highest-random-weight choice: stable, and only 1/n of keys move when a member leaves."""
    return max(sorted(members), key=lambda m: hashlib.blake2b(f"{key}\x00{m}".encode(), digest_size=8).digest())


class Ownership:
    """Tracks live instances and claims of ``bus.service``; create it before ``bus.start()``."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.me = bus.instance
        self._lock = threading.Lock()
        self._live: set[str] = {self.me}
        self._claims: dict[str, str] = {}
        self._mine: set[str] = set()
        bus.subscribe(t.service_status(bus.service, "+"), self._on_status, ServiceStatus)
        bus.subscribe(t.claim("+", bus.service), self._on_claim, GameClaim)

    def _on_status(self, topic: str, status: ServiceStatus) -> None:
        with self._lock:
            if status.instance == self.me:
                return  # our own retained will from a previous life says nothing about now
            if status.state == "online":
                self._live.add(status.instance)
            else:
                self._live.discard(status.instance)

    def _on_claim(self, topic: str, claim: GameClaim) -> None:
        with self._lock:
            self._claims[claim.game_id] = claim.instance
            if claim.instance != self.me:
                self._mine.discard(claim.game_id)

    @property
    def live(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._live)

    def owns(self, game_id: str) -> bool:
        """True when this instance handles ``game_id``; the first True also records the claim."""
        with self._lock:
            if game_id in self._mine:
                return True
            holder = self._claims.get(game_id)
            if holder == self.me:
                self._mine.add(game_id)
                return True
            if holder is not None and holder in self._live:
                return False
            if rendezvous(game_id, self._live) != self.me:
                return False
            self._mine.add(game_id)
            self._claims[game_id] = self.me
        self.bus.publish(t.claim(game_id, self.bus.service),
                         GameClaim(game_id=game_id, service=self.bus.service, instance=self.me))  # type: ignore[arg-type]
        return True

    def release(self, game_id: str) -> None:
        """The game is over for this service: forget it and clear the retained claim."""
        with self._lock:
            was_mine = game_id in self._mine
            self._mine.discard(game_id)
            self._claims.pop(game_id, None)
        if was_mine:
            self.bus.clear_retained(t.claim(game_id, self.bus.service))

    def mine(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._mine)
