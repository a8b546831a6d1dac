"""The paper's CSV (Table VI): ``game_id,game_score,move_index_1,move_index_2,move_index_3``.

One row per move: the peg that moves (1), the hole it lands in (2), the peg jumped over
and removed (3).  A file may hold several games, each a run of rows with one game_id,
each starting from the standard start.  Verifying replays every row and names the first
that is not legal, so a hand-edited file gets an answer a person can act on.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from dataclasses import dataclass

from .bitboard import BitboardLayout
from .games import Jump, apply_jump

HEADER = ("game_id", "game_score", "move_index_1", "move_index_2", "move_index_3")


class CsvError(ValueError):
    """The first problem in a file; ``row`` is the 1-based data row (0: the header or the file itself)."""

    def __init__(self, row: int, line: int, message: str) -> None:
        self.row = row
        self.line = line
        where = f"row {row} (line {line})" if row else f"line {line}"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class CheckedGame:
    game_id: str
    score: int  # pegs left after the last row
    moves: tuple[Jump, ...]
    dead_end: bool  # no move is left at the end


def to_csv(game_id: str, score: int, moves: Iterable[Jump]) -> str:
    """A game as the paper's CSV, header included; moves are (from, over, to)."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(HEADER)
    for f, o, t in moves:
        w.writerow((game_id, score, f, t, o))
    return out.getvalue()


def verify(geom: BitboardLayout, text: str) -> list[CheckedGame]:
    """Replay every game of a CSV from the standard start; raises :class:`CsvError` at the first bad row."""
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise CsvError(0, 1, "the file is empty")
    header = tuple(c.strip() for c in rows[0])
    if header != HEADER:
        raise CsvError(0, 1, f"header must be {','.join(HEADER)}, not {','.join(header)}")
    games: list[CheckedGame] = []
    seen: set[str] = set()
    current: str | None = None
    claimed = 0
    first_row = 0
    position = geom.start
    moves: list[Jump] = []

    def close() -> None:
        if current is None:
            return
        pegs = bin(position).count("1")
        if claimed != pegs:
            raise CsvError(first_row, first_row + 1,
                           f"game {current} claims game_score {claimed} but ends with {pegs} pegs")
        games.append(CheckedGame(current, pegs, tuple(moves), not geom.children(position)))

    for n, raw in enumerate(rows[1:], 1):
        line = n + 1
        if not raw or all(not c.strip() for c in raw):
            continue
        if len(raw) != len(HEADER):
            raise CsvError(n, line, f"expected {len(HEADER)} fields, found {len(raw)}")
        game_id = raw[0].strip()
        try:
            score, f, t, o = (int(c) for c in raw[1:])
        except ValueError:
            raise CsvError(n, line, f"game_score and move indices must be integers: {','.join(raw[1:])}") from None
        if game_id != current:
            close()
            if game_id in seen:
                raise CsvError(n, line, f"game {game_id} continues after another game's rows")
            seen.add(game_id)
            current, claimed, first_row, position, moves = game_id, score, n, geom.start, []
        elif score != claimed:
            raise CsvError(n, line, f"game_score {score} differs from {claimed} on the game's first row")
        try:
            position = apply_jump(geom, position, (f, o, t))
        except ValueError as exc:
            raise CsvError(n, line, f"move {f} -> {t} over {o}: {exc}") from None
        moves.append((f, o, t))
    close()
    if not games:
        raise CsvError(0, len(rows), "the file holds no moves")
    return games
