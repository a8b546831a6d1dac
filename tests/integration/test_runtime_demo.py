"""`pegtwin demo` end to end: embedded broker, five service processes, one game, its files; Ctrl-C stops all."""

from __future__ import annotations

import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pegtwin.contracts import decode
from pegtwin.contracts import topics as t
from pegtwin.recording import read_recording
from pegtwin.runtime.broker import free_port, wait_port

from .busutil import Collector

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def processes_on(broker_url: str) -> list[int]:
    """Service processes still running against a broker (its port is unique to the run)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if "-m pegtwin" in cmd and broker_url in cmd:
                pids.append(int(entry.name))
    return pids


def test_demo_plays_a_game_and_writes_csv_mp4_and_mcap(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "pegtwin", "demo", "--score", "26", "--no-browser", "--fast",
                           "--out", str(out), "--port", str(free_port()), "--timeout", "240", "--video", "stream"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    broker = re.search(r"broker (mqtt://\S+)", proc.stdout)
    assert broker, proc.stdout
    assert processes_on(broker.group(1)) == []
    rows = list(csv.reader((out / "game.csv").open()))
    assert len(rows) >= 7  # a header and 6 moves (32 pegs - 26)
    records = list(read_recording(out / "recording.mcap"))
    game_ids = {t.game_id_of(r.topic) for r in records} - {None}
    assert len(game_ids) == 1
    channels = {r.topic.rsplit("/", 1)[1] for r in records if t.game_id_of(r.topic)}
    assert {"moves", "solution", "status", "plan", "pose", "frame"} <= channels
    assert any(r.topic == t.SCENE for r in records) and any(r.topic == t.REQUESTS_GAME for r in records)
    assert all(decode(r.payload) for r in records)
    assert (out / "game.mp4").stat().st_size > 10_000


def test_ctrl_c_stops_every_process_and_keeps_the_recording(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.Popen([sys.executable, "-m", "pegtwin", "demo", "--score", "1", "--no-browser",
                             "--out", str(out), "--port", str(free_port())],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    assert proc.stdout is not None
    broker = None
    lines = []
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        lines.append(line)
        m = re.search(r"broker (mqtt://\S+)", line)
        broker = broker or (m.group(1) if m else None)
        if line.startswith("viewer:"):
            break
    assert broker and processes_on(broker), "".join(lines)
    poses = Collector(broker, t.game_filter("pose"))  # interrupt a game under way, not one not yet started
    try:
        assert poses.wait_for(lambda items: len(items) > 0, 60), "no pose within 60 s: " + "".join(lines)
    finally:
        poses.close()
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole foreground group
    rest = proc.communicate(timeout=30)[0]
    assert proc.returncode == 130, "".join(lines) + rest
    assert "stopped" in rest
    assert processes_on(broker) == []
    host, port = broker.removeprefix("mqtt://").split(":")
    assert not wait_port(host, int(port), 0.5), "the embedded broker must be stopped too"
    assert list(read_recording(out / "recording.mcap")), "the partial recording must stay readable"
    assert not os.path.exists(out / "game.csv")


def test_demo_follow_mirrors_board_sim_and_writes_the_inferred_game(tmp_path: Path) -> None:
    """board-sim plays a random game quickly; the twin follows it to its dead end and writes its files."""
    out = tmp_path / "follow"
    proc = subprocess.run([sys.executable, "-m", "pegtwin", "demo", "--follow", "--player", "random", "--pace",
                           "0.05-0.2", "--no-browser", "--out", str(out), "--port", str(free_port()),
                           "--timeout", "400"], capture_output=True, text=True, timeout=480)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "board-sim plays game" in proc.stdout
    broker = re.search(r"broker (mqtt://\S+)", proc.stdout)
    assert broker and processes_on(broker.group(1)) == []
    records = list(read_recording(out / "recording.mcap"))
    channels = {r.topic.rsplit("/", 1)[1] for r in records if t.game_id_of(r.topic)}
    assert {"observed", "moves", "analysis", "plan", "pose", "frame"} <= channels
    moves = {decode(r.payload).seq for r in records if r.topic.endswith("/moves")}  # type: ignore[attr-defined]
    rows = list(csv.reader((out / "game.csv").open()))
    assert len(rows) == len(moves) + 1 and len(moves) >= 5  # a header, then every move the twin inferred
    check = subprocess.run([sys.executable, "-m", "pegtwin", "check", str(out / "recording.mcap")],
                           capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
