"""The twin fidelity checker: is a pose stream true to its game, judged from the messages alone?

Input is what any subscriber sees: the retained scene (skeleton and board), the
solver's solution or moves, and the poses.  Forward kinematics of the scene's
skeleton (``kinematics.Rig`` at every grab and release; the same math compiled
over all frames for the per-frame rules) gives the hands and feet.  The rules:
the hand is within 3 cm of the peg top at every grab and the peg within 1 cm of
its hole at every release; a held peg stays at the hand; every state change is
a Table I edge whose condition holds on the pose's parameters; the board that
the pose events imply equals the solver's board after every move; the root is
never faster than the fastest primitive; no foot goes below the board.  The
first violation, in frame order, is the verdict.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import partial
from typing import NoReturn

import numpy as np

from ..contracts import Message, Move, Pose, Scene, Solution
from ..contracts import topics as tp
from ..kinematics import Rig, unpack_rotations
from ..planner.library import load_library
from ..statemachine import StateMachine, load_states
from .kernels import forward_batch

Fail = Callable[[str], NoReturn]


@dataclass(frozen=True)
class Limits:
    grab_m: float = 0.03  # hand to peg top at a grab
    release_m: float = 0.01  # peg to its hole at a release
    attach_m: float = 0.005  # held peg to the hand that holds it
    foot_m: float = 0.001  # how far a foot may dip below the board top (rounding)
    speed_slack: float = 0.02  # fraction over the fastest primitive's speed


@dataclass(frozen=True)
class Violation:
    game_id: str
    frame: int | None
    t: float | None
    rule: str
    detail: str

    def __str__(self) -> str:
        where = f"frame {self.frame} (t={self.t:.3f} s)" if self.frame is not None and self.t is not None else "stream"
        return f"game {self.game_id}: {where}: {self.rule}: {self.detail}"


@dataclass
class GameReport:
    game_id: str
    poses: int = 0
    moves: int = 0
    events: int = 0
    violation: Violation | None = None

    @property
    def ok(self) -> bool:
        return self.violation is None

    def summary(self) -> str:
        if self.violation is not None:
            return f"FAIL {self.violation}"
        return f"ok game {self.game_id}: {self.poses} poses, {self.moves} moves, {self.events} board events"


@dataclass
class _Game:
    solution: Solution | None = None
    moves: dict[int, Move] = field(default_factory=dict)
    poses: list[Pose] = field(default_factory=list)


class _Stop(Exception):
    def __init__(self, violation: Violation) -> None:
        self.violation = violation


class Collector:
    """Gathers decoded messages by game; live mode feeds it from the bus, files from a recording."""

    def __init__(self) -> None:
        self.scene: Scene | None = None
        self.games: dict[str, _Game] = {}

    def feed(self, topic: str, msg: Message) -> None:
        if isinstance(msg, Scene):
            self.scene = msg
            return
        gid = tp.game_id_of(topic)
        if gid is None:
            return
        if isinstance(msg, Pose | Solution | Move):
            game = self.games.setdefault(gid, _Game())
            if isinstance(msg, Pose):
                game.poses.append(msg)
            elif isinstance(msg, Solution):
                game.solution = msg
            else:
                game.moves.setdefault(msg.seq, msg)

    def finished(self, game_id: str) -> bool:
        g = self.games.get(game_id)
        return bool(g and g.poses and g.poses[-1].last)


class Checker:
    """Applies the rules to one game's messages."""

    def __init__(self, scene: Scene, machine: StateMachine | None = None, max_speed: float | None = None,
                 limits: Limits | None = None) -> None:
        self.scene = scene
        self.rig = Rig(scene.skeleton)
        self.machine = machine or load_states()
        self.max_speed = max_speed if max_speed is not None else load_library().max_root_speed
        self.limits = limits or Limits()
        b = scene.board
        self.cells = {c.cell: np.array((c.x, c.y, c.z)) for c in b.cells}
        self.peg_h = b.peg_height
        self.top = b.top_y
        self.hands = [self.rig.index[h] for h in scene.skeleton.hands]
        self.feet = [self.rig.index[f] for f in scene.skeleton.feet]
        self.clearance = scene.skeleton.foot_clearance
        self.up = np.array((0.0, self.peg_h, 0.0))

    def check(self, game_id: str, game: _Game) -> GameReport:
        report = GameReport(game_id, poses=len(game.poses))
        try:
            self._check(game_id, game, report)
        except _Stop as stop:
            report.violation = stop.violation
        return report

    # --- rules ---------------------------------------------------------------------------------

    def _solver_boards(self, gid: str, game: _Game) -> list[frozenset[int]]:
        if game.solution is not None:
            start = set(game.solution.start)
            steps = [(m.from_cell, m.over_cell, m.to_cell) for m in game.solution.moves]
        elif game.moves:
            seqs = sorted(game.moves)
            if seqs != list(range(1, len(seqs) + 1)):
                raise _Stop(Violation(gid, None, None, "moves", f"move numbers {seqs} have a gap"))
            start = set(self.scene.board.start)
            steps = [(game.moves[s].from_cell, game.moves[s].over_cell, game.moves[s].to_cell) for s in seqs]
        else:
            raise _Stop(Violation(gid, None, None, "solver", "neither a solution nor moves of the game were seen"))
        boards = [frozenset(start)]
        occ = set(start)
        for i, (f, o, t) in enumerate(steps, start=1):
            if f not in occ or o not in occ or t in occ:
                raise _Stop(Violation(gid, None, None, "solver", f"move {i} ({f} over {o} to {t}) is not legal"))
            occ -= {f, o}
            occ.add(t)
            boards.append(frozenset(occ))
        return boards

    def _check(self, gid: str, game: _Game, report: GameReport) -> None:
        lim = self.limits
        boards = self._solver_boards(gid, game)
        report.moves = len(boards) - 1
        poses = game.poses
        if not poses:
            raise _Stop(Violation(gid, None, None, "poses", "no poses"))
        n = len(self.rig)
        try:
            local = np.stack([unpack_rotations(p.rotations, n) for p in poses])
        except ValueError as exc:
            raise _Stop(Violation(gid, None, None, "poses", str(exc))) from None
        root_pos = np.array([p.root_pos for p in poses], dtype=np.float64)
        root_rot = np.array([p.root_rot for p in poses], dtype=np.float64)
        pos, _ = forward_batch(self.rig.parents, self.rig.offsets, root_pos, root_rot, local)

        def fail(i: int, rule: str, detail: str) -> NoReturn:
            raise _Stop(Violation(gid, poses[i].frame, poses[i].t, rule, detail))

        pegs: dict[int, int] = {c: c for c in boards[0]}  # cell -> peg, named by its starting cell
        held: int | None = None
        move = 0  # moves completed in the stream, judged when the seq moves on
        if poses[0].frame != 0:
            fail(0, "frames", f"the stream starts at frame {poses[0].frame}: earlier poses were not seen")
        for i, p in enumerate(poses):
            if i and p.frame != poses[i - 1].frame + 1:
                fail(i, "frames", f"frame {poses[i - 1].frame + 1} is missing or out of order (got {p.frame})")
            if i:
                self._state_change(poses[i - 1], p, partial(fail, i, "state"))
                dt = p.t - poses[i - 1].t
                d = float(np.hypot(*(root_pos[i, [0, 2]] - root_pos[i - 1, [0, 2]])))
                if dt <= 0:
                    fail(i, "time", f"t does not grow ({poses[i - 1].t} then {p.t})")
                if d / dt > self.max_speed * (1 + lim.speed_slack) + 1e-6:
                    fail(i, "speed", f"root moves at {d / dt:.2f} m/s, the fastest primitive allows {self.max_speed}")
                if p.seq != poses[i - 1].seq:
                    move = self._move_done(poses[i - 1].seq, p.seq, move, pegs, held, boards, partial(fail, i, "board"))
            for f in self.feet:
                low = pos[i, f, 1] - self.clearance - self.top
                if low < -lim.foot_m:
                    fail(i, "foot", f"{self.rig.names[f]} is {-low * 100:.1f} cm below the board")
            hand_pos = None
            for ev in p.events:
                report.events += 1
                if ev.cell not in self.cells:
                    fail(i, "event", f"{ev.kind} at cell {ev.cell}, which is not a hole")
                cell = self.cells[ev.cell]
                if ev.kind == "grab":
                    if held is not None:
                        fail(i, "grab", f"grabs peg {ev.peg} while holding peg {held}")
                    if pegs.get(ev.cell) != ev.peg:
                        fail(i, "board", f"grabs peg {ev.peg} at cell {ev.cell}, which holds {pegs.get(ev.cell)}")
                    hand_pos = self._hands(p)
                    gap = min(float(np.linalg.norm(h - (cell + self.up))) for h in hand_pos)
                    if gap > lim.grab_m:
                        fail(i, "grab", f"hand is {gap * 100:.1f} cm from the top of peg {ev.peg} at cell {ev.cell}")
                    del pegs[ev.cell]
                    held = ev.peg
                elif ev.kind == "release":
                    if held != ev.peg:
                        fail(i, "release", f"releases peg {ev.peg} but holds {held}")
                    if ev.cell in pegs:
                        fail(i, "board", f"releases peg {ev.peg} into cell {ev.cell}, which holds peg {pegs[ev.cell]}")
                    if p.held_pos is not None:
                        peg_at = np.array(p.held_pos)
                    else:
                        hand_pos = hand_pos or self._hands(p)
                        peg_at = min(hand_pos, key=lambda h: float(np.linalg.norm(h - self.up - cell))) - self.up
                    gap = float(np.linalg.norm(peg_at - cell))
                    if gap > lim.release_m:
                        fail(i, "release", f"peg {ev.peg} is {gap * 100:.1f} cm from its hole {ev.cell}")
                    pegs[ev.cell] = ev.peg
                    held = None
                else:
                    if pegs.get(ev.cell) != ev.peg:
                        fail(i, "board", f"removes peg {ev.peg} at cell {ev.cell}, which holds {pegs.get(ev.cell)}")
                    del pegs[ev.cell]
            released = next((e.peg for e in p.events if e.kind == "release"), None)
            expected = held if released is None else released
            if p.held_peg != expected and not (released is not None and p.held_peg is None):
                fail(i, "held", f"pose says peg {p.held_peg} is held, the events say {expected}")
            if p.held_peg is not None:
                if p.held_pos is None:
                    fail(i, "held", f"peg {p.held_peg} is held but has no position")
                at = np.array(p.held_pos) + self.up
                gap = min(float(np.linalg.norm(pos[i, h] - at)) for h in self.hands)
                if gap > lim.attach_m:
                    fail(i, "held", f"peg {p.held_peg} is {gap * 100:.1f} cm from the hand holding it")
        last = poses[-1]
        if not last.last:
            raise _Stop(Violation(gid, last.frame, last.t, "end", "the stream ends without its last pose"))
        i = len(poses) - 1
        move = self._move_done(last.seq, last.seq + 1, move, pegs, held, boards, partial(fail, i, "board"))
        if move != len(boards) - 1:
            fail(i, "board", f"the stream played {move} of the game's {len(boards) - 1} moves")

    def _hands(self, p: Pose) -> list[np.ndarray]:
        local = unpack_rotations(p.rotations, len(self.rig))
        pos, _ = self.rig.forward(p.root_pos, p.root_rot, local)
        return [pos[h] for h in self.hands]

    def _state_change(self, a: Pose, b: Pose, fail: Fail) -> None:
        if a.state == b.state:
            return
        values = {prm.name: getattr(b, prm.field) for prm in self.machine.parameters}
        for t in self.machine.transitions:
            if t.src == a.state and t.dst == b.state:
                if all(c.holds(values) for c in t.when):
                    return
                fail(f"{a.state} -> {b.state} with {values}: the Table I condition does not hold")
        fail(f"{a.state} -> {b.state} is not a Table I edge")

    @staticmethod
    def _move_done(seq: int, nxt: int, move: int, pegs: dict[int, int], held: int | None,
                   boards: list[frozenset[int]], fail: Fail) -> int:
        """The stream left move ``seq``: its board must be the solver's after that move."""
        if seq == 0:
            return move
        if nxt < seq:
            fail(f"move number goes back from {seq} to {nxt}")
        if seq != move + 1:
            fail(f"move {seq} follows move {move}")
        if seq >= len(boards):
            fail(f"move {seq} is past the solver's {len(boards) - 1} moves")
        if held is not None:
            fail(f"move {seq} ends with peg {held} still in hand")
        implied = frozenset(pegs)
        want = boards[seq]
        if implied != want:
            extra, missing = sorted(implied - want), sorted(want - implied)
            fail(f"after move {seq} the poses imply pegs at {extra} that the solver removed"
                 f" and no pegs at {missing} that it has")
        return seq


def check_messages(messages: Iterable[tuple[str, Message]], game_id: str | None = None,
                   machine: StateMachine | None = None, max_speed: float | None = None,
                   limits: Limits | None = None) -> list[GameReport]:
    """Check every game with poses in ``messages`` (or just ``game_id``); one report a game."""
    col = Collector()
    for topic, msg in messages:
        col.feed(topic, msg)
    return check_collected(col, game_id, machine, max_speed, limits)


def check_collected(col: Collector, game_id: str | None = None, machine: StateMachine | None = None,
                    max_speed: float | None = None, limits: Limits | None = None) -> list[GameReport]:
    ids = [game_id] if game_id is not None else sorted(g for g, v in col.games.items() if v.poses)
    if not ids:
        return [GameReport("-", violation=Violation("-", None, None, "poses", "no game with poses was seen"))]
    if col.scene is None:
        return [GameReport(g, violation=Violation(g, None, None, "scene", "no scene message was seen")) for g in ids]
    try:
        checker = Checker(col.scene, machine, max_speed, limits)
    except (KeyError, ValueError) as exc:
        why = f"the scene's skeleton cannot be posed: {exc}"
        return [GameReport(g, violation=Violation(g, None, None, "scene", why)) for g in ids]
    return [checker.check(g, col.games.get(g, _Game())) for g in ids]
