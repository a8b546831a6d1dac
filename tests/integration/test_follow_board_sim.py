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
