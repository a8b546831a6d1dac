"""The plan checker finds each kind of fault planted in a correct plan (so a passing check means something)."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from pegtwin.boards import load_board
from pegtwin.checks.plan import check_plan
from pegtwin.contracts import ParamKey, PathPoint, PlanEvent, PlanSegment
from pegtwin.planner.plan import plan_game

from ..games import TABLE_VI

MOVES = TABLE_VI[:6]
Plan = list[PlanSegment]


@pytest.fixture(scope="module")
def plan() -> Plan:
    segs = plan_game("chk", MOVES)
    assert check_plan(segs, MOVES) == []
    return segs


def first(plan: Plan, primitive: str, seq: int = 2) -> int:
    return next(i for i, s in enumerate(plan) if s.primitive == primitive and s.seq == seq)


def replace(plan: Plan, i: int, **update: object) -> Plan:
    out = list(plan)
    out[i] = plan[i].model_copy(update=update)
    return out


def with_points(plan: Plan, offsets: list[float]) -> Plan:
    """Put the middle points of a run of move 2 at these x offsets from cell 17's peg (standing then)."""
    i = first(plan, "run")
    x, _, z = load_board().world(17)
    k = len(plan[i].path) // 2
    path = list(plan[i].path)
    for j, dx in enumerate(offsets, start=k):
        path[j] = PathPoint(t=path[j].t, x=x + dx, z=z, heading=path[j].heading)
    return replace(plan, i, path=path)


def through_peg(plan: Plan) -> Plan:
    """One point of a run right on a standing peg."""
    return with_points(plan, [0.0])


def chord_through_peg(plan: Plan) -> Plan:
    """Two points on either side of a peg: each point is clear, the line between them is not."""
    return with_points(plan, [-0.3, 0.3])


def too_fast(plan: Plan) -> Plan:
    """The point after the first step of a run reached almost at once."""
    i = first(plan, "run")
    path = list(plan[i].path)
    j = next(j for j in range(1, len(path)) if (path[j].x, path[j].z) != (path[j - 1].x, path[j - 1].z))
    path[j] = path[j].model_copy(update={"t": path[j - 1].t + 1e-4})
    return replace(plan, i, path=path)


def swap_events(kind: str, **update: object) -> Callable[[Plan], Plan]:
    def mutate(plan: Plan) -> Plan:
        i = next(i for i, s in enumerate(plan) if any(e.kind == kind for e in s.events) and s.seq == 2)
        events = [e.model_copy(update=update) if e.kind == kind else e for e in plan[i].events]
        return replace(plan, i, events=events)
    return mutate


def drop_event(kind: str) -> Callable[[Plan], Plan]:
    def mutate(plan: Plan) -> Plan:
        i = next(i for i, s in enumerate(plan) if any(e.kind == kind for e in s.events) and s.seq == 3)
        return replace(plan, i, events=[e for e in plan[i].events if e.kind != kind])
    return mutate


MUTATIONS: dict[str, tuple[Callable[[Plan], Plan], str]] = {
    "gap in time": (lambda p: replace(p, 5, t0=p[5].t0 + 0.01), "starts at"),
    "index skipped": (lambda p: replace(p, 4, index=5), "index 5, expected 4"),
    "not Table I": (lambda p: replace(p, first(p, "pick"), primitive="dance", state="Dance",
                                      params=[ParamKey(t=0, speed=0, throw=False, dance=1)]),
                    "after the final Dance"),
    "params do not drive the state": (
        lambda p: replace(p, first(p, "pick"), params=[ParamKey(t=0, speed=0, throw=False, dance=0)]),
        "never bring the animator into MiningLoop"),
    "speed never crosses 0.4": (
        lambda p: replace(p, first(p, "run"), params=[k.model_copy(update={"speed": min(k.speed, 0.39)})
                                                       for k in p[first(p, "run")].params]),
        "never bring the animator into RunForward"),
    "grab at the wrong cell": (swap_events("grab", cell=10), "grabs at cell 10"),
    "grab the wrong peg": (swap_events("grab", peg=3), "grabs peg 3"),
    "release at the wrong cell": (swap_events("release", cell=9), "the move ends at"),
    "remove too early": (swap_events("remove", t=0.0), "not when the moving peg is placed"),
    "remove missing": (drop_event("remove"), "expected grab, release, remove"),
    "grab missing": (drop_event("grab"), "releases peg"),
    "path point on a peg": (through_peg, "closer than"),
    "chord across a peg": (chord_through_peg, "closer than"),
    "teleport": (lambda p: replace(p, 7, path=[PathPoint(t=0, x=1.0, z=1.0, heading=p[7].path[0].heading)]),
                 "jumps from the previous segment"),
    "hand target off the peg": (lambda p: replace(p, first(p, "pick"), target=(0.0, 0.0, 0.0)), "hand target"),
    "wrong held peg": (lambda p: replace(p, first(p, "carry"), held=None), "in hand"),
    "too fast": (too_fast, "faster than"),
    "not last": (lambda p: replace(p, len(p) - 1, last=False), "not marked last"),
    "no dance": (lambda p: p[:-1], "not Dance"),
}


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_checker_finds_the_planted_fault(plan: Plan, name: str) -> None:
    mutate, expected = MUTATIONS[name]
    problems = check_plan(mutate(plan), MOVES)
    assert problems, f"{name}: not found"
    assert any(expected in p for p in problems), problems


def test_checker_sees_a_plan_of_another_game(plan: Plan) -> None:
    other = [*TABLE_VI[:5], TABLE_VI[6]]
    assert check_plan(plan, other)


def test_a_prefix_checks_when_not_complete(plan: Plan) -> None:
    prefix = [s for s in plan if s.seq <= 3 and not (s.seq == 3 and s.primitive == "idle")]
    assert check_plan(prefix, MOVES, complete=False) == []
    assert check_plan(prefix, MOVES)  # complete=True wants all six moves and the dance


def test_an_event_outside_any_move_is_reported(plan: Plan) -> None:
    bad = replace(plan, 0, events=[PlanEvent(t=0.1, kind="grab", peg=26, cell=26)])
    assert any("does not have" in p for p in check_plan(bad, MOVES))
