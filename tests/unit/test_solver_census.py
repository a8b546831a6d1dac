"""The census against independent counts: plain Python searches without symmetry, and published figures."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from functools import cache

import pytest

from pegtwin.boards import Board, parse_board
from pegtwin.solver import census as census_mod
from pegtwin.solver import table as tbl
from pegtwin.solver.bitboard import BitboardLayout, geometry_of, load_geometry
from pegtwin.solver.census import Census, MemoryStore, run

# OEIS A112737: positions after n moves on the English board, up to symmetry (n = 0..31).
A112737 = [1, 1, 2, 8, 39, 171, 719, 2757, 9751, 31312, 89927, 229614, 517854, 1022224, 1753737, 2598215, 3312423,
           3626632, 3413313, 2765623, 1930324, 1160977, 600372, 265865, 100565, 32250, 8688, 1917, 348, 50, 7, 2]
CENTRE_FINISHES = 40_861_647_040_079_968  # 31-move games ending with the last peg in the centre (published)
ALL_GAMES = 577_116_156_815_309_849_672  # every game from the start to a dead end (published)

Pos = frozenset[int]


def _board(layout: list[str], empty: list[int]) -> Board:
    return parse_board({"name": "small", "rows": len(layout), "cols": len(layout[0]), "layout": layout,
                        "start_empty": empty, "directions": [[-1, 0], [1, 0], [0, -1], [0, 1]],
                        "symmetry": "dihedral8", "geometry": {"spacing": 0.5, "top_y": 0, "thickness": 0.1,
                                                              "hole_radius": 0.1, "peg_radius": 0.05,
                                                              "peg_height": 0.2}})


class Brute:
    """Peg solitaire on sets of cells, no bits and no symmetry reduction: the second method."""

    def __init__(self, board: Board) -> None:
        self.board = board
        self.jumps = board.jumps()
        rows, cols = board.rows, board.cols
        maps = []
        for transpose in (False, True):
            for flip_r in (False, True):
                for flip_c in (False, True):
                    if transpose and rows != cols:
                        continue
                    m = {}
                    for cell in board.cells:
                        r, c = divmod(cell, cols)
                        if transpose:
                            r, c = c, r
                        if flip_c:
                            c = cols - 1 - c
                        if flip_r:
                            r = rows - 1 - r
                        m[cell] = r * cols + c
                    maps.append(m)
        self.syms = [m for m in maps if set(m.values()) == board.cell_set
                     and {(m[a], m[b], m[c]) for a, b, c in self.jumps} == set(self.jumps)
                     and {m[c] for c in board.start} == board.start]

    def kids(self, pos: Pos) -> list[Pos]:
        return [(pos - {f, o}) | {t} for f, o, t in self.jumps if f in pos and o in pos and t not in pos]

    def canon(self, pos: Pos) -> tuple[int, ...]:
        return min(tuple(sorted(m[c] for c in pos)) for m in self.syms)

    def orbit(self, pos: Pos) -> set[Pos]:
        return {frozenset(m[c] for c in pos) for m in self.syms}

    def levels(self, depth: int | None = None) -> Iterator[dict[Pos, int]]:
        """Each level as {position: number of sequences reaching it}."""
        level: dict[Pos, int] = {frozenset(self.board.start): 1}
        while level and (depth is None or depth >= 0):
            yield level
            nxt: dict[Pos, int] = defaultdict(int)
            for pos, n in level.items():
                for child in self.kids(pos):
                    nxt[child] += n
            level = nxt
            depth = None if depth is None else depth - 1

    @cache  # noqa: B019 - one Brute per board, kept for the module
    def scores(self, pos: Pos) -> frozenset[int]:
        kids = self.kids(pos)
        return frozenset({len(pos)}) if not kids else frozenset().union(*(self.scores(k) for k in kids))

    @cache  # noqa: B019
    def finishes(self, pos: Pos) -> tuple[tuple[int, int], ...]:
        """(pegs at the dead end, sequences reaching it) summed over every way on from ``pos``."""
        kids = self.kids(pos)
        if not kids:
            return ((len(pos), 1),)
        out: dict[int, int] = defaultdict(int)
        for k in kids:
            for s, n in self.finishes(k):
                out[s] += n
        return tuple(sorted(out.items()))

    @cache  # noqa: B019
    def paths(self, pos: Pos, steps: int) -> int:
        return 1 if steps == 0 else sum(self.paths(k, steps - 1) for k in self.kids(pos))


def _check_whole_board(board: Board, threads: int = 1) -> None:
    geom = geometry_of(board)
    brute = Brute(board)
    store = MemoryStore()
    census = run(geom, store, threads=threads)
    levels = list(brute.levels())
    assert len(census.layers) == len(levels)
    dead: dict[int, list[int]] = defaultdict(lambda: [0, 0])
    dead_classes: dict[int, set[tuple[int, ...]]] = defaultdict(set)
    for layer, level in zip(census.layers, levels, strict=True):
        assert layer.positions == len(level)
        assert layer.canonical == len({brute.canon(p) for p in level})
        assert layer.sequences == sum(level.values())
        for pos, n in level.items():
            if not brute.kids(pos):
                dead[len(pos)][0] += 1
                dead[len(pos)][1] += n
                dead_classes[len(pos)].add(brute.canon(pos))
    assert [(d.score, d.positions, d.canonical, d.games) for d in census.dead_ends] == [
        (s, dead[s][0], len(dead_classes[s]), dead[s][1]) for s in sorted(dead)]
    for lev, keys in enumerate(store.level_keys):
        for key, mask in zip(keys, store.level_masks[lev], strict=True):
            pos = frozenset(geom.cells(int(key)))
            assert {s + 1 for s in range(64) if int(mask) >> s & 1} == brute.scores(pos)


@pytest.fixture
def split_everything(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every level on two threads, buffers that fill after one parent, tables too small at every level."""
    monkeypatch.setattr(census_mod, "PARALLEL_FROM", 0)
    monkeypatch.setattr(census_mod, "ROOM", 1)
    monkeypatch.setattr(census_mod, "FIRST_GROWTH", 0.01)
    monkeypatch.setattr(census_mod, "GROW_AT", 0.3)


@pytest.mark.usefixtures("split_everything")
def test_census_split_over_threads_buffers_and_regrown_tables_matches_a_plain_search() -> None:
    _check_whole_board(_board(["ooooo", "ooooo", "ooooo"], [7]), threads=2)
    _check_whole_board(_board(["oooo", "oooo", "oooo", "oooo"], [0]), threads=2)


def test_census_of_a_3x5_board_matches_a_plain_search() -> None:
    _check_whole_board(_board(["ooooo", "ooooo", "ooooo"], [7]))


def test_census_of_a_4x4_board_with_a_corner_empty_matches_a_plain_search() -> None:
    _check_whole_board(_board(["oooo"] * 4, [0]))


def test_census_of_a_board_with_holes_in_its_grid_matches_a_plain_search() -> None:
    _check_whole_board(_board([".ooo.", "ooooo", "oo.oo", "ooooo", ".ooo."], [7]))


# --------------------------------------------------------------- English board (one census per session)


@pytest.fixture(scope="module")
def brute() -> Brute:
    return Brute(load_geometry().board)


@pytest.mark.slow
def test_canonical_counts_are_oeis_a112737(english: tbl.Table) -> None:
    assert [x.canonical for x in english.census.layers] == A112737
    assert [x.pegs for x in english.census.layers] == list(range(32, 0, -1))


@pytest.mark.slow
def test_first_levels_match_a_plain_breadth_first_search(english: tbl.Table, brute: Brute) -> None:
    for layer, level in zip(english.census.layers, brute.levels(depth=7), strict=False):
        assert (layer.positions, layer.canonical, layer.sequences) == (
            len(level), len({brute.canon(p) for p in level}), sum(level.values()))


def _late(english: tbl.Table, brute: Brute, geom: BitboardLayout, level: int) -> dict[Pos, int]:
    """The census's per-class counts of a small level, as {representative: count}."""
    return {frozenset(geom.cells(key)): n for key, n in english.census.counts[level].items()}


@pytest.mark.slow
def test_late_levels_and_dead_ends_match_a_memoised_search(english: tbl.Table, brute: Brute) -> None:
    """From the census's level-27 classes and their counts, a plain search recounts what follows."""
    geom, census = load_geometry(), english.census
    start_level = 27
    reps = _late(english, brute, geom, start_level)
    assert len(reps) == A112737[start_level]
    for steps in range(0, 32 - start_level):
        layer = census.layers[start_level + steps]
        assert layer.sequences == sum(n * brute.paths(p, steps) for p, n in reps.items())
    games: dict[int, int] = defaultdict(int)
    for p, n in reps.items():
        for s, m in brute.finishes(p):
            games[s] += n * m
    by_score = {d.score: d.games for d in census.dead_ends}
    for s in range(1, 32 - start_level + 1):
        assert by_score.get(s, 0) == games[s]
    # positions, classes and dead ends of every level from 26 on, reached from the table's level-26 keys
    level = {p for key in english.keys[english.offsets[26]:english.offsets[27]]
             for p in brute.orbit(frozenset(geom.cells(int(key))))}
    dead: dict[int, set[Pos]] = defaultdict(set)
    for lev in range(26, 32):
        layer = census.layers[lev]
        assert (layer.positions, layer.canonical) == (len(level), len({brute.canon(p) for p in level}))
        for p in level:
            if not brute.kids(p):
                dead[len(p)].add(p)
        level = {k for p in level for k in brute.kids(p)}
    for d in census.dead_ends:
        if d.score <= 6:
            assert (d.positions, d.canonical) == (len(dead[d.score]), len({brute.canon(p) for p in dead[d.score]}))


@pytest.mark.slow
def test_score_table_matches_a_memoised_search_on_late_positions(english: tbl.Table, brute: Brute) -> None:
    geom = load_geometry()
    lo, hi = english.offsets[26], english.offsets[27]
    for i in range(lo, hi, 7):
        key = int(english.keys[i])
        expected = brute.scores(frozenset(geom.cells(key)))
        assert {s + 1 for s in range(32) if int(english.masks[i]) >> s & 1} == expected
        assert english.mask(key) == int(english.masks[i])


@pytest.mark.slow
def test_published_totals(english: tbl.Table) -> None:
    geom, census = load_geometry(), english.census
    centre_only = geom.mask([24])
    assert census.ending_at(geom.canonical(centre_only)) == CENTRE_FINISHES
    assert sum(d.games for d in census.dead_ends) == ALL_GAMES
    assert [d.score for d in census.dead_ends] == [*range(1, 20), 21, 22, 26]  # 16 and 19 exist: Table V missed them
    assert english.scores == census.scores


def test_census_json_round_trips() -> None:
    census = run(geometry_of(_board(["ooooo", "ooooo", "ooooo"], [7])), MemoryStore(), threads=1)
    again = Census.from_json(census.to_json(), census.counts_json())
    assert again.layers == census.layers and again.dead_ends == census.dead_ends and again.counts == census.counts
