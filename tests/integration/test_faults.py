"""Faults during a realtime game: the broker restarts three times, or a service is killed with SIGKILL.

The game must still complete with every move planned once, poses must come back quickly, and the
retained solution and status must be right at the end.
"""

from __future__ import annotations

import itertools
import os
import signal
import time
import uuid
from typing import Any

import pytest

from pegtwin.bus import Bus
from pegtwin.bus.watch import WatchHeartbeat
from pegtwin.contracts import Frame, GameRequest, GameStatus, Move, PlanSegment, Pose, Solution
from pegtwin.contracts import topics as t
from pegtwin.runtime.broker import MosquittoBroker
from pegtwin.runtime.stack import Stack

from .busutil import Collector, clear_games, wait_online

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
    since = time.time()
    with Stack(url, CORE, quiet=True):
        # persistent like the services: what is published while it reconnects waits for it at the broker
        sink = Collector(url, f"{t.ROOT}/games/{gid}/#", persistent=True, instance=f"sink-{gid}")
        wait_online(url, dict.fromkeys(CORE, 1), since)
        run_game(url, gid)
        assert sink.wait_for(lambda items: any(isinstance(m, Pose) for _, m in items), 30), "no poses"
        gaps: list[float] = []
        for _ in range(3):
            time.sleep(2.0)  # paces the faults: lets the game run between restarts; nothing waits on it
            fresh_mosquitto.restart(down_s=0.3)
            back = time.monotonic()
            n = len(sink.of(Pose))
            assert sink.wait_for(lambda items, n=n: len([m for _, m in items if isinstance(m, Pose)]) > n, 10)
            gaps.append(time.monotonic() - back)
        assert sink.wait_for(game_over, 120), "the game never finished"
        print(f"\nbroker restarts: poses back after {[round(g, 3) for g in gaps]} s")  # each bounded by 10 s above
        check_game(sink, url, gid)
        sink.close()


def watch(url: str, gid: str) -> WatchHeartbeat:
    bus = Bus(url, "gateway", f"watch-{gid}", announce=False)
    bus.start()
    return WatchHeartbeat(bus, [gid], watcher="test").start()


@pytest.mark.parametrize("victim", ["planner", "animator", pytest.param("renderer", marks=pytest.mark.render)])
def test_sigkill_a_service_mid_game(broker_url: str, victim: str) -> None:
    gid = f"kill-{victim}-{uuid.uuid4().hex[:8]}"
    services = (*CORE, "renderer") if victim == "renderer" else CORE
    since = time.time()
    with Stack(broker_url, services, quiet=True) as stack:
        sink = Collector(broker_url, f"{t.ROOT}/games/{gid}/#")
        wait_online(broker_url, dict.fromkeys(services, 1), since)
        heartbeat = watch(broker_url, gid) if victim == "renderer" else None  # the renderer draws watched games
        run_game(broker_url, gid)
        assert sink.wait_for(lambda items: len([m for _, m in items if isinstance(m, Pose)]) > 60, 60)
        if victim == "renderer":
            assert sink.wait_for(lambda items: any(isinstance(m, Frame) for _, m in items), 60), "no frames"
        pid = stack.pid(f"{victim}-0")
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        killed = time.time()
        assert sink.wait_for(game_over, 180), "the game never finished after the kill"
        if victim == "renderer":  # the restarted renderer takes the game up again
            assert sink.wait_for(lambda items: any(isinstance(m, Frame) and m.ts > killed + 0.5 for _, m in items),
                                 60), "no frames after the renderer restarted"
        if heartbeat is not None:
            heartbeat.close()
            heartbeat.bus.close()
        check_game(sink, broker_url, gid)
        restarted = [p for p in stack.procs if p.service == victim]
        assert restarted[0].restarts >= 1
        frames = [m.frame for m in sink.of(Pose)]
        assert len(set(frames)) == len(frames), "a pose frame went out twice"
        if victim == "animator":
            # The restart kept the original clock: frames that fell due while no animator ran are not sent.
            poses = sink.of(Pose)
            cut = max(range(1, len(poses)), key=lambda i: poses[i].ts - poses[i - 1].ts)
            print(f"\nanimator SIGKILL: no poses for {poses[cut].ts - poses[cut - 1].ts:.2f} s, frames "
                  f"{poses[cut - 1].frame} -> {poses[cut].frame}")
            assert poses[cut].frame > poses[cut - 1].frame
            assert all(a.frame < b.frame for a, b in itertools.pairwise(poses)), "frames out of order"
        sink.close()
    clear_games(broker_url, [gid])


def _solution(gid: str, moves: int) -> tuple[Solution, list[PlanSegment]]:
    from pegtwin.boards import load_board
    from pegtwin.contracts import MoveStep
    from pegtwin.planner.plan import GamePlanner, random_game

    board = load_board()
    jumps = random_game(7, board=board)[:moves]
    planner = GamePlanner(gid, board=board, pacing=(False, 10))
    plan: list[PlanSegment] = []
    for seq, (f, o, to) in enumerate(jumps, 1):
        plan += planner.plan_move(f, o, to, seq)
    plan += planner.finish()
    solution = Solution(game_id=gid, start=sorted(board.start), score=len(board.start) - moves, source="search",
                        moves=[MoveStep(from_cell=f, over_cell=o, to_cell=to) for f, o, to in jumps])
    return solution, plan


def _same(a: PlanSegment, b: PlanSegment) -> bool:
    return a.model_dump(exclude={"ts"}) == b.model_dump(exclude={"ts"})


def test_a_restarted_planner_publishes_only_what_had_not_gone_out(broker_url: str) -> None:
    """The claim of an earlier life says segments 0..k went out: the planner re-plans and sends k+1.. once."""
    from pegtwin.contracts import GameClaim, PlanResend
    from pegtwin.planner.service import PlannerService

    gid = f"resume-{uuid.uuid4().hex[:8]}"
    instance = f"planner-{gid}"
    solution, plan = _solution(gid, 4)
    k = len(plan) // 2
    pub = Bus(broker_url, "gateway", f"pub-{gid}", announce=False)
    pub.start()
    pub.publish(t.game(gid, "solution"), solution)
    pub.publish(t.claim(gid, "planner"), GameClaim(game_id=gid, service="planner", instance=instance, since=1.0,
                                                   progress=k, realtime=False, fps=10))
    sink = Collector(broker_url, t.game(gid, "plan"), t.replay(gid))
    claim_log = Collector(broker_url, t.claim(gid, "planner"), raw=True)  # sees the empty payload that clears it
    bus = Bus(broker_url, "planner", instance, persistent=True)
    service = PlannerService(bus)
    bus.start()
    try:
        assert sink.wait_for(lambda items: any(m.last for _, m in items), 20), "the rest of the plan never came"
        sent = sink.of(PlanSegment)
        assert [s.index for s in sent] == list(range(k + 1, len(plan)))
        assert all(_same(s, plan[s.index]) for s in sent), "the re-plan differs from the original plan"
        # A restarted animator asks again from index 3: the replay channel answers, the plan channel stays quiet.
        pub.publish(t.game(gid, "resend"), PlanResend(game_id=gid, service="animator", instance="animator-x",
                                                      from_index=3, realtime=False, fps=10))
        # A second resend, of the last segment only, marks the end of the first answer: the planner answers in
        # order on one topic, so once the marker is in, any extra segment of the first answer would be too.
        pub.publish(t.game(gid, "resend"), PlanResend(game_id=gid, service="animator", instance="animator-x",
                                                      from_index=len(plan) - 1, realtime=False, fps=10))
        assert sink.wait_for(lambda items: sum(1 for tp, _ in items if tp == t.replay(gid)) >= len(plan) - 2, 20)
        replayed = [m for tp, m in sink.items if tp == t.replay(gid)]
        assert [s.index for s in replayed] == [*range(3, len(plan)), len(plan) - 1]
        assert all(_same(s, plan[s.index]) for s in replayed)
        assert [s.index for tp, s in sink.items if tp == t.game(gid, "plan")] == list(range(k + 1, len(plan)))
        # The game is over for the planner: its claim is cleared.
        assert claim_log.wait_for(lambda items: any(p == b"" for _, p in items), 10), "the claim was never cleared"
        # A new subscriber gets any retained claim before a message published after it subscribed.
        marker = f"{gid}-marker"
        claims = Collector(broker_url, t.claim(gid, "planner"), t.game(marker, "status"))
        pub.publish(t.game(marker, "status"), GameStatus(game_id=marker, phase="accepted"), retain=False)
        assert claims.wait_for(lambda items: any(tp == t.game(marker, "status") for tp, _ in items), 10)
        assert [m for tp, m in claims.items if tp != t.game(marker, "status")] == [], \
            "the finished game's claim is still retained"
        claims.close()
        clear_games(broker_url, [gid])
    finally:
        service.close()
        bus.close()
        sink.close()
        claim_log.close()
        pub.close()
