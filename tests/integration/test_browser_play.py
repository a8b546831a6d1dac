"""Play mode in real headless Chromium: the page starts a followed game, the person clicks a peg then a hole, the
gateway turns each click into an observation, the real solver infers the move and publishes its analysis, and the
page shows it live (pegs left, best reachable, centre finish, the hint on request, an illegal click's reason)."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from pegtwin.boards import load_board
from pegtwin.bus import Bus
from pegtwin.game.rules import after, legal_jumps
from pegtwin.gateway.service import GatewayService
from pegtwin.solver.service import SolverService
from pegtwin.solver.table import Table

from .gateway_feed import running_gateway, wait_gateway_sees_online

pytestmark = [pytest.mark.integration, pytest.mark.browser, pytest.mark.slow]


@pytest.fixture
def gateway(broker_url: str) -> Iterator[GatewayService]:
    with running_gateway(broker_url, {"scores": list(range(1, 27))}) as gw:
        yield gw


@pytest.fixture
def solver(broker_url: str, english: Table) -> Iterator[SolverService]:
    bus = Bus(broker_url, "solver", f"play-{uuid.uuid4().hex[:6]}")
    service = SolverService(bus)
    bus.start()
    assert service.tables.wait(120) is not None
    yield service
    service.close()
    bus.close()


def _text(page: Any, sel: str) -> str:
    return str(page.inner_text(sel))


def test_a_person_plays_in_the_viewer_asks_for_a_hint_and_is_refused_an_illegal_move(
        gateway: GatewayService, solver: SolverService, page: Any, artifacts: Path) -> None:
    board = load_board()
    wait_gateway_sees_online(gateway, "solver")
    page.goto(gateway.url + "/")
    page.wait_for_function("window.pegtwin && window.pegtwinPlay", timeout=15_000)
    page.click("#follow")
    page.wait_for_function("window.pegtwinPlay.play.analysis !== null", timeout=30_000)
    game_id = page.evaluate("window.pegtwinPlay.play.gameId")
    assert page.evaluate("window.pegtwin.state.gameId") == game_id
    assert _text(page, "#play-pegs") == "32" and _text(page, "#play-best") == "1"
    assert _text(page, "#play-centre") == "yes"
    pegs = frozenset(board.start)
    for n in range(1, 4):  # three moves, each the first legal one, clicked peg then hole
        f, o, t = sorted(legal_jumps(board, pegs))[0]
        page.click(f'#play-board .cell[data-cell="{f}"]')
        assert page.evaluate("window.pegtwinPlay.play.selected") == f
        page.click(f'#play-board .cell[data-cell="{t}"]')
        pegs = after(pegs, (f, o, t))
        page.wait_for_function(f"window.pegtwinPlay.play.analysis.moves_played === {n}", timeout=10_000)
        shown = sorted(int(c) for c in page.eval_on_selector_all("#play-board .cell.peg",
                                                                 "els => els.map(e => e.dataset.cell)"))
        assert shown == sorted(pegs)
        assert _text(page, "#play-pegs") == str(len(pegs))
    analysis = page.evaluate("window.pegtwinPlay.play.analysis")
    assert analysis["anomaly"] is None and analysis["cells"] == sorted(pegs)
    assert _text(page, "#play-best") == str(analysis["best_score"])
    assert _text(page, "#play-centre") == ("yes" if analysis["centre_finish"] else "no")
    # the hint, on request: its cells are highlighted and it is one of the good moves
    assert page.eval_on_selector_all("#play-board .hint-from", "els => els.length") == 0
    page.click("#play-hint")
    hint = analysis["hint"]
    assert hint in analysis["good_moves"]
    assert page.get_attribute("#play-board .hint-from", "data-cell") == str(hint["from_cell"])
    assert page.get_attribute("#play-board .hint-to", "data-cell") == str(hint["to_cell"])
    assert str(hint["from_cell"]) in _text(page, "#play-hint-text")
    page.screenshot(path=str(artifacts / "browser_play_hint.png"))
    # an illegal move: a peg to a hole it cannot jump to; refused with the reason, the board unchanged
    peg = min(pegs)
    hole = next(c for c in board.cells if c not in pegs and not any(j[0] == peg and j[2] == c
                                                                     for j in legal_jumps(board, pegs)))
    page.click(f'#play-board .cell[data-cell="{peg}"]')
    page.click(f'#play-board .cell[data-cell="{hole}"]')
    page.wait_for_function("document.getElementById('play-refused').textContent.includes('illegal move')",
                           timeout=10_000)
    assert page.evaluate("window.pegtwinPlay.play.analysis.moves_played") == 3
    # a click on an empty hole first is refused on the page itself
    page.click(f'#play-board .cell[data-cell="{hole}"]')
    assert "no peg" in _text(page, "#play-refused")
    assert page.evaluate("window.pegtwinPlay.play.sent") == 3
    assert page.errors == []
