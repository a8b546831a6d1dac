"""A followed game on a real mosquitto: board-sim (its own process, noisy camera, fast pace) drives the solver."""

from __future__ import annotations

import subprocess
import sys
import uuid

import pytest

from pegtwin.bus import Bus
from pegtwin.contracts import BoardAnalysis, GameStatus, Move
from pegtwin.contracts import topics as t
from pegtwin.game.rules import is_dead_end, replay
from pegtwin.solver.bitboard import load_geometry
from pegtwin.solver.service import SolverService
from pegtwin.solver.table import Table

from .busutil import Collector

pytestmark = [pytest.mark.integration, pytest.mark.slow]
GEOM = load_geometry()


def test_board_sim_plays_a_followed_game_to_its_end(broker_url: str, english: Table, game_id: str) -> None:
    bus = Bus(broker_url, "solver", f"test-{uuid.uuid4().hex[:6]}")
    service = SolverService(bus)
    bus.start()
    watch = Collector(broker_url, f"{t.ROOT}/games/{game_id}/#")
    try:
        assert service.tables.wait(120) is not None
        out = subprocess.run([sys.executable, "-m", "pegtwin", "board-sim", game_id, "--broker", broker_url,
                              "--player", "greedy", "--pace", "0.1-0.2", "--rate", "20", "--flicker", "0.15",
                              "--skip", "0.1", "--seed", "7"], capture_output=True, text=True, timeout=240)
        assert out.returncode == 0, out.stderr
        final = frozenset(int(c) for c in out.stdout.rsplit("final board ", 1)[1].split(","))
        assert watch.wait_for(lambda items: any(isinstance(m, GameStatus) and m.phase == "done"
                                                for _, m in items), timeout=60)
        moves = [m for _, m in watch.items if isinstance(m, Move)]
        assert [m.seq for m in moves] == list(range(1, len(moves) + 1)) and moves
        phases = [m.phase for _, m in watch.items if isinstance(m, GameStatus)]
        assert phases[0] == "following" and phases[-1] == "done"
        analyses = [m for _, m in watch.items if isinstance(m, BoardAnalysis)]
        assert analyses[0].seq == 0 and frozenset(analyses[-1].cells) == final
        assert is_dead_end(GEOM.board, final)
        assert any(a.anomaly == "unexplained" for a in analyses)  # the flickers reached the solver as such
        resynced = any(a.anomaly == "resync" for a in analyses)
        if not resynced:  # without a resync every belief came by legal moves from the start
            assert replay(GEOM.board, GEOM.board.start, [(m.from_cell, m.over_cell, m.to_cell) for m in moves]) \
                == final
    finally:
        watch.bus.close()
        service.close()
        bus.close()


def test_two_solver_instances_split_followed_games_and_each_observation_is_answered_once(
        broker_url: str, english: Table) -> None:
    from pegtwin.contracts import BoardObservation, DeadLetter, GameRequest

    buses = [Bus(broker_url, "solver", f"split-{i}-{uuid.uuid4().hex[:6]}") for i in range(2)]
    services = [SolverService(bus) for bus in buses]
    for bus in buses:
        bus.start()
    ids = [f"split-{uuid.uuid4().hex[:8]}" for _ in range(8)]
    watch = Collector(broker_url, *(f"{t.ROOT}/games/{g}/#" for g in ids), t.dead_letter("solver"))
    client = Bus(broker_url, "gateway", announce=False)
    client.start()
    try:
        for s in services:
            assert s.tables.wait(120) is not None
        for g in ids:
            client.publish(t.REQUESTS_GAME, GameRequest(game_id=g, follow=True))
        assert watch.wait_for(lambda items: {m.game_id for _, m in items if isinstance(m, GameStatus)
                                             and m.phase == "following"} == set(ids), timeout=30)
        held = [sum(g in s._followed for s in services) for g in ids]
        assert held == [1] * len(ids)
        assert all(any(g in s._followed for g in ids) for s in services)  # both instances hold games
        after_one = sorted(replay(GEOM.board, GEOM.board.start, [(10, 17, 24)]))
        for g in ids:
            client.publish(t.game(g, "observed"), BoardObservation(game_id=g, seq=1, cells=after_one))
        assert watch.wait_for(lambda items: len({m.game_id for _, m in items if isinstance(m, Move)}) == len(ids),
                              timeout=30)
        assert watch.wait_for(lambda items: sum(isinstance(m, BoardAnalysis) and m.seq == 1 for _, m in items)
                              == len(ids), timeout=30)
        moves = [m for _, m in watch.items if isinstance(m, Move)]
        assert sorted(m.game_id for m in moves) == sorted(ids) and all(m.seq == 1 for m in moves)
        assert [m for _, m in watch.items if isinstance(m, DeadLetter)] == []
    finally:
        client.close()
        watch.bus.close()
        for s, bus in zip(services, buses, strict=True):
            s.close()
            bus.close()
