"""Exhaustive census of a board: every position reachable from the start, level by level, up to symmetry.

Forward, each level's canonical positions carry the number of move sequences reaching
their orbit; their children go into an open-addressing table that sums those counts.
Backward, each position gets the set of dead-end scores it can still reach (a bit mask),
folded up from the next level.  The per-level arrays of compact codes (32 bits a position
on the English board) go through a :class:`LevelStore` so the caller decides whether they
live in memory (tests, small boards) or on disk (the English board's 23.5 M positions).
Between levels the forward pass keeps a level (keys and counts) in scratch files mapped
read-only, so at the widest level only the children's table is resident.

The forward pass also writes each level's edges to scratch files: for every parent, the
slots its children took in the children's table.  The fold then needs no second
expansion and no index of the level below: it streams a level's edges and reads each
child's mask from the masks of the level below, laid out like that table.  A level's
positions are expanded in the order of their parents' table (its slot order, the
*expansion order*); the store gets them sorted by code, so the forward pass also keeps
where each sorted code came from (the level's *permutation*) for the fold to put the
masks in the same order.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import itertools
import mmap
import os
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

import numpy as np
import numpy.typing as npt

from . import bitboard as bb
from . import kernels as k
from .bitboard import MAX_MOVES, BitboardLayout, I32s, I64s, U64s

Progress = Callable[[str, int, int], None]  # (phase, done, total)
TAIL = 2500  # levels of at most this many classes keep their per-class counts
LOAD = 0.82  # target fill of the forward tables; a level is redone bigger past GROW_AT
GROWTH_MARGIN = 1.04  # slack on the guessed children per parent
SPOOL_BLOCK = 1 << 14  # table slots compacted into the spool at a time (a multiple of 8)
FOLD_BLOCK = 1 << 20  # edges a fold thread reads at a time
GROW_AT = 0.88
HALVES = 2  # an expand's table is two halves, picked by a hash bit, each filled by its own thread
M_MMAP_THRESHOLD = -3  # mallopt's parameter number in glibc
ROOM = 1 << 16  # children a producer buffers per half before they are settled
PARALLEL_FROM = 65536  # smaller levels run on one thread: a thread hand-off costs more than they do
FIRST_GROWTH = 8.0  # children per parent the first level's table is sized for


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


Codes = npt.NDArray[Any]  # uint32 or uint64: compact codes of positions (:func:`bitboard.make_codec`)


class LevelStore(Protocol):
    """Where the sorted compact codes and the score masks of each level go."""

    def begin(self, codec: U64s, pegs0: int) -> None: ...
    def put_keys(self, level: int, codes: Codes) -> None: ...
    def keys(self, level: int) -> Codes: ...
    def put_masks(self, level: int, masks: Codes) -> None: ...


class MemoryStore:
    """Levels kept in memory: fine for small boards and for tests."""

    def __init__(self) -> None:
        self.level_codes: list[Codes] = []
        self.level_masks: dict[int, Codes] = {}
        self._codec = np.zeros((1, 256), np.uint64)
        self._pegs0 = 0

    def begin(self, codec: U64s, pegs0: int) -> None:
        self._codec, self._pegs0 = codec, pegs0

    @property
    def level_keys(self) -> list[U64s]:
        """Each level's positions as bitboards, sorted."""
        return [bb.decode_many(c, 0, len(c), np.array([0, len(c)], np.int64), self._pegs0 - lev, self._codec)
                for lev, c in enumerate(self.level_codes)]

    def put_keys(self, level: int, codes: Codes) -> None:
        assert level == len(self.level_codes)
        self.level_codes.append(codes)

    def keys(self, level: int) -> Codes:
        return self.level_codes[level]

    def put_masks(self, level: int, masks: Codes) -> None:
        self.level_masks[level] = masks


class CountOverflow(ArithmeticError):
    """A path count passed 2**128: the figures would not be exact."""


def _u128(lo: int, hi: int) -> int:
    return int(lo) | int(hi) << 64


Pool = Callable[[Callable[[int], Any], int], list[Any]]  # (job of part i, parts) -> results, in order


def _pool_map(pool: ThreadPoolExecutor | None) -> Pool:
    """Run ``job(0..parts-1)`` on the threads, or in this one: the kernels drop the GIL, so threads overlap."""
    if pool is None:
        return lambda job, parts: [job(i) for i in range(parts)]
    return lambda job, parts: list(pool.map(job, range(parts)))


@dataclass
class _Links:
    """What the fold needs of one level's expansion: where its edges are and the children's table they point into."""

    parts: list[tuple[int, int]]  # parents (in expansion order) whose edges each edge file holds
    slots: int  # slots of the children's table (both halves)
    occupied: int  # where in the occupancy file the table's starts: which slots hold a child, eight a byte


@dataclass
class _Forward:
    """What the forward pass hands the fold and the figures."""

    layers: list[Layer]
    dead_ends: list[DeadEnds]
    counts: dict[int, dict[int, int]]
    links: list[_Links]


@dataclass
class _Spawned:
    """One producer's buffers and its share of the level's figures (summed by the caller), kept from level to level."""

    ck: U64s
    cs: I32s
    cp: I32s
    filled: I64s
    stats: I64s
    seq: U64s
    dead: I64s
    dead_f: U64s
    order: npt.NDArray[np.uint32]  # where the buffered parents' children went (:func:`kernels.spawn`), then their edges

    @classmethod
    def empty(cls, room: int, n_cells: int) -> _Spawned:
        rows = (HALVES, room)
        per_peg = 2 * (n_cells + 1)
        # at most ``room`` parents a call: their children, or each one dead-end entry, fit ``order``
        return cls(np.empty(rows, np.uint64), np.empty((HALVES, room + 1), np.int32), np.empty(rows, np.int32),
                   np.zeros(HALVES + 1, np.int64), np.zeros(1, np.int64), np.zeros(2, np.uint64),
                   np.zeros(per_peg, np.int64), np.zeros(per_peg, np.uint64), np.empty((HALVES + 1) * room, np.uint32))

    def reset(self, cap: int) -> None:
        """Ready for an expand into halves of ``cap`` slots."""
        for a in (self.filled, self.stats, self.seq, self.dead, self.dead_f):
            a[:] = 0
        self.cs[1, -1] = cap  # a dead end's row: its edge names slot 2 * cap


@dataclass
class _Expand:
    """What every level's expand shares: the board, the threads and their buffers, the overflow flag."""

    geom: BitboardLayout
    run_parts: Pool
    threads: int
    spawned: list[_Spawned]
    overflow: U64s

    @classmethod
    def of(cls, geom: BitboardLayout, run_parts: Pool, threads: int) -> _Expand:
        room = max(MAX_MOVES, ROOM)  # room for any parent's children
        return cls(geom, run_parts, threads, [_Spawned.empty(room, len(geom.board.cells)) for _ in range(threads)],
                   np.zeros(1, np.uint64))


@dataclass
class _Level:
    """A level's children, in two half tables, and the parents' figures."""

    halves: list[tuple[U64s, U64s]]  # (rows of key and count lo, count hi words) per half
    cap: int  # slots per half
    parts: list[tuple[int, int]]  # parents whose edges each edge file got
    fills: list[int]  # children in each half
    count: int
    stats: int  # distinct positions
    seq: int  # sequences reaching the level
    dead: I64s  # [canonical, positions] per peg count
    dead_f: list[int]  # games per peg count


Release = Callable[[int, int], None]  # (lo, hi): parents read and settled, whose pages can go


def _expand_level(ex: _Expand, keys: U64s, flo: U64s, fhi: U64s, growth: float, release: Release,
                  edges: Callable[[int], Path]) -> _Level:
    """One level's children in two half tables sized by ``growth`` (redone bigger when the guess was short).

    The edges of parent slice ``i`` go to the file ``edges(i)``.
    """
    cap = max(64, int(len(keys) * growth / LOAD / HALVES))  # slots per half
    while (level := _try_level(ex, keys, flo, fhi, -(-cap // 64) * 64, release, edges)) is None:
        cap = int(cap * 1.6) + 64
    return level


def _line_aligned(n: int) -> U64s:
    """``n`` zero words from a cache line's start, so that each bucket of rows is one line.

    calloc'd: unwritten pages cost nothing.
    """
    raw = np.zeros(n + 8, np.uint64)
    skip = (-raw.ctypes.data % 64) // 8
    return raw[skip:skip + n]


def _write_all(fd: int, a: npt.NDArray[Any]) -> None:
    view = a.data.cast("B")
    while view:
        view = view[os.write(fd, view):]


def _try_level(ex: _Expand, keys: U64s, flo: U64s, fhi: U64s, cap: int, release: Release,
               edges: Callable[[int], Path]) -> _Level | None:
    """Expand into halves of ``cap`` slots (a multiple of 64); None once one fills past :data:`GROW_AT`.

    ``threads`` producers each take a slice of the parents and buffer their children by half
    (:func:`kernels.spawn`), then one thread per half sums the buffers into it
    (:func:`kernels.settle`): the halves share no row, so the threads need no lock.  Each
    producer then writes its parents' edges (:func:`kernels.link`) to its slice's file, before
    it buffers the next parents.
    """
    assert 2 * cap + 1 < int(k.LAST), "the children's table is too big for 31-bit edges"
    geom, run_parts, overflow = ex.geom, ex.run_parts, ex.overflow
    n_cells = len(geom.board.cells)
    n = len(keys)
    producers = ex.threads if n >= PARALLEL_FROM else 1
    bounds = [n * i // producers for i in range(producers + 1)]
    shared = (np.uint64(geom.holes), geom.shifts_array, geom.moved, geom.group, geom.width, geom.height)
    spawned = ex.spawned[:producers]
    for sp in spawned:
        sp.reset(cap)
    room = spawned[0].ck.shape[1]
    halves = [(_line_aligned(2 * cap), np.zeros(cap, np.uint64)) for _ in range(HALVES)]
    fill = [0] * HALVES
    at = bounds[:-1]
    fds = [os.open(edges(i), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600) for i in range(producers)]

    def link(i: int) -> None:
        sp = spawned[i]
        n_edges = int(sp.filled[HALVES])
        if n_edges:
            k.link(sp.order, n_edges, sp.cs, cap, sp.order)  # in place: edge i comes from entry i alone
            _write_all(fds[i], sp.order[:n_edges])
        sp.filled[:] = 0

    def produce(i: int) -> int:
        link(i)
        sp = spawned[i]
        return int(k.spawn(keys, at[i], min(bounds[i + 1], at[i] + room), flo, fhi, *shared, cap, sp.ck, sp.cs,
                           sp.cp, sp.order, sp.filled, sp.stats, sp.seq, sp.dead, sp.dead_f, overflow))

    def settle(h: int) -> int:
        table, thi = halves[h]
        return sum(int(k.settle(table, thi, sp.ck[h], sp.cs[h], sp.cp[h], int(sp.filled[h]), flo, fhi, overflow))
                   for sp in spawned)

    try:
        while any(a < b for a, b in zip(at, bounds[1:], strict=True)):
            done = at
            at = run_parts(produce, producers)
            fill = [f + g for f, g in zip(fill, run_parts(settle, HALVES), strict=True)]
            if max(fill) > cap * GROW_AT:
                return None
            for a, b in zip(done, at, strict=True):
                release(a, b)
        run_parts(link, producers)
    finally:
        for fd in fds:
            os.close(fd)
    return _Level(halves, cap, list(itertools.pairwise(bounds)), fill, sum(fill),
                  sum(int(sp.stats[0]) for sp in spawned),
                  sum(_u128(sp.seq[0], sp.seq[1]) for sp in spawned), np.sum([sp.dead for sp in spawned], axis=0),
                  [sum(_u128(sp.dead_f[2 * p], sp.dead_f[2 * p + 1]) for sp in spawned) for p in range(n_cells + 1)])


class _Spool:
    """A level's (keys, count lo, count hi) in scratch files, mapped read-only while it is expanded.

    In memory, the level being expanded and the one being built would both sit beside the
    expand's tables; on file, only the pages being read are resident, and :meth:`release`
    hands back those already read (the page cache keeps them, this process does not).  Two
    sets of files take turns, so a level is written while the one before is still mapped; a
    level overwrites the one two before it in place, so that the page cache reuses its pages
    rather than freeing them and finding fresh ones.  A count's high word is almost never
    set: only those that are are kept (in memory), and a level's high words are read back as
    zeros with those put in.
    """

    def __init__(self, folder: Path) -> None:
        self._sets = [[folder / f"spool{i}.{name}" for name in ("keys", "lo")] for i in range(2)]
        self._turn = 0
        self._files: list[int] = []
        self._maps: list[mmap.mmap | None] = []
        self._high: list[tuple[I64s, U64s]] = []  # (rows, high words) of the level being written
        self.count = 0

    def start(self) -> None:
        """Start writing the next level (into the set of files not mapped now)."""
        self._turn ^= 1
        self._files = [os.open(p, os.O_WRONLY | os.O_CREAT, 0o600) for p in self._sets[self._turn]]  # closed in read()
        self._high = []
        self.count = 0

    def write(self, keys: U64s, lo: U64s, hi: U64s) -> None:
        self.write_at(self.count, keys, lo, hi)
        self.count += len(keys)

    def write_at(self, row: int, keys: U64s, lo: U64s, hi: U64s) -> None:
        """Rows from ``row`` on (threads may write apart at once; the caller sets :attr:`count`)."""
        for fd, a in zip(self._files, (keys, lo), strict=True):
            view, at = a.data.cast("B"), 8 * row
            while view:
                done = os.pwrite(fd, view, at)
                view, at = view[done:], at + done
        if (set_rows := np.flatnonzero(hi)).size:
            self._high.append((row + set_rows, hi[set_rows]))

    def read(self) -> tuple[U64s, U64s, U64s]:
        """The level just written: keys and count low words mapped, high words in memory."""
        for fd in self._files:
            os.ftruncate(fd, 8 * self.count)  # what is left of the level before goes
            os.close(fd)
        self._files = []
        self._maps = []
        out = []
        for path in self._sets[self._turn]:
            if self.count == 0:
                self._maps.append(None)
                out.append(np.zeros(0, np.uint64))
                continue
            with open(path, "rb") as f:
                mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            self._maps.append(mm)
            out.append(np.frombuffer(mm, np.uint64))
        hi = np.zeros(self.count, np.uint64)  # calloc'd: pages only read cost nothing
        for rows, words in self._high:
            hi[rows] = words
        return out[0], out[1], hi

    def release(self, lo: int, hi: int) -> None:
        """Hand back the pages that hold only rows ``lo..hi`` of the mapped level."""
        a = -(-8 * lo // mmap.PAGESIZE) * mmap.PAGESIZE
        b = 8 * hi // mmap.PAGESIZE * mmap.PAGESIZE
        if b > a:
            for mm in self._maps:
                if mm is not None:
                    mm.madvise(mmap.MADV_DONTNEED, a, b - a)


def _children(level: _Level, spool: _Spool, occupancy: IO[bytes], run_parts: Pool) -> None:
    """The occupied rows of both halves into the spool, one thread a half, a block of slots at a time.

    Which slots were occupied goes to ``occupancy`` (the fold's map from the slots the edges name to the spool's order).
    """
    spool.start()
    starts = [sum(level.fills[:h]) for h in range(HALVES)]
    bits: list[npt.NDArray[np.uint8]] = [np.zeros(0, np.uint8)] * HALVES

    def half(h: int) -> None:
        table, thi = level.halves[h]
        bits[h] = np.empty(len(thi) // 8, np.uint8)
        keys, lo, hi = (np.empty(SPOOL_BLOCK, np.uint64) for _ in range(3))
        row = starts[h]
        for s0 in range(0, len(thi), SPOOL_BLOCK):
            n = int(k.compact(table, thi, s0, min(len(thi), s0 + SPOOL_BLOCK), keys, lo, hi, bits[h]))
            spool.write_at(row, keys[:n], lo[:n], hi[:n])
            row += n
        assert row == starts[h] + level.fills[h]

    run_parts(half, HALVES)
    level.halves.clear()
    for b in bits:
        b.tofile(occupancy)
    spool.count = level.count


def _sorted_codes(keys: U64s, codec: U64s, read: Callable[[], None], run_parts: Pool,
                  parts: int) -> tuple[Codes, npt.NDArray[np.uint32]]:
    """A level's codes, ascending (the code keeps the order of the words within a level), and where each came from.

    ``read`` is called once the keys have been read.  With 32-bit codes, each thread sorts
    (code, index) pairs of a slice of the keys, and the sorted slices are merged.
    """
    n = len(keys)
    if codec_is_narrow(codec):
        pairs = np.empty(n, np.uint64)
        bounds = [n * i // parts for i in range(parts + 1)]

        def sort(i: int) -> None:
            a, b = bounds[i], bounds[i + 1]
            k.code_pairs(keys[a:b], a, codec, pairs[a:b])
            pairs[a:b].sort()

        run_parts(sort, parts)
        read()
        codes, perm = np.empty(n, np.uint32), np.empty(n, np.uint32)
        run_parts(lambda i: k.merge_pairs(pairs, bounds[1] if parts > 1 else n, i == 0, codes, perm), 2)
        return codes, perm
    codes = np.empty(n, np.uint64)
    bb.encode_many(keys, codec, codes)
    read()
    perm = np.argsort(codes).astype(np.uint32)
    return codes[perm], perm


def codec_is_narrow(codec: U64s) -> bool:
    """Whether every code of the codec fits 32 bits."""
    return bb.code_bits(codec) <= 32


def _growth(ratios: list[float]) -> float:
    """Children per parent to size the next table for: the last ratio times its last change (ratios drift smoothly)."""
    r = ratios[-1]
    trend = r / ratios[-2] if len(ratios) > 1 and ratios[-2] > 0 else 1.0
    return min(16.0, max(0.25, r * min(1.5, trend) * GROWTH_MARGIN))


def _edge_file(scratch: Path, level: int, part: int) -> Path:
    return scratch / f"edges{level}.{part}"


def _forward(geom: BitboardLayout, store: LevelStore, codec: U64s, scratch: Path, progress: Progress | None,
             run_parts: Pool, threads: int) -> _Forward:
    pegs0 = bin(geom.start).count("1")
    n_cells = len(geom.board.cells)
    dead_total = np.zeros(2 * (n_cells + 1), np.int64)
    games = [0] * (n_cells + 1)
    ex = _Expand.of(geom, run_parts, threads)
    spool = _Spool(scratch)
    spool.start()  # the level being expanded: keys, counts lo, hi
    spool.write(np.array([geom.canonical(geom.start)], np.uint64), np.ones(1, np.uint64), np.zeros(1, np.uint64))
    layers: list[Layer] = []
    counts: dict[int, dict[int, int]] = {}
    links: list[_Links] = []
    growth = FIRST_GROWTH
    ratios: list[float] = []
    occupied = 0
    with open(scratch / "perm", "wb") as perms, open(scratch / "occupancy", "wb") as occupancy:
        for level in range(pegs0):
            keys, flo, fhi = spool.read()
            codes, perm = _sorted_codes(keys, codec, functools.partial(spool.release, 0, len(keys)), run_parts,
                                        threads if len(keys) >= PARALLEL_FROM else 1)
            store.put_keys(level, codes)
            perm.tofile(perms)
            del codes, perm
            if len(keys) <= TAIL:
                counts[level] = {int(x): _u128(int(a), int(b)) for x, a, b in zip(keys, flo, fhi, strict=True)}
            lv = _expand_level(ex, keys, flo, fhi, growth, spool.release, functools.partial(_edge_file, scratch, level))
            dead_total += lv.dead
            games = [a + b for a, b in zip(games, lv.dead_f, strict=True)]
            layers.append(Layer(level, pegs0 - level, lv.stats, len(keys), lv.seq))
            if progress:
                progress("census", level + 1, pegs0)
            del keys, flo, fhi
            links.append(_Links(lv.parts, HALVES * lv.cap, occupied))
            occupied += HALVES * lv.cap // 8
            if lv.count == 0:
                np.zeros(HALVES * lv.cap // 8, np.uint8).tofile(occupancy)
                break
            _children(lv, spool, occupancy, run_parts)
            ratios.append(lv.count / max(1, layers[-1].canonical))
            del lv
            growth = _growth(ratios)
    if ex.overflow[0]:
        raise CountOverflow("a sequence count passed 2**128")
    dead_ends = [DeadEnds(p, int(dead_total[2 * p + 1]), int(dead_total[2 * p]), games[p])
                 for p in range(n_cells + 1) if dead_total[2 * p]]
    return _Forward(layers, dead_ends, counts, links)


def _fold_part(path: Path, buf: npt.NDArray[np.uint32], child: Codes, masks: Codes, state: U64s) -> None:
    """Fold the parents whose edges one file holds, a block of edges at a time; the file goes once read."""
    with open(path, "rb", buffering=0) as f:
        while got := f.readinto(buf.data.cast("B")):
            k.fold_edges(buf, got // buf.itemsize, child, masks, state)
    path.unlink()


def _fold_level(scratch: Path, lev: int, parts: list[tuple[int, int]], buffers: list[npt.NDArray[np.uint32]],
                child: Codes, masks: Codes, run_parts: Pool) -> list[U64s]:
    """Fold a level's edge files on the threads, one a thread; returns each file's final fold state."""
    states = [np.array([lo, 0, 0], np.uint64) for lo, _ in parts]
    run_parts(lambda i: _fold_part(_edge_file(scratch, lev, i), buffers[i], child, masks, states[i]), len(parts))
    return states


def _in_code_order(masks: Codes, scratch: Path, offset: int, parts: int, run_parts: Pool) -> Codes:
    """A level's masks from expansion order into its codes' order, by the permutation the forward pass kept."""
    n = len(masks)
    perm = np.fromfile(scratch / "perm", np.uint32, count=n, offset=4 * offset)
    out = np.empty_like(masks)
    run_parts(lambda i: k.gather(masks, perm, n * i // parts, n * (i + 1) // parts, out), parts)
    return out


def _fold_all(geom: BitboardLayout, store: LevelStore, fwd: _Forward, scratch: Path, progress: Progress | None,
              run_parts: Pool) -> None:
    """Masks level by level from the last up, each from its edges and the masks of the level below.

    A level's masks come out in expansion order; the level below's are first spread out over
    the slots of the table its edges name (the one extra slot past it holds the dead ends'
    own score), and the store gets them in code order.
    """
    pegs0 = bin(geom.start).count("1")
    mask_type = np.uint32 if pegs0 <= 32 else np.uint64
    last = len(fwd.layers) - 1
    offsets = np.cumsum([0] + [x.canonical for x in fwd.layers])
    buffers = [np.empty(FOLD_BLOCK, np.uint32) for _ in range(max(len(x.parts) for x in fwd.links))]
    below = np.zeros(0, mask_type)  # masks of the level under this one, in its expansion order
    bad = 0
    for lev in range(last, -1, -1):
        links = fwd.links[lev]
        child = np.empty(links.slots + 1, mask_type)
        occupied = np.fromfile(scratch / "occupancy", np.uint8, count=links.slots // 8, offset=links.occupied)
        spread = k.spread(occupied, below, child[:-1])
        assert spread == len(below), "the table's occupancy and the level below disagree"
        child[-1] = 1 << (pegs0 - lev - 1)
        masks = below = np.empty(fwd.layers[lev].canonical, mask_type)  # this level's masks, below for the next
        del occupied
        states = _fold_level(scratch, lev, links.parts, buffers, child, masks, run_parts)
        del child
        assert [int(x[0]) for x in states] == [hi for _, hi in links.parts], "an edge file ended early"
        bad += sum(int(x[2]) for x in states)
        store.put_masks(lev, _in_code_order(masks, scratch, int(offsets[lev]), len(links.parts), run_parts))
        if progress:
            progress("scores", last - lev + 1, last + 1)
    if bad:
        raise AssertionError(f"{bad} edges to empty slots: census and fold disagree")


def _unmap_freed_arrays() -> None:
    """Have glibc map every array of 1 MiB or more on its own, so that freeing it hands the pages back.

    Its default threshold rises to 32 MiB after the first big free, after which a level's
    arrays come from the heap and stay in the RSS once freed, raising the peak.
    """
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).mallopt(M_MMAP_THRESHOLD, 1 << 20)


def run(geom: BitboardLayout, store: LevelStore, progress: Progress | None = None,
        threads: int | None = None, scratch: Path | None = None) -> Census:
    """Enumerate every level from the start, then fold the reachable scores back; returns the figures.

    ``threads`` (default: the CPUs this process may use, at most 2) share both passes.
    Levels of at most :data:`TAIL` classes keep their exact per-class counts in ``counts``.
    The scratch files (the spooled levels, the edges: a few bytes a move between
    positions) go to a private folder under ``scratch`` (default: the system's temporary
    folder), removed at the end.
    """
    threads = threads or min(2, len(os.sched_getaffinity(0)))
    _unmap_freed_arrays()
    t0, c0 = time.perf_counter(), time.process_time()
    with ThreadPoolExecutor(threads) if threads > 1 else contextlib.nullcontext() as pool:
        run_parts = _pool_map(pool)
        codec = bb.make_codec(geom.holes, geom.height)
        store.begin(codec, bin(geom.start).count("1"))
        with tempfile.TemporaryDirectory(prefix="pegtwin-census-", dir=scratch) as folder:
            fwd = _forward(geom, store, codec, Path(folder), progress, run_parts, threads)
            t_forward, c_forward = time.perf_counter() - t0, time.process_time() - c0
            _fold_all(geom, store, fwd, Path(folder), progress, run_parts)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return Census(geom.board.name, fwd.layers, fwd.dead_ends, seconds,
                  {"forward": t_forward, "scores": seconds - t_forward,
                   "forward_cpu": c_forward, "scores_cpu": cpu - c_forward}, fwd.counts)
