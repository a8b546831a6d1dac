"""Games: for a score from the standard start, or the best (or a given score) from any board.

With the table every step is a lookup: among the moves whose child can still reach the
target, pick one uniformly with a seeded generator, so a seed always gives the same game
and different seeds give different games.  Boards the table does not hold (not reachable
from the start) go to the bounded search, which says "unknown" when its time runs out.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Literal

from ..game.rules import Jump
from .bitboard import BitboardLayout
from .search import Search
from .table import Table

Source = Literal["table", "search"]


class GameError(ValueError):
    """A request that has no game; the message is the one line to show."""


class UnknownScore(GameError):
    def __init__(self, score: int, achievable: list[int], where: str = "from the standard start") -> None:
        self.score = score
        self.achievable = achievable
        listed = ", ".join(map(str, achievable)) or "none"
        super().__init__(f"no game ends with {score} pegs {where}; achievable scores: {listed}")


class IllegalBoard(GameError):
    pass


class SearchTimeout(GameError):
    """The bounded search ran out of time: whether a game exists is unknown."""


@dataclass(frozen=True)
class Game:
    start: tuple[int, ...]  # occupied cells before the first move
    moves: tuple[Jump, ...]
    score: int  # pegs left at the end
    best: int | None  # best score reachable from the start board, when known
    source: Source


def scores_of(mask: int) -> list[int]:
    return [s + 1 for s in range(mask.bit_length()) if mask >> s & 1]


def board_mask(geom: BitboardLayout, cells: Iterable[object]) -> int:
    """The bitboard of a reported board; refuses cells off the board, repeats and an empty board."""
    seen: set[int] = set()
    holes = geom.board.cell_set
    for cell in cells:
        if not isinstance(cell, int) or isinstance(cell, bool):
            raise IllegalBoard(f"cell {cell!r} is not an integer")
        if cell not in holes:
            raise IllegalBoard(f"cell {cell} is not a hole of the {geom.board.name} board")
        if cell in seen:
            raise IllegalBoard(f"cell {cell} is listed twice")
        seen.add(cell)
    if not seen:
        raise IllegalBoard("the board has no peg")
    return geom.mask(seen)


def parse_cells(text: str) -> list[int]:
    """``"3,4,10"`` -> [3, 4, 10], with a clear error for anything else."""
    out = []
    for part in text.replace(" ", "").split(","):
        if not part:
            continue
        try:
            out.append(int(part))
        except ValueError:
            raise IllegalBoard(f"{part!r} is not a cell number") from None
    return out


def table_steps(table: Table, position: int, score: int, rng: random.Random) -> Iterator[Jump]:
    """Moves from a table position to a dead end with ``score`` pegs: each a uniform pick, by ``rng``,
    among the moves whose child can still reach the score (the whole walk is one compiled call)."""
    geom = table.geom
    pegs = bin(position).count("1")
    path = table.walk(position, score, [rng.random() for _ in range(max(0, pegs - score))])
    end = path[-1]
    if bin(end).count("1") != score or geom.children(end):
        raise AssertionError("table lost the way to the score")  # a table built wrong
    for a, b in itertools.pairwise(path):
        yield geom.move_of(a, b)


def seeded_rng(seed: int | None) -> random.Random:
    """The generator behind a game's choices; no seed draws one from the system."""
    return random.Random(seed if seed is not None else random.SystemRandom().getrandbits(63))


def from_start(table: Table, score: int, seed: int | None = 0) -> Game:
    """A game from the standard start ending in a dead end with ``score`` pegs."""
    geom = table.geom
    mask = table.mask(geom.start) or 0
    if score < 1 or not mask >> (score - 1) & 1:
        raise UnknownScore(score, scores_of(mask))
    moves = tuple(table_steps(table, geom.start, score, seeded_rng(seed)))
    return Game(tuple(geom.cells(geom.start)), moves, score, scores_of(mask)[0], "table")


def moves_along(geom: BitboardLayout, path: list[int]) -> tuple[Jump, ...]:
    """The jumps between successive positions of a path."""
    return tuple(geom.move_of(a, b) for a, b in itertools.pairwise(path))


def from_board(geom: BitboardLayout, table: Table | None, cells: Iterable[object], score: int | None = None,
               seed: int | None = 0, time_limit: float = 2.0) -> Game:
    """The best game from a reported board, or one ending with ``score`` pegs; table first, else search."""
    position = board_mask(geom, cells)
    start = tuple(geom.cells(position))
    mask = table.mask(position) if table is not None else None
    if mask is not None and table is not None:
        best = scores_of(mask)[0]
        target = best if score is None else score
        if score is not None and not mask >> (score - 1) & 1:
            raise UnknownScore(score, scores_of(mask), "from this board")
        return Game(start, tuple(table_steps(table, position, target, seeded_rng(seed))), target, best, "table")
    search = Search(geom, position)
    if score is not None:
        found = search.find(score, time_limit)
        if found.path is not None:
            return Game(start, moves_along(geom, found.path), score, None, "search")
        if found.timed_out:
            raise SearchTimeout(f"unknown: no game with {score} pegs found from this board within {time_limit:g} s "
                                f"({found.nodes} positions searched)")
        raise UnknownScore(score, [s for s in scores_of(found.mask or 0) if s >= score], "from this board")
    outcome = search.scores(time_limit)
    if outcome.mask is None:
        raise SearchTimeout(f"unknown: the search from this board did not finish within {time_limit:g} s "
                            f"({outcome.nodes} positions searched)")
    best = scores_of(outcome.mask)[0]
    return Game(start, moves_along(geom, search.follow_scores(best)), best, best, "search")


def cold_start(geom: BitboardLayout, score: int, time_limit: float) -> Game | None:
    """A game for ``score`` from the standard start by search alone (before the table exists); None if not found."""
    found = Search(geom, geom.start).find(score, time_limit)
    if found.path is None:
        return None
    return Game(tuple(geom.cells(geom.start)), moves_along(geom, found.path), score, None, "search")
