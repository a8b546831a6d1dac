"""The live analysis held against a plain search written here from the rules alone (no table, no bitboard)."""

from __future__ import annotations

import random
from functools import cache

import pytest

from pegtwin.game.rules import Jump, after, legal_jumps
from pegtwin.solver.analysis import Analyst
from pegtwin.solver.bitboard import load_geometry
from pegtwin.solver.table import Table

GEOM = load_geometry()
BOARD = GEOM.board
START = frozenset(GEOM.cells(GEOM.start))
CENTRE = 24


LINES = tuple((1 << f, 1 << o, 1 << t, (f, o, t)) for f, o, t in BOARD.jumps())  # cell c is bit c here


def bits(board: frozenset[int]) -> int:
    return sum(1 << c for c in board)


def plain_jumps(x: int) -> list[tuple[Jump, int]]:
    return [(j, x & ~fb & ~ob | tb) for fb, ob, tb, j in LINES if x & fb and x & ob and not x & tb]


@cache
def plain_bits(x: int) -> tuple[int, bool]:
    """Reachable dead-end peg counts (bit s) and whether the lone centre peg is: a plain memoised DFS."""
    kids = plain_jumps(x)
    if not kids:
        return 1 << x.bit_count(), x == 1 << CENTRE
    scores, centre = 0, False
    for _, child in kids:
        s, c = plain_bits(child)
        scores |= s
        centre = centre or c
    return scores, centre


def plain(board: frozenset[int]) -> tuple[frozenset[int], bool]:
    scores, centre = plain_bits(bits(board))
    return frozenset(s for s in range(50) if scores >> s & 1), centre


def plain_good(board: frozenset[int]) -> list[Jump]:
    best = min(plain(board)[0])
    return sorted((j for j, child in plain_jumps(bits(board)) if plain_bits(child)[0] >> best & 1),
                  key=lambda j: (j[0], j[2]))


def positions(count: int, max_pegs: int, seed: int) -> list[frozenset[int]]:
    """Distinct positions reachable from the start with at most ``max_pegs`` pegs, from random games."""
    rng = random.Random(seed)
    out: dict[frozenset[int], None] = {}
    while len(out) < count:
        board = START
        while len(board) > max_pegs and legal_jumps(BOARD, board):
            board = after(board, rng.choice(legal_jumps(BOARD, board)))
        while len(board) > 1 and rng.random() < 0.4 and legal_jumps(BOARD, board):
            board = after(board, rng.choice(legal_jumps(BOARD, board)))
        if len(board) <= max_pegs:  # a random game may dead-end earlier
            out[board] = None
    return list(out)


def centre_positions(analyst: Analyst, count: int, max_pegs: int, seed: int) -> list[frozenset[int]]:
    """Positions on lines that keep a centre finish open: the analysis only steers above ``max_pegs`` pegs, the
    plain search below, and the plain search alone is what the test believes."""
    rng = random.Random(seed)
    out: dict[frozenset[int], None] = {}
    while len(out) < count:
        board = START
        while len(board) > max_pegs:
            keep = [j for j in legal_jumps(BOARD, board) if analyst.analyse(GEOM.mask(after(board, j))).centre_finish]
            board = after(board, rng.choice(keep))
        while len(board) > 1 and rng.random() < 0.7:
            keep = [j for j, child in plain_jumps(bits(board)) if plain_bits(child)[1]]
            board = after(board, rng.choice(keep))
        out[board] = None
    return list(out)


@pytest.fixture(scope="module")
def analyst(english: Table) -> Analyst:
    return Analyst(GEOM, lambda: english)


def test_best_reachable_and_centre_finish_match_a_plain_search_on_500_positions(analyst: Analyst) -> None:
    boards = list(dict.fromkeys(positions(400, 16, seed=17) + centre_positions(analyst, 100, 16, seed=2)))
    assert len(boards) >= 500 and max(map(len, boards)) <= 16
    centre_seen = {False: 0, True: 0}
    for board in boards:
        a = analyst.analyse(GEOM.mask(board))
        scores, centre = plain(board)
        assert a.source == "table" and a.pegs == len(board)
        assert a.best_score == min(scores) and a.reachable_scores == tuple(sorted(scores)), sorted(board)
        assert a.centre_finish is centre, sorted(board)
        centre_seen[centre] += 1
    assert min(centre_seen.values()) > 20  # both answers are exercised


def test_good_moves_and_the_hint_match_a_plain_search_on_100_positions(analyst: Analyst) -> None:
    for board in positions(100, 16, seed=5):
        a = analyst.analyse(GEOM.mask(board))
        good = plain_good(board) if legal_jumps(BOARD, board) else []
        assert list(a.good_moves) == good, sorted(board)
        assert a.hint == (good[0] if good else None)


def test_following_the_hints_from_shallower_positions_reaches_exactly_the_best_score(analyst: Analyst) -> None:
    rng = random.Random(3)
    for _ in range(40):
        board = START
        for _ in range(rng.randint(0, 12)):
            board = after(board, rng.choice(legal_jumps(BOARD, board)))
        best = analyst.analyse(GEOM.mask(board)).best_score
        while (hint := analyst.analyse(GEOM.mask(board)).hint) is not None:
            assert analyst.analyse(GEOM.mask(board)).best_score == best
            board = after(board, hint)
        assert len(board) == best


def test_a_board_the_start_cannot_reach_is_searched_and_matches_the_plain_search(analyst: Analyst,
                                                                                english: Table) -> None:
    rng = random.Random(8)
    checked = 0
    while checked < 20:
        board = frozenset(rng.sample(BOARD.cells, rng.randint(6, 12)))
        if english.mask(GEOM.mask(board)) is not None:
            continue
        a = analyst.analyse(GEOM.mask(board))
        scores, centre = plain(board)
        assert a.source == "search"
        assert a.best_score == min(scores)
        assert a.reachable_scores == tuple(sorted(scores)) and a.centre_finish is centre
        assert list(a.good_moves) == (plain_good(board) if legal_jumps(BOARD, board) else [])
        checked += 1


def test_past_its_bound_the_search_says_unknown() -> None:
    ticks = iter(range(0, 10_000, 5))  # every look at the clock is 5 s later
    analyst = Analyst(GEOM, lambda: None, search_bound_s=1.0, clock=lambda: float(next(ticks)))
    a = analyst.analyse(GEOM.start)
    assert a.source == "unknown" and a.best_score is None and a.reachable_scores is None and a.hint is None
    assert a.good_moves == () and a.centre_finish is None


def test_a_dead_end_is_its_own_score_and_centre_only_on_the_centre() -> None:
    analyst = Analyst(GEOM, lambda: None)
    lone = analyst.analyse(GEOM.mask([CENTRE]))
    assert (lone.best_score, lone.reachable_scores, lone.centre_finish, lone.hint) == (1, (1,), True, None)
    assert analyst.analyse(GEOM.mask([3])).centre_finish is False
    apart = analyst.analyse(GEOM.mask([2, 4, 24]))
    assert apart.best_score == 3 and apart.good_moves == ()
