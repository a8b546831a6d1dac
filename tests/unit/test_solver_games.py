"""Games for every score, from any board, and the bounded search when the table cannot help."""

from __future__ import annotations

import pytest

from pegtwin.game.rules import is_dead_end, replay
from pegtwin.solver import table as tbl
from pegtwin.solver.bitboard import load_geometry
from pegtwin.solver.games import (
    IllegalBoard,
    SearchTimeout,
    UnknownScore,
    board_mask,
    cold_start,
    from_board,
    from_start,
    parse_cells,
)

GEOM = load_geometry()


def _check(game_start: tuple[int, ...], moves: tuple[tuple[int, int, int], ...], score: int) -> frozenset[int]:
    end = replay(GEOM.board, game_start, moves)
    assert len(end) == score
    assert is_dead_end(GEOM.board, end) and not GEOM.children(GEOM.mask(end)), "a game ends at a dead end"
    return end


@pytest.mark.slow
def test_a_game_for_every_achievable_score(english: tbl.Table) -> None:
    for score in english.scores:
        game = from_start(english, score, seed=score)
        assert game.score == score and len(game.moves) == 32 - score and game.source == "table"
        _check(game.start, game.moves, score)


@pytest.mark.slow
def test_games_are_deterministic_for_a_seed_and_differ_across_seeds(english: tbl.Table) -> None:
    assert from_start(english, 1, seed=5).moves == from_start(english, 1, seed=5).moves
    assert len({from_start(english, 1, seed=s).moves for s in range(8)}) == 8
    assert len({from_start(english, 8, seed=s).moves for s in range(8)}) == 8


@pytest.mark.slow
def test_an_unknown_score_names_the_achievable_ones(english: tbl.Table) -> None:
    for bad in (0, 20, 23, 31, 40):
        with pytest.raises(UnknownScore) as err:
            from_start(english, bad)
        assert err.value.achievable == english.scores
        assert "achievable scores: 1, 2, 3" in str(err.value) and "26" in str(err.value)


@pytest.mark.slow
def test_best_game_from_a_mid_game_board_uses_the_table(english: tbl.Table) -> None:
    mid = from_start(english, 1, seed=3)
    cells = sorted(replay(GEOM.board, mid.start, mid.moves[:12]))
    game = from_board(GEOM, english, cells)
    assert (game.source, game.best, game.score) == ("table", 1, 1)
    _check(tuple(cells), game.moves, 1)
    worse = from_board(GEOM, english, cells, score=6, seed=2)
    _check(tuple(cells), worse.moves, 6)
    with pytest.raises(UnknownScore, match="from this board"):
        from_board(GEOM, english, cells, score=26)


@pytest.mark.slow
def test_a_board_off_the_table_goes_to_the_bounded_search(english: tbl.Table) -> None:
    # Full board but for two corner holes: not reachable from the standard start (32 pegs would be needed).
    cells = [c for c in GEOM.board.cells if c not in (2, 4)]
    assert english.mask(GEOM.mask(cells)) is None
    game = from_board(GEOM, english, [c for c in cells if c not in (14, 16, 28, 30, 32, 34, 46, 44, 3, 45)],
                      time_limit=20)
    assert game.source == "search" and game.best == game.score
    # the search's best agrees with a search that must find exactly that score and none lower
    start = tuple(GEOM.cells(GEOM.mask(game.start)))
    _check(start, game.moves, game.score)
    if game.score > 1:
        with pytest.raises(UnknownScore):
            from_board(GEOM, None, start, score=game.score - 1, time_limit=20)


def test_the_search_says_unknown_when_its_time_runs_out() -> None:
    almost_full = [c for c in GEOM.board.cells if c != 24][:-1]  # 31 pegs, off the standard start's tree
    with pytest.raises(SearchTimeout, match="unknown"):
        from_board(GEOM, None, almost_full, time_limit=0.05)


def test_a_search_from_the_start_finds_a_game_for_hard_scores() -> None:
    for score in (1, 16, 19, 26):
        game = cold_start(GEOM, score, time_limit=30)
        assert game is not None
        _check(game.start, game.moves, score)
    assert cold_start(GEOM, 20, time_limit=0.2) is None


@pytest.mark.parametrize(("cells", "needle"), [
    ([0, 2], "cell 0 is not a hole"),
    ([2, 2], "listed twice"),
    ([], "no peg"),
    ([True], "not an integer"),
])
def test_illegal_boards_are_refused(cells: list[object], needle: str) -> None:
    with pytest.raises(IllegalBoard, match=needle):
        board_mask(GEOM, cells)


def test_cells_are_parsed_with_a_clear_error() -> None:
    assert parse_cells("2, 3,4,") == [2, 3, 4]
    with pytest.raises(IllegalBoard, match="'x' is not a cell number"):
        parse_cells("2,x")
