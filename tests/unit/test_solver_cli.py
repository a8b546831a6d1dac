"""``pegtwin census``, ``solve`` and ``verify`` as a user runs them (the cached table of the session)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pegtwin.cli import main

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("english")]  # the commands below find it built
FIXTURE = Path(__file__).parent.parent / "fixtures" / "paper_table_vi.csv"


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_census_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "census", "--json")
    data = json.loads(out)
    assert code == 0 and set(data) >= {"layers", "dead_ends", "seconds"}
    assert data["layers"][0] == {"moves": 0, "pegs": 32, "positions": 1, "canonical": 1, "sequences": 1}
    assert set(data["layers"][5]) == {"moves", "pegs", "positions", "canonical", "sequences"}
    assert set(data["dead_ends"][0]) == {"score", "positions", "canonical", "games"}
    assert data["dead_ends"][-1]["score"] == 26 and data["seconds"] > 0


def test_census_table_sits_beside_the_papers(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "census")
    assert code == 0
    assert "36,397" in out and "37,397" in out and "16, 19 pegs" in out
    assert "3,626,632" in out  # the widest level, up to symmetry


def test_solve_a_score_and_verify_it(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = _run(capsys, "solve", "--score", "3", "--seed", "4")
    lines = out.splitlines()
    assert code == 0 and lines[0] == "game_id,game_score,move_index_1,move_index_2,move_index_3"
    assert len(lines) == 1 + 29 and all(line.startswith("1,3,") for line in lines[1:])
    assert _run(capsys, "solve", "--score", "3", "--seed", "4")[1] == out
    path = tmp_path / "g.csv"
    path.write_text(out)
    code, out, _ = _run(capsys, "verify", str(path))
    assert code == 0 and "3 pegs left (a dead end)" in out


def test_solve_an_unknown_score_exits_2_naming_the_achievable(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, "solve", "--score", "20")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "achievable scores: 1, 2, 3" in err and "21, 22, 26" in err


def test_solve_from_a_board(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, "solve", "--board", "2,3,4,9,10,11,24")
    assert code == 0 and len(out.splitlines()) == 1 + 5 and "start: 2,3,4,9,10,11,24" in err
    code, out, err = _run(capsys, "solve", "--board", "0,1")
    assert code == 1 and out == "" and "cell 0 is not a hole" in err and err.count("\n") == 1


def test_verify_the_papers_game_and_a_broken_one(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = _run(capsys, "verify", str(FIXTURE))
    assert code == 0 and "1 peg left (a dead end)" in out
    lines = FIXTURE.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join([*lines[:4], lines[3], *lines[5:]]) + "\n")
    code, _, err = _run(capsys, "verify", str(bad))
    assert code == 1 and "row 4 (line 5)" in err and err.count("\n") == 1
    code, _, err = _run(capsys, "verify", str(tmp_path / "missing.csv"))
    assert code == 1 and "cannot read" in err


def test_census_into_a_closed_pipe_exits_quietly() -> None:
    """``pegtwin census --json | head -c 0``: no traceback when the reader has gone before the output comes."""
    proc = subprocess.Popen([sys.executable, "-m", "pegtwin", "census", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # long before the interpreter has even started
    err = proc.stderr.read().decode()
    assert proc.wait(60) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err
