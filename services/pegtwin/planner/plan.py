"""Moves to plan segments, one move at a time (the paper's Algorithm 2 as a timed plan).

Each move becomes: run to a place beside the peg, pick it (grab when the hand
reaches the peg top), carry it to a place beside the target hole, place it
(release, and the jumped peg removed at the same instant), idle. The game opens
with an idle segment and closes with an idle (the score shown) and a dance.
:class:`GamePlanner` keeps the board, the pegs' identities, the avatar's place
and the clock between moves, so a service can publish each move's segments as
soon as the move arrives.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Sequence

from ..boards import Board, load_board
from ..contracts.plan import PlanEvent, PlanSegment, Primitive
from ..game.ledger import PegLedger
from ..game.rules import Jump, after, is_dead_end, legal_jumps, why_illegal
from ..statemachine import StateMachine, load_states
from .library import Library, load_library
from .paths import NoPath, Sample, WalkGraph, drive, heading_of, stand_still, walk_graph


class IllegalMove(ValueError):
    """A move the board does not allow now; the message says why."""


class GamePlanner:
    """The planning state of one game; :meth:`plan_move` then :meth:`finish`."""

    def __init__(self, game_id: str, *, board: Board | None = None, library: Library | None = None,
                 machine: StateMachine | None = None, start: Iterable[int] | None = None,
                 pacing: tuple[bool, int] = (True, 60)) -> None:
        self.game_id = game_id
        self.realtime, self.fps = pacing  # the request's, copied onto every segment for the animator
        self.board = board or load_board()
        self.library = library or load_library()
        self.machine = machine or load_states()
        self.graph: WalkGraph = walk_graph(self.board, self.library)
        cells = self.board.start if start is None else frozenset(start)
        bad = sorted(set(cells) - self.board.cell_set)
        if bad:
            raise IllegalMove(f"start board names cells that are not holes: {bad}")
        self.ledger = PegLedger(cells)
        self.start = frozenset(cells)
        self.node = self.graph.start
        self.heading = self.library.start_heading
        self.t = 0.0
        self.index = 0
        self.seq = 0  # last planned move
        self.finished = False
        self._check_library()

    def _check_library(self) -> None:
        enter = self.machine.threshold("Idle", "RunForward", "Speed")
        for name in ("run", "carry"):
            loco = self.library[name].locomotion
            assert loco is not None
            if self.library.speed_param(loco.min_peak) <= enter:
                raise ValueError(f"primitive {name}: min_peak Speed {self.library.speed_param(loco.min_peak):.3f} "
                                 f"does not exceed Table I's Idle->RunForward threshold {enter}")

    # --- board ---------------------------------------------------------------------------------------------------

    @property
    def pegs(self) -> dict[int, int]:
        """cell -> peg standing there, named by its starting cell."""
        return self.ledger.pegs

    def legal(self, jump: Jump) -> str | None:
        """Why ``jump`` cannot be played now, or None when it can."""
        return why_illegal(self.board, self.pegs, jump)

    @property
    def dead_end(self) -> bool:
        """No jump is left: the game is over."""
        return is_dead_end(self.board, self.pegs)

    def _mask(self, cells: Iterable[int]) -> int:
        mask = 0
        for c in cells:
            mask |= 1 << c
        return mask

    # --- segments ------------------------------------------------------------------------------------------------

    def _segment(self, primitive: Primitive, duration: float, samples: Sequence[Sample] | None = None, *,
                 events: Sequence[PlanEvent] = (), target: tuple[float, float, float] | None = None,
                 peg: int | None = None, cell: int | None = None, held: int | None = None,
                 last: bool = False, board: list[int] | None = None) -> PlanSegment:
        """The next segment; without ``samples`` the avatar stays where it stands, facing as it does."""
        if samples is None:
            x, z = self.graph.point(self.node)
            samples = [Sample(0.0, x, z, self.heading, 0.0)]
        duration = max(duration, samples[-1].t)
        spec = self.library[primitive]
        ref = self.library.speed_reference
        if spec.locomotion is not None:
            params = [{"t": s.t, "speed": s.speed / ref, "throw": spec.throw, "dance": spec.dance} for s in samples]
        else:
            params = [{"t": 0.0, "speed": 0.0, "throw": spec.throw, "dance": spec.dance}]
        # one validation of plain data for the whole segment: the fastest way through pydantic, and it still
        # refuses a non-finite number or a negative time should the arithmetic ever produce one
        seg = PlanSegment.model_validate({
            "game_id": self.game_id, "index": self.index, "seq": self.seq, "primitive": primitive,
            "state": spec.state, "t0": self.t, "duration": duration, "params": params,
            "path": [{"t": s.t, "x": s.x, "z": s.z, "heading": s.heading} for s in samples],
            "events": list(events), "target": target, "peg": peg, "cell": cell, "held": held, "last": last,
            "realtime": self.realtime, "fps": self.fps, "board": board,
        })
        end = samples[-1]
        self.index += 1
        self.t += duration
        self.heading = end.heading
        return seg

    def _peg_top(self, cell: int) -> tuple[float, float, float]:
        x, y, z = self.board.world(cell)
        return (x, y + self.board.geometry.peg_height, z)

    def _go(self, primitive: Primitive, cell: int, standing: Iterable[int], held: int | None,
            hurry: bool = False) -> list[PlanSegment]:
        """Run (or carry) to the best place beside ``cell`` (the nearest, in a hurry), ending face to it."""
        graph = self.graph
        standing = list(standing)
        occupied = self._mask(standing)
        others = occupied & ~(1 << cell)
        cost = 0.0 if hurry else self.library.free_side_cost
        goals = {n: cost * graph.pegs_near(n, others) for n in graph.stand[cell]}
        path = graph.search(self.node, goals, occupied)
        goal = path[-1]
        gx, gz = graph.point(goal)
        cx, cz = graph.cell_pos[cell]
        face = heading_of(cx - gx, cz - gz)
        spec = self.library[primitive]
        assert spec.locomotion is not None
        if len(path) == 1:  # already beside it: at most a turn on the spot, while idle
            if abs(math.remainder(face - self.heading, 2 * math.pi)) < 1e-6:
                return []
            turn = stand_still(gx, gz, self.heading, face, spec.locomotion.pivot_rate, self.library.path_dt)
            return [self._segment("idle", turn[-1].t, turn, cell=cell, held=held)]
        samples = drive(graph, path, self.heading, face, graph.pegs_xy(standing), spec.locomotion,
                        self.library.path_dt)
        self.node = goal
        return [self._segment(primitive, samples[-1].t, samples, cell=cell, held=held,
                              peg=held if held is not None else self.pegs.get(cell))]

    def opening(self, duration: float | None = None) -> list[PlanSegment]:
        """The first segment of the game (idle at the start place, the library's opening idle by default), once."""
        if self.index:
            return []
        return [self._segment("idle", self.library.opening_idle if duration is None else duration)]

    def plan_move(self, from_cell: int, over_cell: int, to_cell: int, seq: int | None = None, *,
                  hurry: bool = False) -> list[PlanSegment]:
        """The segments of the next move; raises IllegalMove and leaves the state untouched.

        ``hurry``: the avatar is behind the player of a followed game: it stands at the nearest place beside
        each peg (not the freest) and idles only a moment. Picks and places keep their time: played faster,
        their clips would move the body faster than a person believes (checks/motion.py).
        """
        if self.finished:
            raise IllegalMove("the game's plan is already finished")
        if seq is not None and seq != self.seq + 1:
            raise IllegalMove(f"move {seq} is not the next move ({self.seq + 1})")
        why = self.legal((from_cell, over_cell, to_cell))
        if why:
            raise IllegalMove(why)
        saved = (self.node, self.heading, self.t, self.index, self.seq)
        try:
            return self._plan_move(from_cell, over_cell, to_cell, hurry)
        except NoPath as exc:
            self.node, self.heading, self.t, self.index, self.seq = saved
            raise IllegalMove(f"move {from_cell}->{to_cell}: {exc}") from None

    def _plan_move(self, from_cell: int, over_cell: int, to_cell: int, hurry: bool = False) -> list[PlanSegment]:
        out = self.opening()
        self.seq += 1
        lib = self.library
        peg, jumped = self.pegs[from_cell], self.pegs[over_cell]
        out += self._go("run", from_cell, self.pegs, None, hurry)
        pick = lib["pick"]
        assert pick.contact is not None
        pick_s = pick.duration
        out.append(self._segment("pick", pick_s, target=self._peg_top(from_cell), peg=peg, cell=from_cell,
                              events=[PlanEvent(t=pick.contact * pick_s, kind="grab", peg=peg,
                                                cell=from_cell)]))
        out += self._go("carry", to_cell, [c for c in self.pegs if c != from_cell], peg, hurry)
        place = lib["place"]
        assert place.contact is not None
        place_s = place.duration
        t_release = place.contact * place_s
        out.append(self._segment("place", place_s, target=self._peg_top(to_cell), peg=peg, cell=to_cell,
                              held=peg, events=[PlanEvent(t=t_release, kind="release", peg=peg, cell=to_cell),
                                                PlanEvent(t=t_release, kind="remove", peg=jumped, cell=over_cell)]))
        self.ledger.play((from_cell, over_cell, to_cell))
        idle = lib["idle"].duration_range[0] if hurry else lib.idle_between_moves
        out.append(self._segment("idle", idle))
        return out

    def rebase(self, cells: Iterable[int]) -> list[PlanSegment]:
        """A followed game's resync: the board is ``cells`` from now on, each peg named again by its cell.

        One short idle segment carries the new board, so it takes effect in the pose stream right where the
        moves before it end.
        """
        board = frozenset(cells)
        bad = sorted(board - self.board.cell_set)
        if bad:
            raise IllegalMove(f"resync board names cells that are not holes: {bad}")
        if self.finished:
            raise IllegalMove("the game's plan is already finished")
        out = self.opening(self.library["idle"].duration_range[0])
        self.ledger = PegLedger(board)
        out.append(self._segment("idle", self.library["idle"].duration_range[0], board=sorted(board)))
        return out

    def finish(self) -> list[PlanSegment]:
        """The closing segments: idle while the score shows, then the dance (the last segment)."""
        if self.finished:
            return []
        out = self.opening()
        out.append(self._segment("idle", self.library.score_idle))
        out.append(self._segment("dance", self.library["dance"].duration, last=True))
        self.finished = True
        return out


def plan_game(game_id: str, moves: Sequence[Jump], *, board: Board | None = None, library: Library | None = None,
              start: Iterable[int] | None = None) -> list[PlanSegment]:
    """The whole plan of a game of (from, over, to) moves; raises IllegalMove naming the move."""
    planner = GamePlanner(game_id, board=board, library=library, start=start)
    out: list[PlanSegment] = []
    for i, (f, o, t) in enumerate(moves, start=1):
        try:
            out += planner.plan_move(f, o, t)
        except IllegalMove as exc:
            raise IllegalMove(f"move {i}: {exc}") from None
    return out + planner.finish()


def random_game(seed: int, *, board: Board | None = None, start: Iterable[int] | None = None) -> list[Jump]:
    """A random legal game played to a dead end, for tests and benches (the solver finds real games)."""
    board = board or load_board()
    rng = random.Random(seed)
    pegs = frozenset(board.start if start is None else start)
    moves: list[Jump] = []
    while True:
        legal = legal_jumps(board, pegs)
        if not legal:
            return moves
        jump = rng.choice(legal)
        pegs = after(pegs, jump)
        moves.append(jump)
