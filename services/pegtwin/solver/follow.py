"""Following a board a person plays: what each observation means for the believed board.

The twin holds a believed board.  An observation equal to it changes nothing.  One that legal jumps from it
explain (1 to 3 of them: each jump takes one peg, so the count of missing pegs is the number of jumps) moves
the belief on, and each jump becomes a move.  Anything else is unexplained and the belief stays, unless the
same unexplained board is seen ``resync_after`` times in a row: then it becomes the truth (a resync).

Sensor counters: a seq above the last is new; the last seq with the same cells is a redelivery (dropped);
a seq not above the last with other cells is invalid, unless the observation says ``reset``.  A game ends at
a dead end, on request, or when no observation came for ``idle_timeout_s``.  No bus, no wall clock: times
are passed in.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

from ..game.rules import Jump
from .bitboard import BitboardLayout
from .games import GameError, board_mask

MAX_JUMPS = 3
RESYNC_AFTER = 3
IDLE_TIMEOUT_S = 30 * 60.0
Anomaly = Literal["ambiguous", "unexplained", "resync"]
EndReason = Literal["dead_end", "ended", "idle"]


class InvalidObservation(GameError):
    """An observation the game cannot take (dead-lettered with this reason; the game goes on)."""


def explanations(geom: BitboardLayout, believed: int, observed: int, max_jumps: int = MAX_JUMPS,
                 limit: int = 64) -> list[tuple[Jump, ...]]:
    """Every legal jump sequence (at most ``limit``) of 1 to ``max_jumps`` jumps from ``believed`` to ``observed``.

    Each jump removes one peg, so the length is fixed by the peg counts; a position more than three cells a
    remaining jump away from the target cannot reach it, which keeps the walk to a few hundred positions.
    """
    depth = believed.bit_count() - observed.bit_count()
    if not 1 <= depth <= max_jumps or observed & ~geom.holes:
        return []
    lines = _lines(geom)
    found: list[tuple[Jump, ...]] = []

    def walk(position: int, left: int, path: tuple[Jump, ...]) -> None:
        if len(found) >= limit:
            return
        if left == 0:
            if position == observed:
                found.append(path)
            return
        if (position ^ observed).bit_count() > 3 * left:
            return
        for jump, fb, ob, tb in lines:
            if position & fb and position & ob and not position & tb:
                walk(position & ~fb & ~ob | tb, left - 1, (*path, jump))

    walk(believed, depth, ())
    return found


_LINES: dict[int, tuple[tuple[Jump, int, int, int], ...]] = {}


def _lines(geom: BitboardLayout) -> tuple[tuple[Jump, int, int, int], ...]:
    key = id(geom)
    lines = _LINES.get(key)
    if lines is None:
        lines = _LINES[key] = tuple(((f, o, t), geom.bit(f), geom.bit(o), geom.bit(t))
                                    for f, o, t in geom.board.jumps())
    return lines


def disagreement(geom: BitboardLayout, sequences: list[tuple[Jump, ...]]) -> list[int]:
    """Cells of the jumps not played at the same place in every sequence, ascending."""
    first = sequences[0]
    cells: set[int] = set()
    for i in range(len(first)):
        if any(seq[i] != first[i] for seq in sequences[1:]):
            for seq in sequences:
                cells.update(seq[i])
    return sorted(cells)


def is_dead_end(geom: BitboardLayout, position: int) -> bool:
    return not any(position & fb and position & ob and not position & tb for _, fb, ob, tb in _lines(geom))


@dataclass
class Outcome:
    """What one observation did: moves to publish (seq, jump, pegs after), a resync, the anomaly."""

    changed: bool = False  # the analysis is due again
    moves: list[tuple[int, Jump, int]] = field(default_factory=list)
    resync: tuple[int, ...] | None = None  # the new board's cells
    anomaly: Anomaly | None = None
    differs: list[int] = field(default_factory=list)
    dropped: bool = False  # a redelivery, dropped silently
    ended: EndReason | None = None


@dataclass
class FollowedGame:
    """One followed game's belief and sensor bookkeeping."""

    geom: BitboardLayout
    game_id: str
    believed: int
    last_activity: float
    resync_after: int = RESYNC_AFTER
    moves_played: int = 0
    last_seq: int = 0
    last_seen: int | None = None  # the cells of the last accepted observation
    unexplained: int | None = None  # the unexplained board seen last, and how often in a row
    unexplained_run: int = 0
    observations: int = 0
    ended: EndReason | None = None

    @property
    def cells(self) -> list[int]:
        return self.geom.cells(self.believed)

    def observe(self, seq: int, cells: Iterable[object], now: float, *, reset: bool = False) -> Outcome:
        """Take one observation; :class:`InvalidObservation` when it cannot be taken (nothing changes then)."""
        if self.ended is not None:
            raise InvalidObservation(f"game {self.game_id!r} has ended")
        try:
            seen = board_mask(self.geom, cells)
        except GameError as exc:
            raise InvalidObservation(str(exc)) from None
        if not reset and seq <= self.last_seq:
            if seen == self.last_seen:
                return Outcome(dropped=True)  # a QoS 1 redelivery, or the same snapshot late
            raise InvalidObservation(f"seq {seq} is not above the last one ({self.last_seq}) and its cells differ; "
                                     "a restarted sensor sends reset: true")
        self.last_seq, self.last_seen, self.last_activity = seq, seen, now
        self.observations += 1
        if seen == self.believed:
            self.unexplained, self.unexplained_run = None, 0
            return Outcome()
        found = explanations(self.geom, self.believed, seen)
        if found:
            self.unexplained, self.unexplained_run = None, 0
            out = Outcome(changed=True)
            if len(found) > 1:
                out.anomaly, out.differs = "ambiguous", disagreement(self.geom, found)
            pegs = self.believed.bit_count()
            for jump in found[0]:
                self.moves_played += 1
                pegs -= 1
                out.moves.append((self.moves_played, jump, pegs))
            self.believed = seen
            out.ended = self._dead_end()
            return out
        differs = self.geom.cells(seen ^ self.believed)
        if seen == self.unexplained:
            self.unexplained_run += 1
        else:
            self.unexplained, self.unexplained_run = seen, 1
        if self.unexplained_run >= self.resync_after:
            self.believed = seen
            self.unexplained, self.unexplained_run = None, 0
            return Outcome(changed=True, resync=tuple(self.geom.cells(seen)), anomaly="resync", differs=differs,
                           ended=self._dead_end())
        return Outcome(changed=True, anomaly="unexplained", differs=differs)

    def _dead_end(self) -> EndReason | None:
        if is_dead_end(self.geom, self.believed):
            self.ended = "dead_end"
        return self.ended

    def end(self) -> None:
        self.ended = self.ended or "ended"

    def idle(self, now: float, timeout_s: float) -> bool:
        """Whether the game has seen no observation for ``timeout_s``; marks it ended when so."""
        if self.ended is None and now - self.last_activity >= timeout_s:
            self.ended = "idle"
            return True
        return False


def start_game(geom: BitboardLayout, game_id: str, cells: Iterable[object] | None, now: float,
               resync_after: int = RESYNC_AFTER) -> FollowedGame:
    """A followed game from ``cells`` (the standard start when None); GameError for a board that is not one."""
    believed = geom.start if cells is None else board_mask(geom, cells)
    game = FollowedGame(geom, game_id, believed, now, resync_after=resync_after)
    game._dead_end()
    return game
