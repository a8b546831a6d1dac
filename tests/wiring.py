"""The animator's and the planner's services started on the in-memory bus (``tests/memorybus.py``), for the
wiring tests of one service and of several services together."""

from __future__ import annotations

from pegtwin.animator.clips import load_clips
from pegtwin.animator.service import AnimatorService
from pegtwin.animator.skeleton import load_skeleton
from pegtwin.boards import load_board
from pegtwin.bus.memory import MemoryBroker
from pegtwin.contracts import PlanSegment, Pose
from pegtwin.contracts import topics as t
from pegtwin.planner.service import PlannerService
from pegtwin.statemachine import load_states
from tests.helpers import FakeClock
from tests.memorybus import sent

WALL = 2_000_000_000.0  # the animator's wall clock, which stamps every pose's ts


def animator(broker: MemoryBroker, instance: str = "a1", wall: float = WALL) -> AnimatorService:
    skel = load_skeleton()
    bus = broker.bus("animator", instance)
    service = AnimatorService(bus, skel, load_clips(skel), load_states(), load_board(), wall=lambda: wall)
    bus.start()
    return service


def last_pose(items: list[tuple[str, object]]) -> bool:
    return any(isinstance(m, Pose) and m.last for _, m in items)


def planner(broker: MemoryBroker, instance: str = "p1") -> PlannerService:
    bus = broker.bus("planner", instance)
    service = PlannerService(bus, clock=FakeClock(1000.0))
    bus.start()
    return service


def plan(broker: MemoryBroker, game_id: str, topic: str | None = None) -> list[PlanSegment]:
    """The plan segments of ``game_id`` the planner published (on its plan topic, or on ``topic``)."""
    return [s for s in sent(broker, PlanSegment, topic or t.game(game_id, "plan")) if s.game_id == game_id]
