"""Fixtures the unit tests of the services' wiring share: an in-memory broker and a small board's score table."""

from __future__ import annotations

from pathlib import Path

import pytest

from pegtwin.boards import parse_board
from pegtwin.bus.memory import MemoryBroker
from pegtwin.solver import table as tbl
from pegtwin.solver.bitboard import BitboardLayout, geometry_of

# A 5x5 board keeps a score table to a fraction of a second, where the English board's takes seconds.
SQUARE5: BitboardLayout = geometry_of(parse_board({
    "name": "square5", "rows": 5, "cols": 5, "layout": ["ooooo"] * 5, "start_empty": [12],
    "directions": [[-1, 0], [1, 0], [0, -1], [0, 1]], "symmetry": "dihedral8",
    "geometry": {"spacing": 0.5, "top_y": 0, "thickness": 0.1, "hole_radius": 0.1, "peg_radius": 0.05,
                 "peg_height": 0.2}}))


@pytest.fixture(scope="session")
def table_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The square5 board's score table, built once for the session."""
    root = tmp_path_factory.mktemp("square5-table")
    tbl.load(SQUARE5, root, show_progress=False)
    return root


@pytest.fixture
def broker() -> MemoryBroker:
    return MemoryBroker()
