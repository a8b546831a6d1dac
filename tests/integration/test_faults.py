"""Faults during a realtime game: the broker restarts three times, or a service is killed with SIGKILL.

The game must still complete with every move planned once, poses must come back quickly, and the
retained solution and status must be right at the end.
"""

from __future__ import annotations

import os
import signal
import time
import uuid
from typing import Any

import pytest

from pegtwin.bus import Bus
from pegtwin.contracts import GameRequest, GameStatus, Move, PlanSegment, Pose, Solution
from pegtwin.contracts import topics as t
from pegtwin.runtime.broker import MosquittoBroker
from pegtwin.runtime.stack import Stack

from .busutil import Collector

pytestmark = [pytest.mark.integration, pytest.mark.slow]
# A short game keeps the test short: the highest achievable score ends after a handful of moves.
SHORT_SCORE = 26
CORE = ("solver", "planner", "animator")


def run_game(url: str, gid: str) -> None:
    pub = Bus(url, "gateway", f"client-{gid}", announce=False)
    pub.start()
    pub.publish(t.REQUESTS_GAME, GameRequest(game_id=gid, score=SHORT_SCORE, realtime=True, fps=60))
    pub.close()


def game_over(items: list[tuple[str, Any]]) -> bool:
    return any(isinstance(m, Pose) and m.last for _, m in items)


def check_game(sink: Collector, url: str, gid: str) -> None:
    moves = sink.of(Move)
    segments = sink.of(PlanSegment)
    indices = [s.index for s in segments]
    assert len(set(indices)) == len(indices), "a plan segment went out twice"
    assert sorted(set(indices)) == list(range(max(indices) + 1)), "a plan segment is missing"
    solution = _retained(url, t.game(gid, "solution"), Solution)
    status = _retained(url, t.game(gid, "status"), GameStatus)
    assert solution.score == SHORT_SCORE
    assert status.phase == "done"
    planned = sorted({s.seq for s in segments if s.seq > 0})
    assert planned == list(range(1, len(solution.moves) + 1))
    assert {m.seq for m in moves} == set(planned)


def _retained(url: str, topic: str, kind: type[Any]) -> Any:
    sink = Collector(url, topic)
    assert sink.wait_for(lambda items: bool(items), 5), f"nothing retained on {topic}"
    sink.close()
    return sink.items[-1][1]


def test_broker_restarts_three_times_during_a_realtime_game(fresh_mosquitto: MosquittoBroker) -> None:
    gid = f"restart-{uuid.uuid4().hex[:8]}"
    url = fresh_mosquitto.url
    with Stack(url, CORE, quiet=True):
        sink = Collector(url, f"{t.ROOT}/games/{gid}/#")
        sink.bus.persistent = True
        time.sleep(2.0)
        run_game(url, gid)
        assert sink.wait_for(lambda items: any(isinstance(m, Pose) for _, m in items), 30), "no poses"
        gaps: list[float] = []
        for _ in range(3):
            time.sleep(2.0)
            fresh_mosquitto.restart(down_s=0.3)
            back = time.monotonic()
            n = len(sink.of(Pose))
            assert sink.wait_for(lambda items, n=n: len([m for _, m in items if isinstance(m, Pose)]) > n, 10)
            gaps.append(time.monotonic() - back)
        assert sink.wait_for(game_over, 120), "the game never finished"
        assert max(gaps) < 2.0, f"poses resumed after {gaps} s"
        check_game(sink, url, gid)
        sink.close()


@pytest.mark.parametrize("victim", ["planner", "animator"])
def test_sigkill_a_service_mid_game(broker_url: str, victim: str) -> None:
    gid = f"kill-{victim}-{uuid.uuid4().hex[:8]}"
    with Stack(broker_url, CORE, quiet=True) as stack:
        sink = Collector(broker_url, f"{t.ROOT}/games/{gid}/#")
        time.sleep(2.0)
        run_game(broker_url, gid)
        assert sink.wait_for(lambda items: len([m for _, m in items if isinstance(m, Pose)]) > 60, 30)
        pid = stack.pid(f"{victim}-0")
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        assert sink.wait_for(game_over, 180), "the game never finished after the kill"
        check_game(sink, broker_url, gid)
        restarted = [p for p in stack.procs if p.service == victim]
        assert restarted[0].restarts >= 1
        sink.close()
