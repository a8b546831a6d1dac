"""An independent check of a plan against the game it should play.

It trusts nothing the planner computed: it replays the board from the start
position through the plan's own events, drives the Table I state machine with
the plan's own parameters, and measures the plan's own path points against the
pegs that stand while they are walked. Used by the tests on real games and by
``pegtwin plan --check``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence

from ..boards import Board, load_board
from ..contracts.plan import PlanEvent, PlanSegment
from ..game.ledger import LedgerError, PegLedger
from ..game.rules import Jump
from ..planner.library import Library, load_library
from ..planner.paths import Point, WalkGraph, segment_distance, walk_graph
from ..statemachine import StateMachine, load_states

TIME_TOL = 1e-6
SPACE_TOL = 1e-6
SPEED_TOL = 1.02  # the fastest chord may exceed the fastest primitive by 2% (discretisation)

def check_plan(segments: Sequence[PlanSegment], moves: Sequence[Jump], *, start: Iterable[int] | None = None,
               board: Board | None = None, library: Library | None = None, machine: StateMachine | None = None,
               complete: bool = True) -> list[str]:
    """Every way the plan fails the game, as one line each; empty when it is right.

    ``complete``: the plan should end (score, dance, last) after the final move; False checks a prefix.
    """
    board = board or load_board()
    library = library or load_library()
    machine = machine or load_states()
    problems: list[str] = []
    if not segments:
        return ["the plan is empty"]
    problems += _structure(segments, library, complete)
    problems += _states(segments, machine, complete)
    problems += _board(segments, moves, board, library, start, complete)
    return problems


def _structure(segments: Sequence[PlanSegment], library: Library, complete: bool) -> list[str]:
    out = []
    game = segments[0].game_id
    end = 0.0
    last_seq = 0
    for i, seg in enumerate(segments):
        where = f"segment {i}"
        if seg.index != i:
            out.append(f"{where}: index {seg.index}, expected {i}")
        if seg.game_id != game:
            out.append(f"{where}: game {seg.game_id!r} in a plan of {game!r}")
        if abs(seg.t0 - end) > TIME_TOL:
            out.append(f"{where}: starts at {seg.t0:.6f}s, the previous one ends at {end:.6f}s")
        end = seg.t0 + seg.duration
        if seg.seq < last_seq:
            out.append(f"{where}: move {seg.seq} after move {last_seq}")
        last_seq = seg.seq
        if seg.state != library[seg.primitive].state:
            out.append(f"{where}: {seg.primitive} plays in {library[seg.primitive].state}, not {seg.state}")
        for label, times in (("params", [k.t for k in seg.params]), ("path", [p.t for p in seg.path]),
                             ("events", [e.t for e in seg.events])):
            if times and (any(b < a for a, b in itertools.pairwise(times))
                          or times[-1] > seg.duration + TIME_TOL):
                out.append(f"{where}: {label} times are not ordered within the segment's {seg.duration:.3f}s")
            if label != "events" and (not times or times[0] > TIME_TOL):
                out.append(f"{where}: {label} do not start at the segment's start")
        if seg.last and i != len(segments) - 1:
            out.append(f"{where}: marked last but {len(segments) - 1 - i} segments follow")
    if complete and not segments[-1].last:
        out.append(f"segment {len(segments) - 1}: the final segment is not marked last")
    return out


def _states(segments: Sequence[PlanSegment], machine: StateMachine, complete: bool) -> list[str]:
    """Segment states change only along Table I; the parameters themselves drive the machine there."""
    out = []
    declared = machine.initial
    driven = machine.initial
    for i, seg in enumerate(segments):
        if seg.state != declared:
            if declared == machine.final:
                out.append(f"segment {i}: {seg.state} after the final {machine.final}")
            elif not machine.is_edge(declared, seg.state):
                out.append(f"segment {i}: {declared} -> {seg.state} is not a Table I transition")
            declared = seg.state
        visited: set[str] = set()
        for key in seg.params:
            states = machine.settle(driven, machine.values(key))
            visited.update(states)
            driven = states[-1]
        if seg.state not in visited:
            out.append(f"segment {i}: its parameters never bring the animator into {seg.state} "
                       f"(it goes through {', '.join(sorted(visited))})")
    if complete and (declared != machine.final or driven != machine.final):
        out.append(f"the plan ends in {declared} (parameters: {driven}), not {machine.final}")
    return out


def _board(segments: Sequence[PlanSegment], moves: Sequence[Jump], board: Board, library: Library,
           start: Iterable[int] | None, complete: bool) -> list[str]:
    """Replay the events on the board; check grabs, releases, removals, reach, path, speed and clearance."""
    out: list[str] = []
    graph = walk_graph(board, library)
    clearance = board.geometry.peg_radius + library.body_radius
    ledger = PegLedger(board.start if start is None else start)
    done: dict[int, list[str]] = {}  # move -> kinds of its events, in order
    release_at: dict[int, float] = {}
    prev: PlanSegment | None = None
    for i, seg in enumerate(segments):
        where = f"segment {i}"
        if seg.held != ledger.held:
            out.append(f"{where}: says peg {seg.held} is in hand, the events say {ledger.held}")
        standing_before = ledger.occupied
        if not seg.path:
            out.append(f"{where}: has no path")
            continue
        problems = [_continuity(prev, seg), _root_speed(seg, library), _walk_area(seg, graph)]
        prev = seg
        for ev in sorted(seg.events, key=lambda e: e.t):
            problems += [_event(ev, seg, moves, ledger, release_at), *_hand_at_cell(ev, seg, board, library)]
            done.setdefault(seg.seq, []).append(ev.kind)
        problems.append(_collision(seg, [graph.cell_pos[c] for c in standing_before | ledger.occupied], clearance))
        out += [f"{where}: {problem}" for problem in problems if problem]
    return out + _every_move_played(segments, moves, done, complete)


def _continuity(prev: PlanSegment | None, seg: PlanSegment) -> str | None:
    """A segment starts where (and facing as) the one before it ends."""
    if prev is None or not prev.path:
        return None
    first, end = seg.path[0], prev.path[-1]
    if math.hypot(first.x - end.x, first.z - end.z) > SPACE_TOL or abs(first.heading - end.heading) > 1e-6:
        return "the root jumps from the previous segment's end"
    return None


def _root_speed(seg: PlanSegment, library: Library) -> str | None:
    """The root stands still in a primitive without locomotion and is never faster than the fastest primitive."""
    moving = library[seg.primitive].locomotion is not None
    fastest = library.max_root_speed * SPEED_TOL
    for a, b in itertools.pairwise(seg.path):
        dist = math.hypot(b.x - a.x, b.z - a.z)
        if not moving and dist > SPACE_TOL:
            return f"the root moves during {seg.primitive} at t={a.t:.3f}s"
        if dist > SPACE_TOL and (b.t - a.t <= 0 or dist / (b.t - a.t) > fastest):
            return (f"the root moves at {dist / max(b.t - a.t, 1e-12):.2f} m/s at t={a.t:.3f}s, "
                    f"faster than {library.max_root_speed} m/s")
    return None


def _walk_area(seg: PlanSegment, graph: WalkGraph) -> str | None:
    """The root stays inside the walk area."""
    for p in seg.path:
        if not graph.inside(p.x, p.z):
            return f"the root leaves the walk area at ({p.x:.3f}, {p.z:.3f})"
    return None


def _hand_at_cell(ev: PlanEvent, seg: PlanSegment, board: Board, library: Library) -> list[str]:
    """At a grab or release the hand targets the peg top of the event's cell, from within reach."""
    if ev.kind not in ("grab", "release"):
        return []
    out = []
    cx, _, cz = board.world(ev.cell)
    expect = (cx, board.geometry.top_y + board.geometry.peg_height, cz)
    if seg.target is None or max(abs(u - v) for u, v in zip(seg.target, expect, strict=True)) > 1e-6:
        out.append(f"{ev.kind} at cell {ev.cell} but the hand target is {seg.target}")
    x, z = _root_at(seg, ev.t)
    reach = math.hypot(x - cx, z - cz)
    lo, hi = library.reach
    if not lo - 1e-6 <= reach <= hi + 1e-6:
        out.append(f"{ev.kind} at cell {ev.cell} from {reach:.3f} m away, outside reach {lo}-{hi}")
    return out


def _every_move_played(segments: Sequence[PlanSegment], moves: Sequence[Jump], done: dict[int, list[str]],
                       complete: bool) -> list[str]:
    """Each move of the game (of the prefix, when not ``complete``) is a grab, a release and a removal."""
    out = []
    planned = max(s.seq for s in segments)
    expected = len(moves) if complete else planned
    if planned > len(moves):
        out.append(f"the plan has move {planned}, the game only {len(moves)}")
    for k in range(1, expected + 1):
        if done.get(k) != ["grab", "release", "remove"]:
            out.append(f"move {k}: events {done.get(k, [])}, expected grab, release, remove")
    return out


def _event(ev: PlanEvent, seg: PlanSegment, moves: Sequence[Jump], ledger: PegLedger,
           release_at: dict[int, float]) -> str | None:
    """Apply one event to the ledger; the problem, or None (a refused event leaves the ledger as it was)."""
    if not 1 <= seg.seq <= len(moves):
        return f"{ev.kind} in move {seg.seq}, which the game does not have"
    f, o, t = moves[seg.seq - 1]
    at = seg.t0 + ev.t
    expected = {"grab": (f, "grabs at cell {cell}, the move starts at {want}"),
                "release": (t, "releases peg {peg} at cell {cell}, the move ends at {want}"),
                "remove": (o, "removes the peg at cell {cell}, the move jumps {want}")}
    want, wrong_cell = expected[ev.kind]
    if ev.cell != want:
        return wrong_cell.format(cell=ev.cell, want=want, peg=ev.peg)
    if ev.kind == "remove" and (seg.seq not in release_at or abs(release_at[seg.seq] - at) > TIME_TOL):
        return f"removes peg {ev.peg} at {at:.3f}s, not when the moving peg is placed"
    try:
        ledger.apply(ev.kind, ev.peg, ev.cell)
    except LedgerError as exc:
        return str(exc)
    if ev.kind == "release":
        release_at[seg.seq] = at
    return None


def _root_at(seg: PlanSegment, t: float) -> Point:
    pts = seg.path
    for a, b in itertools.pairwise(pts):
        if a.t <= t <= b.t:
            u = 0.0 if b.t == a.t else (t - a.t) / (b.t - a.t)
            return (a.x + u * (b.x - a.x), a.z + u * (b.z - a.z))
    return (pts[-1].x, pts[-1].z)


def _collision(seg: PlanSegment, obstacles: Sequence[Point], clearance: float) -> str | None:
    pts = seg.path
    pairs = list(itertools.pairwise(pts)) or [(pts[0], pts[0])]
    for a, b in pairs:
        for px, pz in obstacles:
            d = segment_distance(px, pz, a.x, a.z, b.x, b.z)
            if d < clearance - SPACE_TOL:
                return (f"the root passes {d:.3f} m from the peg at ({px:.2f}, {pz:.2f}) between t={a.t:.3f}s "
                        f"and {b.t:.3f}s, closer than {clearance:.3f} m")
    return None
