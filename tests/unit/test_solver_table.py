"""The on-disk score table: built when missing, reused when valid, rebuilt when stale or damaged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pegtwin.boards import parse_board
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
