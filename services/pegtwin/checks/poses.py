"""The twin fidelity checker: is a pose stream true to its game, judged from the messages alone?

Input is what any subscriber sees: the retained scene (skeleton and board), the
solver's solution or moves, and the poses.  Forward kinematics of the scene's
skeleton (``kinematics.Rig`` at every grab and release; the same math compiled
over all frames for the per-frame rules) gives the hands.  The rules:
the hand is within 3 cm of the peg top at every grab and the peg within 1 cm of
its hole at every release; a held peg stays at the hand; every state change is
a Table I edge whose condition holds on the pose's parameters; the board that
the pose events imply equals the solver's board after every move; the root is
never faster than the fastest primitive.  The first violation, in frame order,
is the verdict.  How the body moves (joint speeds, planted feet, feet in the
board) is :mod:`.motion`'s to judge; ``pegtwin check`` runs both.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import partial
from typing import NoReturn

import numpy as np

from ..animator.kernels import forward_batch
from ..contracts import BoardResync, Message, Move, Pose, Scene, Solution
from ..contracts import topics as tp
from ..contracts.pose import BoardEvent
from ..game.ledger import LedgerError, PegLedger
from ..game.rules import IllegalJump, apply_jump
from ..kinematics import Rig, unpack_rotations
from ..planner.library import load_library
from ..statemachine import StateMachine, load_states

Fail = Callable[[str], NoReturn]


@dataclass(frozen=True)
class Limits:
    grab_m: float = 0.03  # hand to peg top at a grab
    release_m: float = 0.01  # peg to its hole at a release
    attach_m: float = 0.005  # held peg to the hand that holds it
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
class GameMessages:
    """What a subscriber saw of one game: its solution, its moves by seq and its poses in arrival order."""

    solution: Solution | None = None
    moves: dict[int, Move] = field(default_factory=dict)
    poses: list[Pose] = field(default_factory=list)
    resyncs: dict[int, frozenset[int]] = field(default_factory=dict)  # a followed game's: moves before -> board


class _Stop(Exception):
    def __init__(self, violation: Violation) -> None:
        self.violation = violation


@dataclass
class _Run:
    """One game's stream being judged: its poses, the solver's board after each move, the joints of every frame
    and the ledger the pose events build."""

    gid: str
    poses: list[Pose]
    boards: list[frozenset[int]]
    pos: np.ndarray  # frames x joints x 3, world
    ledger: PegLedger
    resyncs: set[frozenset[int]] = field(default_factory=set)  # boards the solver took as new starts
    move: int = 0  # moves completed in the stream, judged when the seq moves on

    def fail(self, i: int, rule: str, detail: str) -> NoReturn:
        raise _Stop(Violation(self.gid, self.poses[i].frame, self.poses[i].t, rule, detail))


class Collector:
    """Gathers decoded messages by game; live mode feeds it from the bus, files from a recording."""

    def __init__(self) -> None:
        self.scene: Scene | None = None
        self.games: dict[str, GameMessages] = {}

    def feed(self, topic: str, msg: Message) -> None:
        if isinstance(msg, Scene):
            self.scene = msg
            return
        gid = tp.game_id_of(topic)
        if gid is None:
            return
        if isinstance(msg, Pose | Solution | Move | BoardResync):
            game = self.games.setdefault(gid, GameMessages())
            if isinstance(msg, BoardResync):
                game.resyncs[msg.moves_played] = frozenset(msg.cells)  # the last for a point counts
            elif isinstance(msg, Pose):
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
        self.hands = [self.rig.index[h] for h in scene.skeleton.hands]
        self.up = np.array((0.0, self.peg_h, 0.0))

    def check(self, game_id: str, game: GameMessages) -> GameReport:
        report = GameReport(game_id, poses=len(game.poses))
        try:
            self._check(game_id, game, report)
        except _Stop as stop:
            report.violation = stop.violation
        return report

    # --- rules ---------------------------------------------------------------------------------

    def _solver_boards(self, gid: str, game: GameMessages) -> list[frozenset[int]]:
        if game.solution is not None:
            start = frozenset(game.solution.start)
            steps = [(m.from_cell, m.over_cell, m.to_cell) for m in game.solution.moves]
        elif game.moves:
            seqs = sorted(game.moves)
            if seqs != list(range(1, len(seqs) + 1)):
                raise _Stop(Violation(gid, None, None, "moves", f"move numbers {seqs} have a gap"))
            start = frozenset(self.scene.board.start)
            steps = [(game.moves[s].from_cell, game.moves[s].over_cell, game.moves[s].to_cell) for s in seqs]
        else:
            raise _Stop(Violation(gid, None, None, "solver", "neither a solution nor moves of the game were seen"))
        boards = [game.resyncs.get(0, start)]
        for i, jump in enumerate(steps, start=1):
            try:  # the scene names the holes, not the jump lines: the pegs are what can be checked
                boards.append(apply_jump(None, boards[-1], jump))
            except IllegalJump as exc:
                f, o, t = jump
                raise _Stop(Violation(gid, None, None, "solver", f"move {i} ({f} over {o} to {t}) is not legal: "
                                                                 f"{exc}")) from None
            boards[-1] = game.resyncs.get(i, boards[-1])  # a resync after move i: the game goes on from there
        return boards

    def _check(self, gid: str, game: GameMessages, report: GameReport) -> None:
        boards = self._solver_boards(gid, game)
        report.moves = len(boards) - 1
        if not game.poses:
            raise _Stop(Violation(gid, None, None, "poses", "no poses"))
        first = frozenset(game.solution.start) if game.solution is not None else frozenset(self.scene.board.start)
        run = _Run(gid, game.poses, boards, self._forward(gid, game.poses), PegLedger(first),
                   set(game.resyncs.values()))
        if run.poses[0].frame != 0:
            run.fail(0, "frames", f"the stream starts at frame {run.poses[0].frame}: earlier poses were not seen")
        for i in range(len(run.poses)):
            if i:
                self._rule_frames(run, i)
                self._rule_state(run, i)
                self._rule_speed(run, i)
                self._rule_move_boards(run, i)
            self._rule_new_start(run, i)
            report.events += self._rule_events(run, i)
            self._rule_held(run, i)
        self._rule_end(run)

    def _forward(self, gid: str, poses: list[Pose]) -> np.ndarray:
        """World joint positions of every frame (frames x joints x 3)."""
        try:
            local = np.stack([unpack_rotations(p.rotations, len(self.rig)) for p in poses])
        except ValueError as exc:
            raise _Stop(Violation(gid, None, None, "poses", str(exc))) from None
        root_pos = np.array([p.root_pos for p in poses], dtype=np.float64)
        root_rot = np.array([p.root_rot for p in poses], dtype=np.float64)
        pos, _ = forward_batch(self.rig.parents, self.rig.offsets, root_pos, root_rot, local)
        return pos

    # --- one function per rule; each judges frame ``i`` of the run --------------------------------------------

    @staticmethod
    def _rule_frames(run: _Run, i: int) -> None:
        """Frames come one by one, none missing."""
        prev, p = run.poses[i - 1], run.poses[i]
        if p.frame != prev.frame + 1:
            run.fail(i, "frames", f"frame {prev.frame + 1} is missing or out of order (got {p.frame})")

    def _rule_state(self, run: _Run, i: int) -> None:
        """A state change is a Table I edge whose condition holds on the pose's parameters."""
        self._state_change(run.poses[i - 1], run.poses[i], partial(run.fail, i, "state"))

    def _rule_speed(self, run: _Run, i: int) -> None:
        """Time grows, and the root is never faster than the fastest primitive."""
        prev, p = run.poses[i - 1], run.poses[i]
        dt = p.t - prev.t
        if dt <= 0:
            run.fail(i, "time", f"t does not grow ({prev.t} then {p.t})")
        d = float(np.hypot(p.root_pos[0] - prev.root_pos[0], p.root_pos[2] - prev.root_pos[2]))
        if d / dt > self.max_speed * (1 + self.limits.speed_slack) + 1e-6:
            run.fail(i, "speed", f"root moves at {d / dt:.2f} m/s, the fastest primitive allows {self.max_speed}")

    def _rule_move_boards(self, run: _Run, i: int) -> None:
        """When the stream moves on to another move, the board it implies is the solver's."""
        prev, p = run.poses[i - 1], run.poses[i]
        if p.seq != prev.seq:
            run.move = self._move_done(prev.seq, p.seq, run.move, run.ledger, run.boards,
                                       partial(run.fail, i, "board"))

    @staticmethod
    def _rule_new_start(run: _Run, i: int) -> None:
        """A pose's new start is a board the solver resynced to, taken with nothing in hand."""
        p = run.poses[i]
        if p.board is None:
            return
        board = frozenset(p.board)
        if board not in run.resyncs:
            run.fail(i, "board", f"a new start at {sorted(board)} that no resync of the solver's named")
        if run.ledger.held is not None:
            run.fail(i, "held", f"a new start while peg {run.ledger.held} is in hand")
        run.ledger = PegLedger(board)

    def _rule_events(self, run: _Run, i: int) -> int:
        """Each board event is one the board allows, made by a hand at the peg (grab) or the peg at its hole
        (release); the number of events judged."""
        p = run.poses[i]
        hands: list[np.ndarray] | None = None
        for ev in p.events:
            if ev.cell not in self.cells:
                run.fail(i, "event", f"{ev.kind} at cell {ev.cell}, which is not a hole")
            if ev.kind == "grab":
                hands = hands or self._hands(p)
                self._rule_grab_reach(run, i, ev, hands)
            elif ev.kind == "release":
                hands = hands or self._hands(p)
                self._rule_release_place(run, i, ev, hands)
            try:
                run.ledger.apply(ev.kind, ev.peg, ev.cell)
            except LedgerError as exc:
                run.fail(i, ev.kind if exc.about == "hand" else "board", str(exc))
        return len(p.events)

    def _rule_grab_reach(self, run: _Run, i: int, ev: BoardEvent, hands: list[np.ndarray]) -> None:
        """At a grab a hand is at the peg top."""
        top = self.cells[ev.cell] + self.up
        gap = min(float(np.linalg.norm(h - top)) for h in hands)
        if run.ledger.held is None and run.ledger.pegs.get(ev.cell) == ev.peg and gap > self.limits.grab_m:
            run.fail(i, "grab", f"hand is {gap * 100:.1f} cm from the top of peg {ev.peg} at cell {ev.cell}")

    def _rule_release_place(self, run: _Run, i: int, ev: BoardEvent, hands: list[np.ndarray]) -> None:
        """At a release the peg is at its hole."""
        p, cell = run.poses[i], self.cells[ev.cell]
        if run.ledger.held != ev.peg or ev.cell in run.ledger.pegs:
            return  # the ledger names what is wrong
        if p.held_pos is not None:
            peg_at = np.array(p.held_pos)
        else:
            peg_at = min(hands, key=lambda h: float(np.linalg.norm(h - self.up - cell))) - self.up
        gap = float(np.linalg.norm(peg_at - cell))
        if gap > self.limits.release_m:
            run.fail(i, "release", f"peg {ev.peg} is {gap * 100:.1f} cm from its hole {ev.cell}")

    def _rule_held(self, run: _Run, i: int) -> None:
        """The pose's held peg is the one the events put in hand, and it stays at the hand."""
        p = run.poses[i]
        released = next((e.peg for e in p.events if e.kind == "release"), None)
        expected = run.ledger.held if released is None else released
        if p.held_peg != expected and not (released is not None and p.held_peg is None):
            run.fail(i, "held", f"pose says peg {p.held_peg} is held, the events say {expected}")
        if p.held_peg is None:
            return
        if p.held_pos is None:
            run.fail(i, "held", f"peg {p.held_peg} is held but has no position")
        at = np.array(p.held_pos) + self.up
        gap = min(float(np.linalg.norm(run.pos[i, h] - at)) for h in self.hands)
        if gap > self.limits.attach_m:
            run.fail(i, "held", f"peg {p.held_peg} is {gap * 100:.1f} cm from the hand holding it")

    def _rule_end(self, run: _Run) -> None:
        """The stream ends with its last pose, every move of the game played."""
        last, i = run.poses[-1], len(run.poses) - 1
        if not last.last:
            raise _Stop(Violation(run.gid, last.frame, last.t, "end", "the stream ends without its last pose"))
        run.move = self._move_done(last.seq, last.seq + 1, run.move, run.ledger, run.boards,
                                   partial(run.fail, i, "board"))
        if run.move != len(run.boards) - 1:
            run.fail(i, "board", f"the stream played {run.move} of the game's {len(run.boards) - 1} moves")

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
    def _move_done(seq: int, nxt: int, move: int, ledger: PegLedger, boards: list[frozenset[int]], fail: Fail) -> int:
        """The stream left move ``seq``: its board must be the solver's after that move."""
        if seq == 0:
            return move
        if nxt < seq:
            fail(f"move number goes back from {seq} to {nxt}")
        if seq != move + 1:
            fail(f"move {seq} follows move {move}")
        if seq >= len(boards):
            fail(f"move {seq} is past the solver's {len(boards) - 1} moves")
        if ledger.held is not None:
            fail(f"move {seq} ends with peg {ledger.held} still in hand")
        implied = ledger.occupied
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
    return [checker.check(g, col.games.get(g, GameMessages())) for g in ids]
