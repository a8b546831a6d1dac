"""Exhaustive census of a board: every position reachable from the start, level by level, up to symmetry.

Forward, each level's canonical positions carry the number of move sequences reaching
their orbit; their children go into an open-addressing table that sums those counts.
Backward, each position gets the set of dead-end scores it can still reach (a bit mask),
folded up from the next level.  The per-level key arrays go through a :class:`LevelStore`
so the caller decides whether they live in memory (tests, small boards) or on disk
(the English board's 23.5 M positions).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from . import kernels as k
from .bitboard import Geometry, U64s

Progress = Callable[[str, int, int], None]  # (phase, done, total)
LOAD = 0.6  # target fill of the forward tables; grown past GROW_AT
GROW_AT = 0.75


@dataclass(frozen=True)
class Layer:
    moves: int
    pegs: int
    positions: int  # distinct positions after ``moves`` moves
    canonical: int  # the same up to the board's symmetries
    sequences: int  # distinct sequences of ``moves`` moves from the start


@dataclass(frozen=True)
class DeadEnds:
    score: int  # pegs left
    positions: int
    canonical: int
    games: int  # move sequences from the start that end at one of these dead ends


@dataclass
class Census:
    board: str
    layers: list[Layer]
    dead_ends: list[DeadEnds]
    seconds: float
    phases: dict[str, float] = field(default_factory=dict)

    @property
    def scores(self) -> list[int]:
        """Achievable scores, ascending."""
        return [d.score for d in self.dead_ends]

    def to_json(self) -> dict[str, Any]:
        return {
            "board": self.board,
            "layers": [asdict(x) for x in self.layers],
            "dead_ends": [asdict(x) for x in self.dead_ends],
            "seconds": round(self.seconds, 3),
            "phases": {name: round(s, 3) for name, s in self.phases.items()},
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Census:
        return cls(
            board=str(data["board"]),
            layers=[Layer(**x) for x in data["layers"]],
            dead_ends=[DeadEnds(**x) for x in data["dead_ends"]],
            seconds=float(data["seconds"]),
            phases={str(a): float(b) for a, b in data.get("phases", {}).items()},
        )


class LevelStore(Protocol):
    """Where the sorted canonical keys and score masks of each level go."""

    def put_keys(self, level: int, keys: U64s) -> None: ...
    def keys(self, level: int) -> U64s: ...
    def put_masks(self, level: int, masks: U64s) -> None: ...


class MemoryStore:
    """Levels kept in memory: fine for small boards and for tests."""

    def __init__(self) -> None:
        self.level_keys: list[U64s] = []
        self.level_masks: dict[int, U64s] = {}

    def put_keys(self, level: int, keys: U64s) -> None:
        assert level == len(self.level_keys)
        self.level_keys.append(keys)

    def keys(self, level: int) -> U64s:
        return self.level_keys[level]

    def put_masks(self, level: int, masks: U64s) -> None:
        self.level_masks[level] = masks


class CountOverflow(ArithmeticError):
    """A path count passed 2**128: the figures would not be exact."""


def _u128(lo: int, hi: int) -> int:
    return int(lo) | int(hi) << 64


def run(geom: Geometry, store: LevelStore, progress: Progress | None = None) -> Census:
    """Enumerate every level from the start, then fold the reachable scores back; returns the figures."""
    t0 = time.perf_counter()
    holes, shifts = np.uint64(geom.holes), geom.shifts_array
    group, width, height = geom.group, geom.width, geom.height
    pegs0 = bin(geom.start).count("1")
    n_cells = len(geom.board.cells)
    dead = np.zeros(2 * (n_cells + 1), np.int64)
    dead_lo = np.zeros(n_cells + 1, np.uint64)
    dead_hi = np.zeros(n_cells + 1, np.uint64)
    overflow = np.zeros(1, np.uint64)
    keys = np.array([geom.canonical(geom.start)], np.uint64)
    flo = np.ones(1, np.uint64)
    fhi = np.zeros(1, np.uint64)
    layers: list[Layer] = []
    growth = 8.0
    level = 0
    while True:
        store.put_keys(level, np.sort(keys))
        pos = np.zeros(1, np.int64)
        seq_lo = np.zeros(1, np.uint64)
        seq_hi = np.zeros(1, np.uint64)
        cap = max(64, int(len(keys) * growth / LOAD))
        tkeys = np.zeros(cap, np.uint64)
        tlo = np.zeros(cap, np.uint64)
        thi = np.zeros(cap, np.uint64)
        fill = np.zeros(1, np.int64)
        first = 0
        while first < len(keys):
            first = k.expand(keys, flo, fhi, first, holes, shifts, group, width, height,
                             tkeys, tlo, thi, fill, int(cap * GROW_AT),
                             pos, seq_lo, seq_hi, dead, dead_lo, dead_hi, overflow)
            if fill[0] > cap * GROW_AT:
                cap = int(cap * 1.6) + 64
                tkeys, tlo, thi = k.rehash(tkeys, tlo, thi, cap)
        layers.append(Layer(level, pegs0 - level, int(pos[0]), len(keys), _u128(seq_lo[0], seq_hi[0])))
        if progress:
            progress("census", level + 1, pegs0)
        count = int(fill[0])
        del keys, flo, fhi
        if count == 0:
            break
        keys, flo, fhi = k.compact(tkeys, tlo, thi, count)
        growth = min(16.0, max(1.0, count / max(1, layers[-1].canonical)) * 1.15)
        del tkeys, tlo, thi
        level += 1
    if overflow[0]:
        raise CountOverflow("a sequence count passed 2**128")
    t_forward = time.perf_counter() - t0
    last = level
    bad = np.zeros(1, np.uint64)
    masks_next = np.zeros(0, np.uint64)
    keys_next = np.zeros(0, np.uint64)
    for lev in range(last, -1, -1):
        keys_here = store.keys(lev)
        tk, tm = k.index_table(keys_next, masks_next, max(16, int(len(keys_next) / LOAD)))
        del keys_next, masks_next
        masks_here = k.fold(keys_here, holes, shifts, group, width, height, tk, tm, bad)
        del tk, tm
        store.put_masks(lev, masks_here)
        keys_next, masks_next = keys_here, masks_here
        if progress:
            progress("scores", last - lev + 1, last + 1)
    if bad[0]:
        raise AssertionError(f"{int(bad[0])} children missing from the next level: census and fold disagree")
    dead_ends = [
        DeadEnds(p, int(dead[2 * p + 1]), int(dead[2 * p]), _u128(dead_lo[p], dead_hi[p]))
        for p in range(n_cells + 1) if dead[2 * p]
    ]
    seconds = time.perf_counter() - t0
    return Census(geom.board.name, layers, dead_ends, seconds,
                  {"forward": t_forward, "scores": seconds - t_forward})
