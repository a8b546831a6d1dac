"""`pegtwin replay` publishes a recording again, paced, and a gateway sees the game as it was."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from pegtwin.contracts import encode
from pegtwin.contracts import topics as t
from pegtwin.gateway.service import GatewayService
from pegtwin.recording import RecordingWriter

from ..helpers import wait_until
from .gateway_feed import SyntheticGame, running_gateway, scene

pytestmark = pytest.mark.integration


@pytest.fixture
def gateway(broker_url: str) -> Iterator[GatewayService]:
    with running_gateway(broker_url, {}) as gw:
        yield gw


def test_replay_republishes_a_recorded_game_under_a_new_id(gateway: GatewayService, broker_url: str,
                                                           game_id: str, tmp_path: Path) -> None:
    game = SyntheticGame(game_id, n_moves=2, fps=30, seconds_per_leg=0.2)
    path = tmp_path / "game.mcap"
    with RecordingWriter(path) as rec:
        t0 = 1_000.0
        rec.write(t.SCENE, encode(scene()), t0)
        rec.write(t.game(game_id, "solution"), encode(game.solution()), t0)
        for m in game.move_messages():
            rec.write(t.game(game_id, "moves"), encode(m), t0)
        poses = list(game.poses())
        for p in poses:
            rec.write(t.game(game_id, "pose"), encode(p), t0 + p.t)
    again = f"{game_id}-again"
    start = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "pegtwin", "replay", str(path), "--broker", broker_url,
                          "--as-game", again, "--speed", "2"], capture_output=True, text=True, timeout=60)
    took = time.monotonic() - start
    assert out.returncode == 0, out.stderr
    assert f"published {len(poses) + 4} of {len(poses) + 4} messages" in out.stdout
    assert took >= poses[-1].t / 2 * 0.9, "replay must keep the recording's pace"  # load only makes it slower
    wait_until(lambda: (g := gateway.games.get(again)) and g.last_pose and g.last_pose.last, 10,
               "the gateway to see the replayed game's last pose")
    g = gateway.games.get(again)
    assert g is not None and g.poses == len(poses) and sorted(g.moves) == [1, 2]
    assert g.solution is not None and g.solution.game_id == again
    assert gateway.games.get(game_id) is None


def test_replay_refuses_a_bad_file_and_bad_channels_in_one_line(tmp_path: Path, broker_url: str) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file")
    for argv, reason in (([str(bad)], "not a readable MCAP"), ([str(tmp_path / "none.mcap")], "no recording"),
                         ([str(bad), "--channels", "pose,bogus"], "unknown channel 'bogus'"),
                         ([str(bad), "--as-game", "a/b"], "not a valid game id")):
        out = subprocess.run([sys.executable, "-m", "pegtwin", "replay", *argv, "--broker", broker_url],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 2, (argv, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and reason in lines[0], (argv, out.stderr)
