"""A jump, the legal jumps of a board, and playing one: the game's rules, written once.

A board position is the set of occupied cells.  A jump is legal when its three cells lie on one of the
board's jump lines (``Board.jumps``), a peg stands in ``from`` and ``over``, and ``to`` is empty.  Checkers
that know the pegs but not the board's jump lines (a scene names its holes, not its directions) call
:func:`blocked`, the occupancy half of the same rule.
"""

from __future__ import annotations

from collections.abc import Container, Iterable, Set
from functools import cache

from ..boards import Board

Jump = tuple[int, int, int]  # (from_cell, over_cell, to_cell): the paper's move_index_1, move_index_3, move_index_2


class IllegalJump(ValueError):
    """A jump the position does not allow; the message says why."""


@cache
def jump_lines(board: Board) -> frozenset[Jump]:
    """Every (from, over, to) the board's layout allows, whatever stands where."""
    return frozenset(board.jumps())


def not_a_jump(board: Board, jump: Jump) -> str | None:
    """Why ``jump`` lies on no jump line of ``board``, or None when it does."""
    if jump in jump_lines(board):
        return None
    f, o, t = jump
    return f"{f}->{t} over {o} is not a jump on the {board.name} board"


def blocked(occupied: Container[int], jump: Jump) -> str | None:
    """Why the pegs at ``occupied`` do not allow ``jump`` (missing pegs, a full target), or None."""
    f, o, t = jump
    if f not in occupied:
        return f"no peg at from_cell {f}"
    if o not in occupied:
        return f"no peg at over_cell {o} to jump"
    if t in occupied:
        return f"to_cell {t} is not empty"
    return None


def why_illegal(board: Board, occupied: Container[int], jump: Jump) -> str | None:
    """Why ``jump`` cannot be played on ``board`` with pegs at ``occupied``, or None when it can."""
    return not_a_jump(board, jump) or blocked(occupied, jump)


def after(occupied: Set[int], jump: Jump) -> frozenset[int]:
    """The pegs after a jump already known to be legal."""
    f, o, t = jump
    return frozenset(occupied - {f, o} | {t})


def apply_jump(board: Board | None, occupied: Set[int], jump: Jump) -> frozenset[int]:
    """The pegs after ``jump``; :class:`IllegalJump` with the reason when it is not legal.

    ``board`` None: only the pegs are checked (the caller does not know the board's jump lines).
    """
    why = blocked(occupied, jump) if board is None else why_illegal(board, occupied, jump)
    if why is not None:
        raise IllegalJump(why)
    return after(occupied, jump)


def replay(board: Board | None, start: Iterable[int], moves: Iterable[Jump]) -> frozenset[int]:
    """The pegs after playing ``moves`` from ``start``; :class:`IllegalJump` naming the first illegal move."""
    occupied = frozenset(start)
    for i, jump in enumerate(moves, 1):
        try:
            occupied = apply_jump(board, occupied, jump)
        except IllegalJump as exc:
            raise IllegalJump(f"move {i}: {exc}") from None
    return occupied


def legal_jumps(board: Board, occupied: Container[int]) -> list[Jump]:
    """The jumps playable now, in the board's cell then direction order."""
    return [j for j in board.jumps() if blocked(occupied, j) is None]


def is_dead_end(board: Board, occupied: Container[int]) -> bool:
    """No jump is left: the game is over."""
    return not any(blocked(occupied, j) is None for j in jump_lines(board))
