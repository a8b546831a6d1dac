"""The paper's CSV: its own Table VI game, export and import, and a named first bad row."""

from __future__ import annotations

from pathlib import Path

import pytest

from pegtwin.boards import load_board
from pegtwin.game.csvfile import HEADER, CsvError, read_games, to_csv, verify
from pegtwin.game.rules import replay

FIXTURE = Path(__file__).parent.parent / "fixtures" / "paper_table_vi.csv"
BOARD = load_board()


def test_the_papers_table_vi_game_is_legal_and_ends_in_the_centre() -> None:
    [game] = verify(BOARD, FIXTURE.read_text())
    assert (game.game_id, game.score, len(game.moves), game.dead_end) == ("101", 1, 31, True)
    assert replay(BOARD, BOARD.start, game.moves) == {24}


def test_export_then_import_gives_the_same_moves() -> None:
    [game] = verify(BOARD, FIXTURE.read_text())
    text = to_csv("7", game.score, game.moves)
    assert text.splitlines()[0] == ",".join(HEADER)
    [again] = verify(BOARD, text)
    assert again.moves == game.moves and again.game_id == "7"


def _lines() -> list[str]:
    return FIXTURE.read_text().splitlines()


@pytest.mark.parametrize(("edit", "row", "needle"), [
    (lambda ls: [*ls[:5], ls[6], *ls[5:6], *ls[7:]], 5, "no peg at over_cell 19 to jump"),  # rows 5, 6 swapped
    (lambda ls: [*ls[:3], "101,1,11,25,17", *ls[4:]], 3, "is not a jump"),
    (lambda ls: [*ls[:2], "101,1,x,25,18", *ls[3:]], 2, "must be integers"),
    (lambda ls: [*ls[:2], "101,1,11,25", *ls[3:]], 2, "expected 5 fields"),
    (lambda ls: [*ls[:9], "101,2,2,16,9", *ls[10:]], 9, "differs from 1"),
    (lambda ls: [ls[0].replace("game_score", "score"), *ls[1:]], 0, "header must be"),
    (lambda ls: ls[:-1], 1, "claims game_score 1 but ends with 2 pegs"),
])
def test_the_first_illegal_row_is_named(edit: object, row: int, needle: str) -> None:
    text = "\n".join(edit(_lines())) + "\n"  # type: ignore[operator]
    with pytest.raises(CsvError) as err:
        verify(BOARD, text)
    assert err.value.row == row
    assert needle in str(err.value)
    if row:
        assert str(err.value).startswith(f"row {row} (line {row + 1})")


def test_several_games_in_one_file_each_start_afresh() -> None:
    body = _lines()[1:]
    text = "\n".join([_lines()[0], *body, *(line.replace("101,", "102,", 1) for line in body)])
    assert [g.game_id for g in verify(BOARD, text)] == ["101", "102"]
    resumed = "\n".join([_lines()[0], *body, body[0].replace("101,1,", "102,31,", 1), body[1]])
    with pytest.raises(CsvError, match=r"row 33 \(line 34\): game 101 continues after another game"):
        verify(BOARD, resumed)


def test_an_empty_file_is_refused() -> None:
    with pytest.raises(CsvError, match="empty"):
        verify(BOARD, "")
    with pytest.raises(CsvError, match="no moves"):
        verify(BOARD, ",".join(HEADER) + "\n")


def test_one_reader_for_files_with_and_without_the_header() -> None:
    with_header = read_games(FIXTURE.read_text())
    without = read_games("\n".join(_lines()[1:]) + "\n")
    assert [(g.game_id, g.score, g.moves) for g in with_header] == [(g.game_id, g.score, g.moves) for g in without]
    assert with_header[0].rows[0] == (1, 2) and without[0].rows[0] == (1, 1)  # (data row, line)


@pytest.mark.parametrize(("text", "message"), [
    ("7,2,30,32\n", "row 1 (line 1): expected 5 fields"),
    (",".join(HEADER) + "\n7,2,30,32,31\n7,2,30,32,x\n",
     "row 2 (line 3): game_score and move indices must be integers"),
    ("game_id,score\n", "line 1: header must be"),
    ("7,2,30,32,31\n8,2,1,2,3\n7,2,30,32,31\n", "row 3 (line 3): game 7 continues after another game's rows"),
])
def test_a_malformed_row_is_named(text: str, message: str) -> None:
    with pytest.raises(CsvError) as err:
        read_games(text)
    assert str(err.value).startswith(message), err.value


def test_verify_from_a_mid_game_board() -> None:
    [game] = verify(BOARD, "7,2,30,32,31\n", start=[30, 31, 4])
    assert (game.score, game.moves, game.dead_end) == (2, ((30, 31, 32),), True)
    with pytest.raises(CsvError, match=r"row 1 \(line 1\): move 30 -> 32 over 31: to_cell 32 is not empty"):
        verify(BOARD, "7,2,30,32,31\n")  # the standard start, where 32 holds a peg
