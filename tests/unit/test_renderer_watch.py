"""Render only what someone watches: the renderer's service.py on the in-memory bus with a fake clock.

Unwatched games are followed cheaply (board events applied, the newest pose kept) and never drawn; a watch
makes the instance that answers for the game draw its newest pose at once, and the game stops being drawn
when the watch's TTL has run out. A watched game that cannot keep up drops frames, never poses' board events,
and counts the drops.
"""

from __future__ import annotations

import pytest

from pegtwin.animator.scene import build_scene
from pegtwin.animator.skeleton import load_skeleton
from pegtwin.boards import load_board
from pegtwin.bus import rendezvous
from pegtwin.bus.memory import MemoryBroker
from pegtwin.contracts import Frame, GameClaim, Pose, RenderStats, Watch
from pegtwin.contracts import topics as tp
from pegtwin.renderer.board_state import BoardState
from pegtwin.renderer.scene import ViewOptions
from pegtwin.renderer.service import RendererService, ServiceOptions

from ..games import played
from ..helpers import FakeClock
from ..memorybus import publisher, retained, sent

pytestmark = pytest.mark.render

SCENE = build_scene(load_board(), load_skeleton().skeleton)
OPTIONS = ServiceOptions(view=ViewOptions(width=96, height=120, shadows=False))


def renderer(broker: MemoryBroker, clock: FakeClock, instance: str = "r1") -> RendererService:
    bus = broker.bus("renderer", instance)
    service = RendererService(bus, OPTIONS, render_thread=False, clock=clock)
    bus.start()
    return service


def poses(game_id: str) -> list[Pose]:
    return [p.model_copy(update={"game_id": game_id}) for p in played()]


def watch(broker: MemoryBroker, game_id: str, ttl_s: float = 5.0) -> None:
    publisher(broker, "client").publish(tp.game(game_id, "watch"), Watch(game_id=game_id, ttl_s=ttl_s,
                                                                          watcher="test"))


def test_an_unwatched_game_is_followed_but_not_drawn_until_watched_and_stops_when_the_watch_runs_out() -> None:
    broker, clock = MemoryBroker(), FakeClock(100.0)
    svc = renderer(broker, clock)
    try:
        animator = publisher(broker, "animator")
        animator.publish(tp.SCENE, SCENE)
        stream = poses("g1")
        for p in stream[:10]:
            animator.publish(tp.game("g1", "pose"), p)
        assert not svc.core.step()
        assert sent(broker, Frame) == []
        counts = svc.core.counts("g1")
        assert counts is not None and (counts.skipped, counts.dropped, counts.watched) == (10, 0, False)
        assert retained(broker, tp.claim("g1", "renderer"), GameClaim) is not None  # the game is held, not drawn

        watch(broker, "g1")
        assert svc.core.step()  # the newest pose, at once: no new pose needed
        (frame,) = sent(broker, Frame, tp.game("g1", "frame"))
        assert frame.frame == stream[9].frame
        animator.publish(tp.game("g1", "pose"), stream[10])
        clock.advance(4.9)
        assert svc.core.step()
        assert sent(broker, Frame, tp.game("g1", "frame"))[-1].frame == stream[10].frame

        clock.advance(0.2)  # 5.1 s after the only watch
        animator.publish(tp.game("g1", "pose"), stream[11])
        assert not svc.core.step()
        assert len(sent(broker, Frame, tp.game("g1", "frame"))) == 2
        counts = svc.core.counts("g1")
        assert counts is not None and not counts.watched and counts.skipped == 11

        watch(broker, "g1", ttl_s=2.0)  # repeated heartbeats keep it going
        assert svc.core.step()
        assert sent(broker, Frame, tp.game("g1", "frame"))[-1].frame == stream[11].frame
    finally:
        svc.close()


def test_a_game_that_ends_unwatched_is_released_without_a_frame() -> None:
    broker, clock = MemoryBroker(), FakeClock()
    svc = renderer(broker, clock)
    try:
        animator = publisher(broker, "animator")
        animator.publish(tp.SCENE, SCENE)
        stream = poses("g2")
        assert stream[-1].last
        for p in stream:
            animator.publish(tp.game("g2", "pose"), p)
        assert tp.claim("g2", "renderer") not in broker.retained
        assert svc.core.counts("g2") is None and not svc.core.step()
        assert sent(broker, Frame) == []
    finally:
        svc.close()


def test_a_watched_game_that_cannot_keep_up_drops_frames_not_board_events_and_counts_them() -> None:
    broker, clock = MemoryBroker(), FakeClock()
    svc = renderer(broker, clock)
    try:
        animator = publisher(broker, "animator")
        animator.publish(tp.SCENE, SCENE)
        watch(broker, "g3", ttl_s=60.0)
        stream = poses("g3")
        for p in stream[:-1]:  # all of them arrive before the render thread gets to draw one
            animator.publish(tp.game("g3", "pose"), p)
        counts = svc.core.counts("g3")
        assert counts is not None and counts.dropped == len(stream) - 2 and counts.skipped == 0
        assert svc.core.step()
        (stats,) = sent(broker, RenderStats, tp.game("g3", "stats"))
        assert stats.dropped == len(stream) - 2 and stats.frame == stream[-2].frame
        followed = BoardState.from_scene(SCENE)
        for p in stream[:-1]:
            followed.apply(p)
        drawn = svc.core.board_pegs("g3")
        assert drawn is not None and set(drawn) == set(followed.positions())  # every grab and removal applied
        assert len(drawn) < len(BoardState.from_scene(SCENE).positions())
    finally:
        svc.close()


def test_only_the_instance_that_answers_for_the_game_takes_its_watch() -> None:
    broker, clock = MemoryBroker(), FakeClock()
    names = ("r1", "r2")
    services = {n: renderer(broker, clock, n) for n in names}
    try:
        games = [f"w{i}" for i in range(6)]
        assert {rendezvous(g, set(names)) for g in games} == set(names)
        for g in games:
            watch(broker, g)
        for g in games:
            owner = rendezvous(g, set(names))
            assert [n for n, s in services.items() if s.core.watched(g)] == [owner]
        assert all(s.core.counts(g) is None for s in services.values() for g in games)  # a watch claims nothing
        assert not any(k.startswith(f"{tp.ROOT}/claims/") for k in broker.retained)
    finally:
        for s in services.values():
            s.close()
