"""The paper's CSV (Table VI): ``game_id,game_score,move_index_1,move_index_2,move_index_3``.

One row per move: the peg that moves (1), the hole it lands in (2), the peg jumped over and removed (3).
A file may hold several games, each a run of rows with one game_id.  The header line is optional; when the
first line starts with ``game_id`` it must be exactly the header.  :func:`read_games` is the one reader (its
errors name the row and line); :func:`verify` also replays every game and names the first illegal row, so a
hand-edited file gets an answer a person can act on.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from dataclasses import dataclass

from ..boards import Board
from .rules import IllegalJump, Jump, apply_jump, is_dead_end

HEADER = ("game_id", "game_score", "move_index_1", "move_index_2", "move_index_3")


class CsvError(ValueError):
    """The first problem in a file; ``row`` is the 1-based data row (0: the header or the file itself)."""

    def __init__(self, row: int, line: int, message: str) -> None:
        self.row = row
        self.line = line
        where = f"row {row} (line {line})" if row else f"line {line}"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class CsvGame:
    """One game's rows as written: nothing is replayed yet."""

    game_id: str
    score: int  # the game_score its rows claim
    moves: tuple[Jump, ...]  # (from, over, to)
    rows: tuple[tuple[int, int], ...]  # (data row, line) of each move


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


def _lines(text: str) -> list[list[str]]:
    try:
        return list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise CsvError(0, 1, f"not a CSV file: {exc}") from None


def read_games(text: str) -> list[CsvGame]:
    """Every game of a file, in file order; :class:`CsvError` at the first malformed row."""
    lines = _lines(text)
    if not any(any(c.strip() for c in line) for line in lines):
        raise CsvError(0, 1, "the file is empty")
    header_lines = 0
    first = lines[0]
    if first and first[0].strip() == HEADER[0]:
        header = tuple(c.strip() for c in first)
        if header != HEADER:
            raise CsvError(0, 1, f"header must be {','.join(HEADER)}, not {','.join(header)}")
        header_lines = 1
    games: list[CsvGame] = []
    current: list[tuple[str, int, Jump, int, int]] = []  # (game_id, score, jump, row, line) of the open game
    seen: set[str] = set()
    for n, raw in enumerate(lines[header_lines:], 1):
        line = n + header_lines
        if not raw or all(not c.strip() for c in raw):
            continue
        if len(raw) != len(HEADER):
            raise CsvError(n, line, f"expected {len(HEADER)} fields ({','.join(HEADER)}), found {len(raw)}")
        game_id = raw[0].strip()
        try:
            score, f, t, o = (int(c) for c in raw[1:])
        except ValueError:
            raise CsvError(n, line, f"game_score and move indices must be integers: {','.join(raw[1:])}") from None
        if not current or current[0][0] != game_id:
            if game_id in seen:
                raise CsvError(n, line, f"game {game_id} continues after another game's rows")
            seen.add(game_id)
            if current:
                games.append(_game(current))
            current = []
        elif score != current[0][1]:
            raise CsvError(n, line, f"game_score {score} differs from {current[0][1]} on the game's first row")
        current.append((game_id, score, (f, o, t), n, line))
    if not current:
        raise CsvError(0, len(lines), "the file holds no moves")
    games.append(_game(current))
    return games


def _game(rows: list[tuple[str, int, Jump, int, int]]) -> CsvGame:
    return CsvGame(rows[0][0], rows[0][1], tuple(r[2] for r in rows), tuple((r[3], r[4]) for r in rows))


def verify(board: Board, text: str, start: Iterable[int] | None = None) -> list[CheckedGame]:
    """Replay every game of a CSV from ``start`` (the standard start by default); CsvError at the first bad row."""
    begin = board.start if start is None else frozenset(start)
    out = []
    for game in read_games(text):
        occupied = begin
        for (f, o, t), (row, line) in zip(game.moves, game.rows, strict=True):
            try:
                occupied = apply_jump(board, occupied, (f, o, t))
            except IllegalJump as exc:
                raise CsvError(row, line, f"move {f} -> {t} over {o}: {exc}") from None
        if game.score != len(occupied):
            row, line = game.rows[0]
            raise CsvError(row, line, f"game {game.game_id} claims game_score {game.score} "
                                      f"but ends with {len(occupied)} pegs")
        out.append(CheckedGame(game.game_id, len(occupied), game.moves, is_dead_end(board, occupied)))
    return out
