"""The bit tricks against the board data: symmetries, jumps and canonical forms computed two ways."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pegtwin.boards import load_board, parse_board
from pegtwin.solver.bitboard import (
    code_bits,
    decode_many,
    encode_many,
    encode_one,
    geometry_of,
    image_many,
    load_geometry,
    make_codec,
)

GEOM = load_geometry()
CELLS = GEOM.board.cells
subsets = st.sets(st.sampled_from(CELLS), min_size=1)


def _board(layout: list[str], empty: list[int], symmetry: str = "dihedral8") -> dict[str, object]:
    return {"name": "test", "rows": len(layout), "cols": len(layout[0]), "layout": layout, "start_empty": empty,
            "directions": [[-1, 0], [1, 0], [0, -1], [0, 1]], "symmetry": symmetry,
            "geometry": {"spacing": 0.5, "top_y": 0, "thickness": 0.1, "hole_radius": 0.1, "peg_radius": 0.05,
                         "peg_height": 0.2}}


def test_english_has_all_eight_symmetries_and_the_paper_numbering() -> None:
    assert GEOM.symmetries == tuple(range(8))
    assert len(CELLS) == 33 and 24 in CELLS and GEOM.board.start == frozenset(CELLS) - {24}
    assert len(GEOM.board.jumps()) == 76


def test_group_is_derived_from_the_layout_and_the_start() -> None:
    rect = geometry_of(parse_board(_board(["ooooo", "ooooo", "ooooo"], [7])))
    assert rect.symmetries == (0, 1, 2, 3)  # mirrors only: a 3x5 grid has no transpose
    corner = geometry_of(parse_board(_board(["oooo"] * 4, [0])))
    assert corner.symmetries == (0, 4)  # only the diagonal through the empty corner fixes the start
    off_centre = geometry_of(parse_board(_board(["..ooo..", "..ooo..", "ooooooo", "ooooooo", "ooooooo",
                                                 "..ooo..", "..ooo.."], [17])))
    assert off_centre.symmetries == (0, 1)  # hole 17 is on the vertical axis only
    plain = geometry_of(parse_board(_board(["ooooo", "ooooo", "ooooo"], [7], symmetry="none")))
    assert plain.symmetries == (0,)


def test_a_board_too_wide_for_the_word_is_refused() -> None:
    with pytest.raises(ValueError, match="at most 8x7"):
        geometry_of(parse_board(_board(["o" * 8] * 3, [0])))


@settings(max_examples=200, deadline=None)
@given(subsets)
def test_word_symmetries_match_coordinate_permutations(cells: set[int]) -> None:
    mask = GEOM.mask(cells)
    for k in GEOM.symmetries:
        perm = GEOM.permutation(k)
        expected = GEOM.mask(perm[c] for c in cells)
        assert int(image_many(np.array([mask], np.uint64), k, 7, 7)[0]) == expected


@settings(max_examples=200, deadline=None)
@given(subsets)
def test_children_match_the_board_jumps(cells: set[int]) -> None:
    mask = GEOM.mask(cells)
    expected = sorted(GEOM.mask((cells - {f, o}) | {t}) for f, o, t in GEOM.board.jumps()
                      if f in cells and o in cells and t not in cells)
    assert sorted(GEOM.children(mask)) == expected


@settings(max_examples=100, deadline=None)
@given(subsets)
def test_canonical_is_the_least_image_and_constant_on_the_orbit(cells: set[int]) -> None:
    images = {GEOM.mask(GEOM.permutation(k)[c] for c in cells) for k in GEOM.symmetries}
    canon = GEOM.canonical(GEOM.mask(cells))
    assert canon == min(images)
    assert all(GEOM.canonical(img) == canon for img in images)


def test_cells_and_masks_round_trip() -> None:
    assert GEOM.cells(GEOM.start) == sorted(load_board().start)
    f, o, t = 10, 17, 24
    child = GEOM.start ^ GEOM.bit(f) ^ GEOM.bit(o) ^ GEOM.bit(t)
    assert GEOM.move_of(GEOM.start, child) == (f, o, t)
    with pytest.raises(ValueError):
        GEOM.move_of(GEOM.start, GEOM.start)


CODEC = make_codec(GEOM.holes, GEOM.height)


@settings(max_examples=200, deadline=None)
@given(st.lists(subsets, min_size=2, max_size=8))
def test_compact_codes_round_trip_in_32_bits_and_keep_the_order_within_a_peg_count(cell_sets: list[set[int]]) -> None:
    pegs = len(next(iter(cell_sets)))
    masks = [GEOM.mask(sorted(c)[:pegs]) for c in cell_sets if len(c) >= pegs]
    words = np.array(sorted(set(masks)), np.uint64)
    codes = np.empty(len(words), np.uint32)
    encode_many(words, CODEC, codes)
    assert code_bits(CODEC) == 32  # 33 cells: the first cell's bit comes back from the peg count
    assert list(codes) == sorted(codes) and len(set(codes.tolist())) == len(words)
    back = decode_many(codes, 0, len(codes), np.array([0, len(codes)], np.int64), pegs, CODEC)
    assert back.tolist() == words.tolist()
    assert all(int(encode_one(w, CODEC)) == int(c) for w, c in zip(words, codes, strict=True))


def test_small_boards_keep_every_cell_in_the_code() -> None:
    rect = geometry_of(parse_board(_board(["ooooo", "ooooo", "ooooo"], [7])))
    codec = make_codec(rect.holes, rect.height)
    assert code_bits(codec) == 15
    word = np.uint64(rect.mask([0, 4, 7, 14]))
    code = int(encode_one(word, codec))
    assert code == 1 << 0 | 1 << 4 | 1 << 7 | 1 << 14  # cells side by side in cell order
    assert decode_many(np.array([code], np.uint64), 0, 1, np.array([0, 1], np.int64), 4, codec)[0] == word
