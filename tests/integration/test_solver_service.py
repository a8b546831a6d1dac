"""The solver service on a real mosquitto: status, moves in order, the retained solution, bad requests."""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator
from typing import Any

import msgpack
import pytest

from pegtwin.bus import Bus
from pegtwin.contracts import topics
from pegtwin.contracts.game import GameRequest, GameStatus, Move, Solution
from pegtwin.game.rules import replay
from pegtwin.solver import table as tbl
from pegtwin.solver.bitboard import load_geometry
from pegtwin.solver.service import SolverService

from .busutil import Collector

pytestmark = [pytest.mark.integration, pytest.mark.slow]
GEOM = load_geometry()


class NeverBuilt(tbl.Background):
    """A table that is still being built: the service must answer by search."""

    def __init__(self) -> None:
        super().__init__(GEOM)
        self.table = None
        self.ready.clear()

    def start(self) -> None:
        pass


def _service(broker_url: str, background: tbl.Background | None = None,
             **options: float) -> tuple[Bus, SolverService]:
    bus = Bus(broker_url, "solver", f"test-{uuid.uuid4().hex[:6]}")
    service = SolverService(bus, background=background, **options)  # type: ignore[arg-type]
    bus.start()
    return bus, service


@pytest.fixture
def solver(broker_url: str) -> Iterator[SolverService]:
    tbl.load(GEOM, show_progress=False)
    bus, service = _service(broker_url)
    yield service
    service.close()
    bus.close()


@pytest.fixture
def client(broker_url: str) -> Iterator[Bus]:
    bus = Bus(broker_url, "gateway", announce=False)
    bus.start()
    yield bus
    bus.close()


def _watch(broker_url: str, game_id: str) -> Collector:
    return Collector(broker_url, *(topics.game(game_id, ch) for ch in ("status", "moves", "solution")))


def _phases(c: Collector) -> list[str]:
    return [s.phase for s in c.of(GameStatus)]


def _done(items: list[tuple[str, Any]]) -> bool:
    return any(isinstance(m, GameStatus) and m.phase in ("done", "failed") for _, m in items)


def test_a_game_for_a_score_streams_moves_in_order_then_the_solution(
        solver: SolverService, client: Bus, broker_url: str, game_id: str) -> None:
    watch = _watch(broker_url, game_id)
    try:
        client.publish(topics.REQUESTS_GAME, GameRequest(game_id=game_id, score=1, seed=7))
        assert watch.wait_for(_done, 15)
        assert _phases(watch) == ["accepted", "solving", "streaming", "done"]
        moves = watch.of(Move)
        assert [m.seq for m in moves] == list(range(1, 32)) and all(m.total == 31 for m in moves)
        assert [m.pegs_left for m in moves] == list(range(31, 0, -1))
        end = replay(GEOM.board, GEOM.board.start, [(m.from_cell, m.over_cell, m.to_cell) for m in moves])
        assert len(end) == 1
        [solution] = watch.of(Solution)
        assert solution.score == 1 and solution.source == "table" and len(solution.moves) == 31
        assert [(s.from_cell, s.to_cell) for s in solution.moves] == [(m.from_cell, m.to_cell) for m in moves]
    finally:
        watch.close()
    late = Collector(broker_url, topics.game(game_id, "solution"))  # retained: a late viewer still gets it
    try:
        assert late.wait_for(lambda items: bool(items), 5)
        assert late.of(Solution)[0].moves == solution.moves
    finally:
        late.close()


def test_a_missing_game_id_is_generated(solver: SolverService, client: Bus, broker_url: str) -> None:
    watch = Collector(broker_url, topics.game_filter("status"))
    try:
        sent = time.time()  # retained statuses of earlier tests' games are older than this request
        client.publish(topics.REQUESTS_GAME, GameRequest(score=26, seed=1))

        def fresh_done(m: object) -> bool:
            return isinstance(m, GameStatus) and m.phase == "done" and m.score == 26 and m.ts >= sent

        assert watch.wait_for(lambda items: any(fresh_done(m) for _, m in items), 15)
        done = [s for s in watch.of(GameStatus) if fresh_done(s)]
        assert done[0].game_id.startswith("g-")
    finally:
        watch.close()


def test_a_board_request_gets_the_best_game(solver: SolverService, client: Bus, broker_url: str,
                                            game_id: str) -> None:
    cells = [2, 3, 4, 9, 10, 11, 24]
    watch = _watch(broker_url, game_id)
    try:
        client.publish(topics.REQUESTS_GAME, GameRequest(game_id=game_id, board=cells))
        assert watch.wait_for(_done, 15)
        [solution] = watch.of(Solution)
        assert solution.start == cells and solution.best == solution.score == 2 and solution.source == "table"
    finally:
        watch.close()


def _still_serves(client: Bus, broker_url: str, game_id: str, score: int) -> None:
    watch = _watch(broker_url, game_id)
    try:
        client.publish(topics.REQUESTS_GAME, GameRequest(game_id=game_id, score=score))
        assert watch.wait_for(_done, 15) and _phases(watch)[-1] == "done"
    finally:
        watch.close()


@pytest.mark.parametrize(("request_", "needle"), [
    ({"score": 20}, "achievable scores: 1, 2"),
    ({"board": [0, 1]}, "cell 0 is not a hole"),
    ({"score": 40}, "score"),  # out of the contract's range: the bus refuses it, the game still hears why
])
def test_bad_requests_fail_with_a_reason_and_a_dead_letter(
        solver: SolverService, client: Bus, broker_url: str, game_id: str, request_: dict[str, Any],
        needle: str) -> None:
    watch = _watch(broker_url, game_id)
    letters = Collector(broker_url, topics.dead_letter("solver"))
    try:
        payload = {"type": "pegtwin.game_request", "version": 1, "ts": 0.0, "game_id": game_id, **request_}
        client.publish_raw(topics.REQUESTS_GAME, msgpack.packb(payload), qos=1)
        assert watch.wait_for(_done, 15)
        [failed] = [s for s in watch.of(GameStatus) if s.phase == "failed"]
        assert failed.error and needle in failed.error
        if request_.get("score") == 20:
            assert failed.achievable and 26 in failed.achievable and 20 not in failed.achievable
        assert letters.wait_for(lambda items: any(game_id.encode() in m.payload for _, m in items), 5)
    finally:
        watch.close()
        letters.close()
    _still_serves(client, broker_url, f"{game_id}-ok", 2)


def test_garbage_is_dead_lettered_and_the_service_lives_on(solver: SolverService, client: Bus, broker_url: str,
                                                           game_id: str) -> None:
    letters = Collector(broker_url, topics.dead_letter("solver"))
    try:
        client.publish_raw(topics.REQUESTS_GAME, b"\xc1 not msgpack", qos=1)
        assert letters.wait_for(lambda items: bool(items), 5)
    finally:
        letters.close()
    _still_serves(client, broker_url, game_id, 5)


def test_before_the_table_exists_a_score_is_answered_by_search(broker_url: str, client: Bus,
                                                                game_id: str) -> None:
    # The search's budget is wall time: a loaded machine gets a generous one, so the test judges the search path,
    # not the machine's speed (bench/solver.py measures that).
    bus, service = _service(broker_url, NeverBuilt(), cold_search_s=30.0)
    watch = _watch(broker_url, game_id)
    try:
        client.publish(topics.REQUESTS_GAME, GameRequest(game_id=game_id, score=16))
        assert watch.wait_for(_done, 60)
        assert _phases(watch) == ["accepted", "solving", "streaming", "done"]
        [solution] = watch.of(Solution)
        assert solution.source == "search" and solution.score == 16 and len(watch.of(Move)) == 16
        replay(GEOM.board, solution.start, [(m.from_cell, m.over_cell, m.to_cell) for m in solution.moves])
    finally:
        watch.close()
        service.close()
        bus.close()
