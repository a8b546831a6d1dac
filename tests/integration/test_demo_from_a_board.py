"""`pegtwin demo --board ... --fast` plays a game from that board and renders it offline from that board."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pegtwin.boards import load_board
from pegtwin.contracts import Pose, Solution, decode
from pegtwin.contracts import topics as t
from pegtwin.game.csvfile import verify
from pegtwin.recording import read_recording

pytestmark = [pytest.mark.integration, pytest.mark.slow]
BOARD = (10, 17, 24, 25, 26)


def test_demo_from_a_board_renders_the_game_from_its_own_start(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "pegtwin", "demo", "--board", ",".join(map(str, BOARD)), "--fast",
                           "--no-browser", "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    records = list(read_recording(out / "recording.mcap"))
    [solution] = [decode(r.payload, Solution) for r in records if r.topic.endswith("/solution")]
    assert sorted(solution.start) == list(BOARD) and solution.moves
    [game] = verify(load_board(), (out / "game.csv").read_text(), start=BOARD)
    assert [(m.from_cell, m.over_cell, m.to_cell) for m in solution.moves] == list(game.moves)
    poses = [decode(r.payload, Pose) for r in records if r.topic == t.game(solution.game_id, "pose")]
    removed = {e.peg for p in poses for e in p.events if e.kind == "remove"}
    assert removed and removed <= set(BOARD)  # the pegs the video takes away stood on the game's board
    assert (out / "game.mp4").stat().st_size > 10_000
