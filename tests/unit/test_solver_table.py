"""The on-disk score table: built when missing, reused when valid, rebuilt when stale or damaged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pegtwin.boards import parse_board
from pegtwin.solver import census as cen
from pegtwin.solver import table as tbl
from pegtwin.solver.bitboard import BitboardLayout, geometry_of


def _geom(empty: int = 7) -> BitboardLayout:
    return geometry_of(parse_board({
        "name": "rect", "rows": 3, "cols": 5, "layout": ["ooooo"] * 3, "start_empty": [empty],
        "directions": [[-1, 0], [1, 0], [0, -1], [0, 1]], "symmetry": "dihedral8",
        "geometry": {"spacing": 0.5, "top_y": 0, "thickness": 0.1, "hole_radius": 0.1, "peg_radius": 0.05,
                     "peg_height": 0.2}}))


def _built(folder: Path) -> float:
    return float(json.loads((folder / "meta.json").read_text())["built"])


def test_the_cache_dir_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("PEGTWIN_CACHE_DIR", str(tmp_path))
    assert tbl.cache_root() == tmp_path
    monkeypatch.delenv("PEGTWIN_CACHE_DIR")
    assert "pegtwin" in str(tbl.cache_root())


def test_missing_then_reused(tmp_path: Path) -> None:
    geom = _geom()
    assert tbl.open_table(geom, tmp_path) is None
    first = tbl.load(geom, tmp_path, show_progress=False)
    stamp = _built(first.folder)
    again = tbl.load(geom, tmp_path, show_progress=False)
    assert _built(again.folder) == stamp and again.folder == first.folder
    assert len(again) == sum(x.canonical for x in again.census.layers)
    assert again.mask(geom.start) == first.mask(geom.start) and again.mask(geom.start)


def test_damaged_or_stale_entries_are_rebuilt(tmp_path: Path) -> None:
    geom = _geom()
    table = tbl.load(geom, tmp_path, show_progress=False)
    masks = next(table.folder.glob("masks.*"))
    masks.write_bytes(masks.read_bytes()[:-4])  # truncated
    assert tbl.open_table(geom, tmp_path) is None
    rebuilt = tbl.load(geom, tmp_path, show_progress=False)
    meta = json.loads((rebuilt.folder / "meta.json").read_text())
    meta["format"] = -1
    (rebuilt.folder / "meta.json").write_text(json.dumps(meta))
    assert tbl.open_table(geom, tmp_path) is None
    (rebuilt.folder / "meta.json").write_text("{not json")
    assert tbl.open_table(geom, tmp_path) is None
    assert tbl.load(geom, tmp_path, show_progress=False).mask(geom.start)


def test_another_board_gets_its_own_entry_and_the_old_one_goes(tmp_path: Path) -> None:
    old, new = _geom(7), _geom(2)
    assert tbl.fingerprint(old) != tbl.fingerprint(new)
    a = tbl.load(old, tmp_path, show_progress=False)
    b = tbl.load(new, tmp_path, show_progress=False)
    assert a.folder != b.folder and b.folder.is_dir() and not a.folder.exists()
    assert not list(b.folder.parent.glob(".build-*"))


def test_background_builds_on_a_thread(tmp_path: Path) -> None:
    bg = tbl.Background(_geom(), tmp_path)
    assert bg.table is None
    bg.start()
    table = bg.wait(120)
    assert table is not None and bg.error is None and table.scores
    assert tbl.Background(_geom(), tmp_path).ready.is_set()  # the next one opens the cache at once


def _board_geom(layout: list[str], empty: list[int]) -> BitboardLayout:
    return geometry_of(parse_board({
        "name": "t", "rows": len(layout), "cols": len(layout[0]), "layout": layout, "start_empty": empty,
        "directions": [[-1, 0], [1, 0], [0, -1], [0, 1]], "symmetry": "dihedral8",
        "geometry": {"spacing": 0.5, "top_y": 0, "thickness": 0.1, "hole_radius": 0.1, "peg_radius": 0.05,
                     "peg_height": 0.2}}))


# a 36-cell board (codes of 64 bits) with 10 pegs, so its census stays small
WIDE_EMPTY = [c for c in range(36) if c not in (7, 8, 9, 13, 14, 15, 16, 20, 21, 27)]


FULL = tbl.COMMON


@pytest.mark.parametrize(("layout", "empty", "common"), [
    (["ooooo"] * 3, [0], FULL),
    (["ooooo"] * 3, [0], 4),  # palettes cut short: most masks in the rare list
    ([".ooo.", "ooooo", "oo.oo", "ooooo", ".ooo."], [7], 8),
    (["oooooo"] * 6, WIDE_EMPTY, FULL),
    (["oooooo"] * 6, WIDE_EMPTY, 3),
])
def test_the_table_on_disk_holds_every_position_and_mask_of_the_census(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, layout: list[str], empty: list[int], common: int) -> None:
    """Every level's sorted positions and their masks read back from the files as the census made them."""
    monkeypatch.setattr(tbl, "COMMON", common)
    geom = _board_geom(layout, empty)
    store = cen.MemoryStore()
    cen.run(geom, store, threads=1)
    table = tbl.build(geom, tmp_path, show_progress=False)
    assert table.offsets == list(np.cumsum([0] + [len(c) for c in store.level_codes]))
    rare = 0
    for lev, keys in enumerate(store.level_keys):
        lo, hi = table.offsets[lev], table.offsets[lev + 1]
        assert np.array_equal(table.keys[lo:hi], keys)
        assert np.array_equal(table.masks[lo:hi], store.level_masks[lev].astype(np.uint64))
        assert [table.mask(int(x)) for x in keys] == [int(m) for m in store.level_masks[lev]]
        assert [table.mask(int(x)) for x in table.keys[lo:hi:3]] == [int(m) for m in table.masks[lo:hi:3]]
        rare += len(np.unique(store.level_masks[lev])) > common
    assert (len(table.rare) > 0) == (rare > 0) and (rare > 0) == (common < FULL)  # the rare list, where it is needed
    assert table.mask(0) is None and table.mask(geom.holes) is None
    for score in table.scores:
        path = table.walk(geom.start, score, [0.5] * len(geom.board.cells))
        assert bin(path[-1]).count("1") == score and not geom.children(path[-1])
