"""The game's rules: jump lines, legal jumps, applying a jump with the reason it is refused, replays."""

from __future__ import annotations

import pytest

from pegtwin.boards import load_board
from pegtwin.game.rules import (
    IllegalJump,
    apply_jump,
    blocked,
    is_dead_end,
    jump_lines,
    legal_jumps,
    replay,
    why_illegal,
)

BOARD = load_board()


def test_the_english_board_has_76_jump_lines_and_four_first_jumps() -> None:
    assert len(jump_lines(BOARD)) == 76  # 38 lines of three holes, each jumped both ways
    assert legal_jumps(BOARD, BOARD.start) == [(10, 17, 24), (22, 23, 24), (26, 25, 24), (38, 31, 24)]


def test_a_legal_jump_moves_one_peg_and_removes_the_jumped_one() -> None:
    after = apply_jump(BOARD, BOARD.start, (10, 17, 24))
    assert after == BOARD.start - {10, 17} | {24}
    assert len(after) == 31


@pytest.mark.parametrize(("occupied", "jump", "reason"), [
    (BOARD.start, (26, 24, 22), "26->22 over 24 is not a jump on the english board"),
    (BOARD.start, (0, 1, 2), "0->2 over 1 is not a jump on the english board"),  # cell 0 is no hole
    (BOARD.start - {10}, (10, 17, 24), "no peg at from_cell 10"),
    (BOARD.start - {17}, (10, 17, 24), "no peg at over_cell 17 to jump"),
    (BOARD.start, (38, 31, 24), None),
    (BOARD.start | {24}, (10, 17, 24), "to_cell 24 is not empty"),
])
def test_an_illegal_jump_says_why(occupied: frozenset[int], jump: tuple[int, int, int], reason: str | None) -> None:
    assert why_illegal(BOARD, occupied, jump) == reason
    if reason is None:
        apply_jump(BOARD, occupied, jump)
        return
    with pytest.raises(IllegalJump) as err:
        apply_jump(BOARD, occupied, jump)
    assert str(err.value) == reason


def test_without_a_board_only_the_pegs_are_checked() -> None:
    assert blocked({1, 2}, (1, 2, 3)) is None
    assert apply_jump(None, frozenset({1, 2}), (1, 2, 3)) == {3}
    with pytest.raises(IllegalJump, match="to_cell 3 is not empty"):
        apply_jump(None, frozenset({1, 2, 3}), (1, 2, 3))


def test_replay_from_any_board_names_the_first_illegal_move() -> None:
    assert replay(BOARD, (10, 17, 24, 25, 26), [(17, 24, 31), (26, 25, 24)]) == {10, 24, 31}
    with pytest.raises(IllegalJump, match=r"^move 2: no peg at over_cell 17 to jump$"):
        replay(BOARD, (10, 17, 24, 25, 26), [(17, 24, 31), (10, 17, 24)])  # the first move took 17 away
    with pytest.raises(IllegalJump, match=r"^move 2: no peg at from_cell 10$"):
        replay(BOARD, BOARD.start, [(10, 17, 24), (10, 17, 24)])


def test_dead_ends() -> None:
    assert not is_dead_end(BOARD, BOARD.start)
    assert is_dead_end(BOARD, {24})
    assert is_dead_end(BOARD, {2, 4, 38})
    assert not is_dead_end(BOARD, {17, 24})
