"""The planner on the bus: moves in, plan segments out (QoS 1), one move at a time.

Only wiring: :class:`~pegtwin.planner.games.PlanBook` decides; this shell feeds
it the game's moves, solution, status and request, publishes what it returns,
dead-letters what it rejects and claims each game for one planner instance.
"""

from __future__ import annotations

import logging
import time

from ..bus import Bus
from ..bus.ownership import Ownership
from ..contracts import GameRequest, GameStatus, Move, Solution, encode
from ..contracts import topics as t
from .games import Outcome, PlanBook

log = logging.getLogger("pegtwin.planner")
EXPIRE_EVERY_S = 60.0


class PlannerService:
    def __init__(self, bus: Bus, book: PlanBook | None = None) -> None:
        self.bus = bus
        self.book = book or PlanBook()
        self.own = Ownership(bus)
        self._last_expiry = time.monotonic()
        bus.subscribe(t.game_filter("moves"), self._on_move, Move)
        bus.subscribe(t.game_filter("solution"), self._on_solution, Solution)
        bus.subscribe(t.game_filter("status"), self._on_status, GameStatus)
        # a request naming its game and board says where a mid-game game starts before its first move arrives
        bus.subscribe(t.REQUESTS_GAME, self._on_request, GameRequest)

    def _same_game(self, topic: str, game_id: str, payload: bytes) -> bool:
        if t.game_id_of(topic) != game_id:
            self.bus.reject(topic, payload, f"message of game {game_id!r} on the topic of game "
                                            f"{t.game_id_of(topic)!r}")
            return False
        return True

    def _on_move(self, topic: str, move: Move) -> None:
        if not self._same_game(topic, move.game_id, encode(move)) or self.book.is_finished(move.game_id):
            return
        if not self.own.owns(move.game_id):
            return
        now = time.monotonic()
        self._emit(topic, self.book.on_move(move, now))
        if now - self._last_expiry > EXPIRE_EVERY_S:
            self._last_expiry = now
            self._emit(topic, self.book.expire(now))

    def _on_solution(self, topic: str, solution: Solution) -> None:
        if self._same_game(topic, solution.game_id, encode(solution)):
            self._emit(topic, self.book.on_solution(solution, time.monotonic()))

    def _on_status(self, topic: str, status: GameStatus) -> None:
        if self._same_game(topic, status.game_id, encode(status)):
            self._emit(topic, self.book.on_status(status, time.monotonic()))

    def _on_request(self, topic: str, request: GameRequest) -> None:
        self.book.on_request(request)

    def _emit(self, topic: str, out: Outcome) -> None:
        for seg in out.segments:
            self.bus.publish(t.game(seg.game_id, "plan"), seg)
        for message, reason in out.rejects:
            self.bus.reject(topic, encode(message), reason)
        for game_id in out.finished:
            log.info("planned game %s", game_id)
            self.own.release(game_id)
        for game_id in out.dropped:
            log.info("gave up game %s", game_id)
            self.own.release(game_id)

    def close(self) -> None:
        """Nothing to flush: every segment is published as soon as it is planned."""


def attach(bus: Bus) -> PlannerService:
    return PlannerService(bus)
