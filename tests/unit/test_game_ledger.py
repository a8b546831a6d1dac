"""The peg ledger: pegs named by their starting cell, from any start board; refused events say why."""

from __future__ import annotations

import pytest

from pegtwin.game.ledger import LedgerError, PegLedger


def test_a_move_from_a_mid_game_board() -> None:
    ledger = PegLedger([10, 17, 24, 25, 26])
    ledger.grab(17, 17)
    assert ledger.held == 17 and 17 not in ledger.occupied
    ledger.release(17, 31)
    ledger.remove(24, 24)
    assert ledger.pegs == {10: 10, 25: 25, 26: 26, 31: 17} and ledger.held is None
    assert ledger.cell_of(17) == 31 and ledger.cell_of(24) is None
    assert ledger.standing() == {10: 10, 25: 25, 26: 26, 17: 31}


def test_play_is_grab_release_remove_at_once() -> None:
    a, b = PegLedger([10, 17, 24, 25, 26]), PegLedger([10, 17, 24, 25, 26])
    assert a.play((17, 24, 31)) == (17, 24)
    for kind, peg, cell in (("grab", 17, 17), ("release", 17, 31), ("remove", 24, 24)):
        b.apply(kind, peg, cell)  # type: ignore[arg-type]
    assert a.pegs == b.pegs
    with pytest.raises(LedgerError, match="no peg at over_cell 24 to jump"):
        a.play((10, 24, 38))


@pytest.mark.parametrize(("events", "about", "message"), [
    ([("grab", 10, 10), ("grab", 17, 17)], "hand", "grabs peg 17 while holding peg 10"),
    ([("grab", 17, 10)], "board", "grabs peg 17 at cell 10, where peg 10 stands"),
    ([("grab", 31, 31)], "board", "grabs peg 31 at cell 31, where peg None stands"),
    ([("release", 10, 31)], "hand", "releases peg 10 while holding None"),
    ([("grab", 10, 10), ("release", 10, 17)], "board", "releases peg 10 onto cell 17, where peg 17 stands"),
    ([("remove", 17, 24)], "board", "removes peg 17 at cell 24, where peg 24 stands"),
])
def test_a_contradicted_event_is_refused_and_changes_nothing(events: list[tuple[str, int, int]], about: str,
                                                              message: str) -> None:
    ledger = PegLedger([10, 17, 24])
    for kind, peg, cell in events[:-1]:
        ledger.apply(kind, peg, cell)  # type: ignore[arg-type]
    before = (dict(ledger.pegs), ledger.held)
    with pytest.raises(LedgerError) as err:
        ledger.apply(*events[-1])  # type: ignore[arg-type]
    assert (err.value.about, str(err.value)) == (about, message)
    assert (ledger.pegs, ledger.held) == before


def test_forcing_operations_believe_the_event() -> None:
    ledger = PegLedger([10, 17, 24])
    ledger.put(10, 17)  # a release into a hole the ledger thought full replaces what stood there
    assert ledger.pegs == {17: 10, 24: 24}
    ledger.take(24)
    ledger.take(99)  # never on the board: nothing to do
    assert ledger.pegs == {17: 10}
    ledger.reset()
    assert ledger.pegs == {10: 10, 17: 17, 24: 24} and ledger.held is None
