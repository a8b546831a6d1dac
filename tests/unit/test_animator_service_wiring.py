"""The animator's service.py on the in-memory bus: the scene at connect, plan segments in, the pure core's poses
out, bad segments dead-lettered while the game plays on, and a restarted instance's claims resumed or let go."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from pegtwin.animator.service import RESUME_WINDOW_S, AnimatorService
from pegtwin.boards import load_board
from pegtwin.bus.memory import MemoryBroker
from pegtwin.contracts import BoardLog, GameClaim, PlanResend, PlanSegment, Pose, Scene, encode
from pegtwin.contracts import topics as tp

from ..games import evaluator, game, played, solution_of
from ..memorybus import Watch, dead_letters, publisher, retained, sent, wait_until
from ..wiring import WALL, animator, last_pose


@pytest.fixture
def service(broker: MemoryBroker) -> Iterator[AnimatorService]:
    svc = animator(broker)
    yield svc
    svc.close()


def publish_game(broker: MemoryBroker, game_id: str, segments: tuple[PlanSegment, ...] | None = None) -> None:
    moves, plan = game()
    planner = publisher(broker, "planner")
    planner.publish(tp.game(game_id, "solution"), solution_of(game_id, load_board(), list(moves)))
    for seg in plan if segments is None else segments:
        planner.publish(tp.game(game_id, "plan"), seg.model_copy(update={"game_id": game_id, "realtime": False}))


def test_the_scene_is_retained_at_connect_and_a_fast_game_plays_the_cores_poses(
        broker: MemoryBroker, service: AnimatorService) -> None:
    assert isinstance(Watch(broker, tp.SCENE).of(Scene)[0], Scene)  # retained: a late subscriber gets it
    watch = Watch(broker, tp.game("g1", "pose"))
    publish_game(broker, "g1")
    assert watch.wait_for(last_pose)
    poses = watch.of(Pose)
    assert [encode(p.model_copy(update={"ts": WALL})) for p in poses] == \
        [encode(p.model_copy(update={"ts": WALL})) for p in played()]
    assert all(p.ts == WALL for p in poses)  # stamped by the injected wall clock
    assert wait_until(lambda: tp.claim("g1", "animator") not in broker.retained)  # released after the last frame
    assert dead_letters(broker, "animator") == []


def test_bad_segments_are_dead_lettered_and_the_game_plays_on(broker: MemoryBroker, service: AnimatorService) -> None:
    _, plan = game()
    with_event = next(s for s in plan if s.events).model_copy(update={"game_id": "g2", "realtime": False})
    planner = publisher(broker, "planner")
    off_board = with_event.events[0].model_copy(update={"cell": 0})
    planner.publish(tp.game("g2", "plan"), with_event.model_copy(update={"events": [off_board]}))
    planner.publish(tp.game("g2", "plan"), plan[0].model_copy(update={"game_id": "other", "realtime": False}))
    planner.publish_raw(tp.game("g2", "plan"), b"\xc1", qos=1)
    watch = Watch(broker, tp.game("g2", "pose"))
    publish_game(broker, "g2")
    assert watch.wait_for(last_pose)
    assert len(watch.of(Pose)) == len(played())
    reasons = [d.reason for d in dead_letters(broker, "animator")]
    assert "message of game 'other' on the topic of game 'g2'" in reasons
    assert any("not msgpack" in r for r in reasons)
    assert any("at cell 0, which is not a hole" in r for r in reasons)
    assert len(reasons) == 3


def earlier_claim(broker: MemoryBroker, game_id: str, ts: float) -> None:
    old = publisher(broker, "animator")
    old.publish(tp.claim(game_id, "animator"), GameClaim(
        game_id=game_id, service="animator", instance="a1", since=WALL - 3600, progress=40, realtime=False, fps=60,
        ts=ts))


def test_a_restarted_animator_asks_again_for_the_plans_of_its_recent_games(broker: MemoryBroker) -> None:
    earlier_claim(broker, "g3", WALL - 1)
    svc = animator(broker)
    try:
        (resend,) = sent(broker, PlanResend, tp.game("g3", "resend"))
        assert resend.instance == "a1" and resend.from_index == 0 and resend.realtime is False
        assert svc.own.mine() == frozenset({"g3"})
    finally:
        svc.close()


def test_a_restarted_animator_lets_a_game_go_when_its_claim_is_too_old(broker: MemoryBroker) -> None:
    earlier_claim(broker, "g4", WALL - RESUME_WINDOW_S - 1)
    svc = animator(broker)
    try:
        assert sent(broker, PlanResend) == []
        assert tp.claim("g4", "animator") not in broker.retained and not svc.own.mine()
    finally:
        svc.close()


def test_the_board_log_follows_the_poses_sent_and_holds_every_event_of_the_game(
        broker: MemoryBroker, service: AnimatorService) -> None:
    poses, logs = Watch(broker, tp.game("g2", "pose")), Watch(broker, tp.game("g2", "board"))
    publish_game(broker, "g2")
    assert poses.wait_for(last_pose)
    played_events = [e for p in poses.of(Pose) for e in p.events]
    assert wait_until(lambda: (lambda b: b is not None and b.events == played_events)(
        retained(broker, tp.game("g2", "board"), BoardLog)))
    sent_frames = {p.frame: p for p in poses.of(Pose)}
    for board_log in logs.of(BoardLog):  # each log is what the poses up to its frame said, never more
        assert board_log.events == [e for f, p in sorted(sent_frames.items()) if f <= board_log.frame
                                    for e in p.events]
    assert logs.of(BoardLog)[0].frame == 0 and logs.of(BoardLog)[0].events == []
    assert len(logs.of(BoardLog)) == 1 + sum(1 for p in poses.of(Pose) if p.events)


def test_a_board_log_keeps_the_events_of_frames_evaluated_but_not_yet_sent_until_they_are() -> None:
    from pegtwin.animator.boardlog import BoardLogKeeper
    from pegtwin.animator.evaluator import evaluate_plan

    _, plan = game()
    batches = evaluate_plan(evaluator(), list(plan))
    keeper = BoardLogKeeper("g1")
    for batch in batches:
        keeper.evaluated(batch)
    frames = [f for b in batches for f in b.frame]
    events = {f: ev for b in batches for f, ev in zip(b.frame, b.events, strict=True)}
    first_event = min(f for f, ev in events.items() if ev)
    assert keeper.sent(0) and keeper.message().events == []
    assert not keeper.sent(first_event - 1)
    assert keeper.sent(first_event + 3)  # a resumed game sends from here: the skipped frames' events count
    assert keeper.message().events == events[first_event] and keeper.message().frame == first_event
    assert keeper.sent(frames[-1])
    assert keeper.message().events == [e for f in frames for e in events[f]]
