"""The planner on the bus: moves in, plan segments out (QoS 1), one move at a time.

Only wiring: :class:`~pegtwin.planner.games.PlanBook` decides; this shell feeds
it the game's moves, solution, status and request, publishes what it returns,
dead-letters what it rejects and claims each game for one planner instance.

Recovery: the claim records the last segment index published, so a planner
restarted under the same name re-plans the game from the retained solution
(planning is deterministic) and publishes only what had not gone out.  It keeps
recent plans, and answers a resend request (an animator that restarted) on the
replay channel, re-planning from the solution when the plan is no longer kept.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from typing import TypeVar

from ..bus import Bus
from ..bus.ownership import Ownership
from ..contracts import GameClaim, GameRequest, GameStatus, Move, PlanResend, PlanSegment, Solution, encode
from ..contracts import topics as t
from .games import Outcome, PlanBook
from .plan import GamePlanner, IllegalMove

log = logging.getLogger("pegtwin.planner")
EXPIRE_EVERY_S = 60.0
PLANS_KEPT = 32  # whole plans of recent games (each is large); an evicted one is re-planned from its solution
SOLUTIONS_KEPT = 4096  # retained solutions seen, to re-plan a game after a restart
WAITING_KEPT = 1024  # resumes and resends waiting for their game's solution
V = TypeVar("V")


class PlannerService:
    def __init__(self, bus: Bus, book: PlanBook | None = None) -> None:
        self.bus = bus
        self.book = book or PlanBook()
        self.own = Ownership(bus, on_resume=self._on_resume)
        self._last_expiry = time.monotonic()
        self._plans: OrderedDict[str, list[PlanSegment]] = OrderedDict()
        self._solutions: OrderedDict[str, Solution] = OrderedDict()
        self._resuming: OrderedDict[str, GameClaim] = OrderedDict()  # earlier-life games waiting for the solution
        self._resends: OrderedDict[str, list[PlanResend]] = OrderedDict()  # resends waiting for the solution
        bus.subscribe(t.game_filter("moves"), self._on_move, Move)
        bus.subscribe(t.game_filter("solution"), self._on_solution, Solution)
        bus.subscribe(t.game_filter("status"), self._on_status, GameStatus)
        bus.subscribe(t.game_filter("resend"), self._on_resend, PlanResend)
        # a request naming its game and board says where a mid-game game starts before its first move arrives
        bus.subscribe(t.REQUESTS_GAME, self._on_request, GameRequest)

    def _same_game(self, topic: str, game_id: str, payload: bytes) -> bool:
        if t.game_id_of(topic) != game_id:
            self.bus.reject(topic, payload, f"message of game {game_id!r} on the topic of game "
                                            f"{t.game_id_of(topic)!r}")
            return False
        return True

    def _on_move(self, topic: str, move: Move) -> None:
        if not self._same_game(topic, move.game_id, encode(move)):
            return
        problem = self.book.check(move)  # a move no game can hold is dead-lettered even after its game's end
        if problem is not None:
            self.bus.reject(topic, encode(move), f"move {move.seq} of {move.game_id}: {problem}")
            return
        if self.book.is_finished(move.game_id):
            return
        if move.game_id in self._resuming or not self.own.owns(move.game_id):
            return  # a resumed game is re-planned whole from its solution
        now = time.monotonic()
        self._emit(topic, self.book.on_move(move, now))
        if now - self._last_expiry > EXPIRE_EVERY_S:
            self._last_expiry = now
            self._emit(topic, self.book.expire(now))

    def _on_solution(self, topic: str, solution: Solution) -> None:
        if not self._same_game(topic, solution.game_id, encode(solution)):
            return
        _keep(self._solutions, solution.game_id, solution, SOLUTIONS_KEPT)
        claim = self._resuming.pop(solution.game_id, None)
        if claim is not None:
            self._resume(claim, solution)
        for request in self._resends.pop(solution.game_id, []):
            self._on_resend(t.game(solution.game_id, "resend"), request)
        self._emit(topic, self.book.on_solution(solution, time.monotonic()))

    def _on_status(self, topic: str, status: GameStatus) -> None:
        if self._same_game(topic, status.game_id, encode(status)):
            self._emit(topic, self.book.on_status(status, time.monotonic()))

    def _on_request(self, topic: str, request: GameRequest) -> None:
        self.book.on_request(request)

    # --- recovery --------------------------------------------------------------------------------------------

    def _on_resume(self, claim: GameClaim) -> None:
        """A game this instance held before it restarted: finish its plan from the solution."""
        solution = self._solutions.get(claim.game_id)
        if solution is None:
            _keep(self._resuming, claim.game_id, claim, WAITING_KEPT)
        else:
            self._resume(claim, solution)

    def _resume(self, claim: GameClaim, solution: Solution) -> None:
        gid = claim.game_id
        self.book.games.pop(gid, None)  # moves that reached this life are in the solution too
        self.book.finished[gid] = None
        try:
            plan = self._replan(solution, claim.realtime, claim.fps)
        except IllegalMove as exc:
            self.bus.reject(t.game(gid, "solution"), encode(solution), f"cannot re-plan {gid}: {exc}")
            self.own.release(gid)
            return
        after = -1 if claim.progress is None else claim.progress
        missing = [s for s in plan if s.index > after]
        log.info("resuming game %s: %d segments had gone out, %d to go", gid, after + 1, len(missing))
        self.own.owns(gid)
        for seg in missing:
            self.bus.publish(t.game(gid, "plan"), seg)
        _keep(self._plans, gid, plan, PLANS_KEPT)
        self.own.release(gid)

    def _on_resend(self, topic: str, request: PlanResend) -> None:
        gid = request.game_id
        if not self._same_game(topic, gid, encode(request)) or not self.own.responsible(gid):
            return
        plan = self._plans.get(gid)
        if plan is None:
            solution = self._solutions.get(gid)
            if solution is None:
                waiting = self._resends.setdefault(gid, [])
                waiting.append(request)
                while len(self._resends) > WAITING_KEPT:
                    self._resends.popitem(last=False)
                return
            try:
                plan = self._replan(solution, request.realtime, request.fps)
            except IllegalMove as exc:
                self.bus.reject(topic, encode(request), f"cannot re-plan {gid}: {exc}")
                return
            _keep(self._plans, gid, plan, PLANS_KEPT)
        # a game still being planned sends what exists; its later segments follow on the live plan channel
        sent = [s for s in plan if s.index >= request.from_index]
        log.info("resending %d segments of %s to %s/%s", len(sent), gid, request.service, request.instance)
        for seg in sent:
            self.bus.publish(t.replay(gid), seg)

    def _replan(self, solution: Solution, realtime: bool | None, fps: int | None) -> list[PlanSegment]:
        """The game's whole plan again: the same solution and pacing give the same segments."""
        planner = GamePlanner(solution.game_id, board=self.book.board, library=self.book.library,
                              start=solution.start, pacing=(True if realtime is None else realtime, fps or 60))
        out: list[PlanSegment] = []
        for seq, step in enumerate(solution.moves, 1):
            out += planner.plan_move(step.from_cell, step.over_cell, step.to_cell, seq)
        return out + planner.finish()

    # --- output ----------------------------------------------------------------------------------------------

    def _emit(self, topic: str, out: Outcome) -> None:
        last: dict[str, PlanSegment] = {}
        for seg in out.segments:
            self.bus.publish(t.game(seg.game_id, "plan"), seg)
            plan = self._plans.get(seg.game_id)
            if plan is None:
                plan = []
                _keep(self._plans, seg.game_id, plan, PLANS_KEPT)
            plan.append(seg)
            last[seg.game_id] = seg
        for message, reason in out.rejects:
            self.bus.reject(topic, encode(message), reason)
        done = set(out.finished) | set(out.dropped)
        for gid, seg in last.items():
            if gid not in done:  # after the publish: a restart between the two repeats a segment, never skips one
                self.own.progress(gid, seg.index, realtime=seg.realtime, fps=seg.fps)
        for game_id in out.finished:
            log.info("planned game %s", game_id)
            self.own.release(game_id)
        for game_id in out.dropped:
            log.info("gave up game %s", game_id)
            self.own.release(game_id)

    def close(self) -> None:
        """Nothing to flush: every segment is published as soon as it is planned."""


def _keep(cache: OrderedDict[str, V], key: str, value: V, limit: int) -> None:
    cache[key] = value
    cache.move_to_end(key)
    while len(cache) > limit:
        cache.popitem(last=False)


def attach(bus: Bus) -> PlannerService:
    return PlannerService(bus)
