"""Exhaustive census of a board: every position reachable from the start, level by level, up to symmetry.

Forward, each level's canonical positions carry the number of move sequences reaching
their orbit; their children go into an open-addressing table that sums those counts.
Backward, each position gets the set of dead-end scores it can still reach (a bit mask),
folded up from the next level.  The per-level key arrays go through a :class:`LevelStore`
so the caller decides whether they live in memory (tests, small boards) or on disk
(the English board's 23.5 M positions).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from . import kernels as k
from .bitboard import Geometry, I64s, U64s

Progress = Callable[[str, int, int], None]  # (phase, done, total)
TAIL = 2500  # levels of at most this many classes keep their per-class counts
LOAD = 0.7  # target fill of the forward tables; a level is redone bigger past GROW_AT
GROW_AT = 0.85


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
    # level -> {canonical key: sequences reaching its orbit}, for the small levels (checks, end figures)
    counts: dict[int, dict[int, int]] = field(default_factory=dict)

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

    def counts_json(self) -> dict[str, list[list[int]]]:
        return {str(level): [[key, n] for key, n in sorted(m.items())] for level, m in self.counts.items()}

    def ending_at(self, position: int) -> int | None:
        """Move sequences from the start ending in the orbit of a canonical position of a small level."""
        level = self.layers[0].pegs - bin(position).count("1")
        return self.counts.get(level, {}).get(position)

    @classmethod
    def from_json(cls, data: dict[str, Any], counts: dict[str, list[list[int]]] | None = None) -> Census:
        return cls(
            board=str(data["board"]),
            layers=[Layer(**x) for x in data["layers"]],
            dead_ends=[DeadEnds(**x) for x in data["dead_ends"]],
            seconds=float(data["seconds"]),
            phases={str(a): float(b) for a, b in data.get("phases", {}).items()},
            counts={int(level): {int(a): int(b) for a, b in rows} for level, rows in (counts or {}).items()},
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


def _fold_level(keys: U64s, holes: np.uint64, shifts: I64s, group: int, width: int, height: int, index: U64s,
                out: U64s, threads: int) -> int:
    """Fold one level, split over Python threads (the kernel drops the GIL; numba's own pool costs 60 MB)."""
    n = len(keys)
    if threads <= 1 or n < 65536:
        return int(k.fold(keys, 0, n, holes, shifts, group, width, height, index, out))
    bounds = [n * i // threads for i in range(threads + 1)]
    with ThreadPoolExecutor(threads) as pool:
        parts = pool.map(lambda i: int(k.fold(keys, bounds[i], bounds[i + 1], holes, shifts, group, width, height,
                                              index, out)), range(threads))
        return sum(parts)


@dataclass
class _Forward:
    """What the forward pass hands the fold and the figures."""

    layers: list[Layer]
    dead_ends: list[DeadEnds]
    counts: dict[int, dict[int, int]]


def _expand_level(geom: Geometry, keys: U64s, flo: U64s, fhi: U64s, growth: float, dead: I64s,
                  overflow: U64s) -> tuple[U64s, U64s, int, I64s, U64s, U64s]:
    """One level's children in a table sized by ``growth`` (redone bigger when the guess was short)."""
    n_cells = len(geom.board.cells)
    cap = max(64, int(len(keys) * growth / LOAD))
    while True:
        stats = np.zeros(1, np.int64)
        seq = np.zeros(2, np.uint64)
        dead[:] = 0
        dead_f = np.zeros(2 * (n_cells + 1), np.uint64)
        table = np.zeros(2 * cap, np.uint64)
        thi = np.zeros(cap, np.uint64)  # calloc'd: pages nobody writes cost nothing
        count = int(k.expand(keys, flo, fhi, np.uint64(geom.holes), geom.shifts_array, geom.group, geom.width,
                             geom.height, table, thi, int(cap * GROW_AT), stats, seq, dead, dead_f, overflow))
        if count >= 0:
            return table, thi, count, stats, seq, dead_f
        del table, thi
        cap = int(cap * 1.6) + 64


def _forward(geom: Geometry, store: LevelStore, progress: Progress | None) -> _Forward:
    pegs0 = bin(geom.start).count("1")
    n_cells = len(geom.board.cells)
    dead = np.zeros(2 * (n_cells + 1), np.int64)
    dead_total = np.zeros_like(dead)
    games = [0] * (n_cells + 1)
    overflow = np.zeros(1, np.uint64)
    parent: tuple[U64s, ...] = (np.array([geom.canonical(geom.start)], np.uint64), np.ones(1, np.uint64),
                                np.zeros(1, np.uint64))  # the level being expanded: keys, counts lo, hi
    layers: list[Layer] = []
    counts: dict[int, dict[int, int]] = {}
    growth = 8.0
    for level in range(pegs0):
        keys, flo, fhi = parent
        parent = ()
        store.put_keys(level, np.sort(keys))
        if len(keys) <= TAIL:
            counts[level] = {int(x): _u128(int(a), int(b)) for x, a, b in zip(keys, flo, fhi, strict=True)}
        table, thi, count, stats, seq, dead_f = _expand_level(geom, keys, flo, fhi, growth, dead, overflow)
        dead_total += dead
        for p in range(n_cells + 1):
            games[p] += _u128(dead_f[2 * p], dead_f[2 * p + 1])
        layers.append(Layer(level, pegs0 - level, int(stats[0]), len(keys), _u128(seq[0], seq[1])))
        if progress:
            progress("census", level + 1, pegs0)
        del keys, flo, fhi
        if count == 0:
            break
        child_keys, child_lo, hi_at, hi = k.compact(table, thi, count)
        del table, thi
        child_hi = np.zeros(count, np.uint64)
        child_hi[hi_at] = hi
        parent = (child_keys, child_lo, child_hi)
        del child_keys, child_lo, child_hi  # only ``parent`` holds the level, so it can go before the next
        growth = min(16.0, max(1.0, count / max(1, layers[-1].canonical)) * 1.1)
    if overflow[0]:
        raise CountOverflow("a sequence count passed 2**128")
    dead_ends = [DeadEnds(p, int(dead_total[2 * p + 1]), int(dead_total[2 * p]), games[p])
                 for p in range(n_cells + 1) if dead_total[2 * p]]
    return _Forward(layers, dead_ends, counts)


def _fold_all(geom: Geometry, store: LevelStore, last: int, threads: int, progress: Progress | None) -> None:
    """Masks level by level from the last up, each from the level below it (hashed for the lookups)."""
    holes, shifts = np.uint64(geom.holes), geom.shifts_array
    bad = 0
    below = (np.zeros(0, np.uint64), np.zeros(0, np.uint64))  # (keys, masks) of the level under this one
    for lev in range(last, -1, -1):
        index = k.index_table(below[0], below[1], max(16, int(len(below[0]) / LOAD)))
        keys_here = store.keys(lev)
        masks_here = np.empty(len(keys_here), np.uint64)
        bad += _fold_level(keys_here, holes, shifts, geom.group, geom.width, geom.height, index, masks_here,
                           threads)
        del index
        store.put_masks(lev, masks_here)
        below = (keys_here, masks_here)
        if progress:
            progress("scores", last - lev + 1, last + 1)
    if bad:
        raise AssertionError(f"{bad} children missing from the next level: census and fold disagree")


def run(geom: Geometry, store: LevelStore, progress: Progress | None = None, threads: int | None = None) -> Census:
    """Enumerate every level from the start, then fold the reachable scores back; returns the figures.

    ``threads`` (default: the CPUs this process may use, at most 2) run the fold's blocks.
    Levels of at most :data:`TAIL` classes keep their exact per-class counts in ``counts``.
    """
    threads = threads or min(2, len(os.sched_getaffinity(0)))
    t0, c0 = time.perf_counter(), time.process_time()
    fwd = _forward(geom, store, progress)
    t_forward, c_forward = time.perf_counter() - t0, time.process_time() - c0
    _fold_all(geom, store, len(fwd.layers) - 1, threads, progress)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return Census(geom.board.name, fwd.layers, fwd.dead_ends, seconds,
                  {"forward": t_forward, "scores": seconds - t_forward,
                   "forward_cpu": c_forward, "scores_cpu": cpu - c_forward}, fwd.counts)
