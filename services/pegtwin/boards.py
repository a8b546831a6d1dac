"""Board layouts as data: which grid cells are holes, the start, the jump directions, the size.

A board file (``data/boards/<name>.json``) is all a user changes to play another
cross-shaped or rectangular solitaire board; the solver, planner and renderer
all read it through :class:`Board`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class BoardDimensions:
    """Physical size in metres; the board's centre hole sits at the world origin."""

    spacing: float
    top_y: float
    thickness: float
    hole_radius: float
    peg_radius: float
    peg_height: float


@dataclass(frozen=True)
class Board:
    name: str
    rows: int
    cols: int
    cells: tuple[int, ...]  # playable cells, ascending, as row * cols + col
    start: frozenset[int]  # occupied at the standard start
    directions: tuple[tuple[int, int], ...]  # (drow, dcol) of a jump's first step
    symmetry: str
    geometry: BoardDimensions

    @property
    def cell_set(self) -> frozenset[int]:
        return frozenset(self.cells)

    def rc(self, cell: int) -> tuple[int, int]:
        return divmod(cell, self.cols)

    def cell_at(self, row: int, col: int) -> int | None:
        """The cell at a grid position, or None off the board."""
        if 0 <= row < self.rows and 0 <= col < self.cols:
            cell = row * self.cols + col
            if cell in self.cell_set:
                return cell
        return None

    def jumps(self) -> tuple[tuple[int, int, int], ...]:
        """Every (from, over, to) triple the layout allows, in cell then direction order."""
        out = []
        for cell in self.cells:
            r, c = self.rc(cell)
            for dr, dc in self.directions:
                over = self.cell_at(r + dr, c + dc)
                to = self.cell_at(r + 2 * dr, c + 2 * dc)
                if over is not None and to is not None:
                    out.append((cell, over, to))
        return tuple(out)

    def world(self, cell: int) -> tuple[float, float, float]:
        """World position (x, y, z) of a hole's centre on the top surface; +Y up, row grows toward +Z."""
        r, c = self.rc(cell)
        g = self.geometry
        return ((c - (self.cols - 1) / 2) * g.spacing, g.top_y, (r - (self.rows - 1) / 2) * g.spacing)


def parse_board(data: dict[str, Any]) -> Board:
    rows, cols = int(data["rows"]), int(data["cols"])
    layout = data["layout"]
    if len(layout) != rows or any(len(line) != cols for line in layout):
        raise ValueError(f"board {data.get('name')!r}: layout is not {rows}x{cols}")
    cells = tuple(r * cols + c for r, line in enumerate(layout) for c, ch in enumerate(line) if ch == "o")
    empty = set(data.get("start_empty", []))
    if not empty <= set(cells):
        raise ValueError(f"board {data.get('name')!r}: start_empty names a cell that is not a hole")
    return Board(
        name=str(data["name"]),
        rows=rows,
        cols=cols,
        cells=cells,
        start=frozenset(cells) - empty,
        directions=tuple((int(a), int(b)) for a, b in data["directions"]),
        symmetry=str(data.get("symmetry", "none")),
        geometry=BoardDimensions(**{k: float(v) for k, v in data["geometry"].items()}),
    )


@cache
def load_board(name: str = "english") -> Board:
    """A board by name (a file shipped in ``pegtwin/data/boards``) or by path to a JSON file."""
    if name.endswith(".json"):
        return parse_board(json.loads(Path(name).read_text()))
    ref = resources.files("pegtwin") / "data" / "boards" / f"{name}.json"
    if not ref.is_file():
        raise ValueError(f"unknown board {name!r}")
    return parse_board(json.loads(ref.read_text()))
