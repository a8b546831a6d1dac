"""The fuzz strategies against the contract and the planner, without a broker.

The bus fuzz test (tests/integration/test_fuzz_bus.py) counts on this: every malformed payload is
refused by the decoder with a reason, every illegal move by the planner's check, and every number a
message carries is bounded, so "out of range" has a meaning for each of them.
"""

from __future__ import annotations

import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pegtwin.boards import load_board
from pegtwin.contracts import MODELS, DecodeError, Move, decode
from pegtwin.planner.games import PlanBook
from pegtwin.planner.plan import random_game
from tests.fuzz_payloads import _kinds, fields_of, illegal_moves, malformed

BOARD = load_board()
JUMPS = frozenset(BOARD.jumps())
FUZZ = settings(max_examples=300, deadline=None, database=None, suppress_health_check=list(HealthCheck))


@pytest.mark.parametrize("type_name", sorted(MODELS))
def test_every_malformed_payload_is_refused_with_a_reason(type_name: str) -> None:
    @FUZZ
    @given(payload=malformed(type_name, "FZ0000001", "g1"))
    def check(payload: bytes) -> None:
        assert b"FZ0000001" in payload[:64 * 1024]  # the dead letter keeps 64 KiB: the marker must be in it
        with pytest.raises(DecodeError) as err:
            decode(payload)
        assert str(err.value)

    check()


def test_every_number_and_list_a_message_carries_is_bounded() -> None:
    loose = []
    for type_name in MODELS:
        for name, field in fields_of(type_name).items():
            kinds = _kinds(field.annotation)
            bounds = {type(m).__name__ for m in field.metadata}
            if "int" in kinds and "float" not in kinds and not ({"Le", "Lt"} & bounds and {"Ge", "Gt"} & bounds):
                loose.append(f"{type_name}.{name}: int without both bounds")
            if "list" in kinds and not ({"MaxLen"} & bounds or re.search(r"Vec3|Quat|tuple", str(field.annotation))):
                loose.append(f"{type_name}.{name}: list without max_length")
    assert loose == []


@FUZZ
@given(data=st.data())
def test_the_planner_refuses_every_illegal_move(data: st.DataObject) -> None:
    book = PlanBook(board=BOARD)
    payload = data.draw(illegal_moves(data.draw(st.sampled_from(["g1", "other"])), "FZ0000001", JUMPS,
                                      len(BOARD.cells)))
    move = decode(payload, Move)  # the contract lets it through: only the board says it is wrong
    assert book.check(move)
    out = book.on_move(move)
    assert not out.segments and out.rejects and out.rejects[0][1]
    assert not book.games  # refused before it could hold a game's place


@pytest.mark.parametrize("seed", range(20))
def test_the_planner_check_passes_every_move_of_a_real_game(seed: int) -> None:
    book = PlanBook(board=BOARD)
    game = random_game(seed, board=BOARD)
    pegs = len(BOARD.start)
    for seq, (f, o, t) in enumerate(game, 1):
        pegs -= 1
        move = Move(game_id="g", seq=seq, from_cell=f, over_cell=o, to_cell=t, pegs_left=pegs, total=len(game))
        assert book.check(move) is None, move
