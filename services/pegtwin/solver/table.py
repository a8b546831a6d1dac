"""The score table on disk: every canonical position reachable from the start with its reachable dead-end scores.

Layout of a cache entry ``<cache>/solver/<board>-<fingerprint>/``:

* ``codes.u32`` (``.u64`` on boards of more than 33 cells): canonical positions as compact
  codes (:func:`bitboard.make_codec`: the cells side by side, 32 bits on the English board),
  level after level, each level sorted;
* ``masks.u16``: for each code, the index of its score mask in the palette (a board has few
  distinct masks); a mask has bit ``s - 1`` set when a dead end with ``s`` pegs can still
  be reached;
* ``meta.json``, written last: format, board fingerprint, level offsets, the palette of
  masks and the census figures.

The fingerprint hashes the board's data and the format version, so another board file
or a new format gets its own entry and an old one is never read.  An entry is built
in a private folder and renamed into place, so readers only ever see a finished one.
Lookups map the files read-only (``mmap``): a warm start costs no load time and
shares its pages between processes.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import mmap
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt
import platformdirs

from . import bitboard as bb
from . import census as cen
from . import kernels as k
from .bitboard import BitboardLayout, U64s, load_geometry

FORMAT = 5
PALETTE = 1 << 16  # masks a u16 index can name
ENV_DIR = "PEGTWIN_CACHE_DIR"


def cache_root() -> Path:
    """``$PEGTWIN_CACHE_DIR``, else the user's cache folder for pegtwin."""
    env = os.environ.get(ENV_DIR)
    return Path(env) if env else Path(platformdirs.user_cache_dir("pegtwin"))


def fingerprint(geom: BitboardLayout) -> str:
    b = geom.board
    data = {"format": FORMAT, "rows": b.rows, "cols": b.cols, "cells": b.cells, "start": sorted(b.start),
            "directions": b.directions, "group": geom.group}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def entry_dir(geom: BitboardLayout, root: Path | None = None) -> Path:
    return (root or cache_root()) / "solver" / f"{geom.board.name}-{fingerprint(geom)}"


class TableError(RuntimeError):
    """The cache entry is missing, stale or damaged; the message says which."""


class FileStore:
    """A :class:`census.LevelStore` writing straight into the entry's files, so levels leave memory."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.offsets = [0]
        self.code_dtype: type[np.unsignedinteger[Any]] = np.uint64
        self.palette = np.zeros(PALETTE, np.uint64)
        self._used = np.zeros(1, np.int64)
        self._slots = np.full(2 * PALETTE, -1, np.int64)
        self._keys: IO[bytes] | None = None
        self._masks: IO[bytes] | None = None

    def begin(self, codec: U64s, pegs0: int) -> None:
        self.code_dtype = np.uint32 if bb.code_bits(codec) <= 32 else np.uint64
        self._keys = open(self.folder / code_file(self.code_dtype), "wb")  # noqa: SIM115 - closed in finish()

    def put_keys(self, level: int, codes: cen.Codes) -> None:
        assert level == len(self.offsets) - 1 and self._keys is not None
        codes.tofile(self._keys)
        self.offsets.append(self.offsets[-1] + len(codes))

    def keys(self, level: int) -> cen.Codes:
        if self._keys is not None and not self._keys.closed:
            self._keys.close()
        a, b = self.offsets[level], self.offsets[level + 1]
        size = np.dtype(self.code_dtype).itemsize
        return np.fromfile(self.folder / code_file(self.code_dtype), dtype=self.code_dtype, count=b - a,
                           offset=size * a)

    def put_masks(self, level: int, masks: cen.Codes) -> None:
        if self._masks is None:
            path = self.folder / MASK_FILE
            with open(path, "wb") as f:
                f.truncate(self.offsets[-1] * 2)
            self._masks = open(path, "r+b")  # noqa: SIM115 - closed in finish()
        ids = np.empty(len(masks), np.uint16)
        if not k.palette_ids(masks, self._slots, self.palette, self._used, ids):
            raise TableError(f"the board has more than {PALETTE} distinct score masks; the table cannot index them")
        self._masks.seek(self.offsets[level] * 2)
        ids.tofile(self._masks)

    @property
    def masks_used(self) -> list[int]:
        """The palette: the mask each index in the masks file stands for."""
        return [int(x) for x in self.palette[: int(self._used[0])]]

    def finish(self) -> None:
        for f in (self._keys, self._masks):
            if f is not None:
                f.close()


MASK_FILE = "masks.u16"


def code_file(dtype: type[np.unsignedinteger[Any]]) -> str:
    return "codes.u32" if dtype is np.uint32 else "codes.u64"


def _map(path: Path, dtype: type[np.generic]) -> npt.NDArray[Any]:
    if path.stat().st_size == 0:
        return np.zeros(0, dtype)
    with open(path, "rb") as f:
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    return np.frombuffer(mm, dtype=dtype)


def _read_ahead(a: npt.NDArray[Any]) -> None:
    """Ask the kernel to bring the file's pages into the page cache now (MADV_WILLNEED), without mapping them.

    The walks then meet only minor faults on pages already in memory, and the process maps just the pages its
    lookups touch: the rest of the table stays page cache, shared and reclaimable, not this process's memory.
    """
    base = a.base
    if isinstance(base, mmap.mmap) and hasattr(mmap, "MADV_WILLNEED"):
        base.madvise(mmap.MADV_WILLNEED)


class _View:
    """A read-only, array-like view of one column of a table, one entry a position."""

    def __init__(self, table: Table) -> None:
        self._t = table

    def __len__(self) -> int:
        return len(self._t)


class _Positions(_View):
    """The table's positions as bitboards, decoded from the codes on each read (``keys[i]``, ``keys[a:b]``)."""

    def __getitem__(self, i: int | slice) -> Any:
        t = self._t
        if isinstance(i, slice):
            lo, hi, step = i.indices(len(t))
            return t.decode(lo, hi)[::step]
        at = i % len(t)
        return int(t.decode(at, at + 1)[0])


class _Masks(_View):
    """The table's score masks (``masks[i]``: of position ``i``), looked up in the palette."""

    def __getitem__(self, i: int | slice) -> Any:
        t = self._t
        if isinstance(i, slice):
            return t.palette[t.mask_ids[i]]
        return int(t.palette[t.mask_ids[i]])


class Table:
    """A finished cache entry, mapped read-only."""

    def __init__(self, geom: BitboardLayout, folder: Path) -> None:
        self.geom = geom
        self.folder = folder
        try:
            meta = json.loads((folder / "meta.json").read_text())
        except (OSError, ValueError) as exc:
            raise TableError(f"no readable meta.json in {folder}: {exc}") from None
        if meta.get("format") != FORMAT or meta.get("fingerprint") != fingerprint(geom):
            raise TableError(f"{folder} holds another format or board")
        self.offsets: list[int] = [int(x) for x in meta["offsets"]]
        self.census = cen.Census.from_json(meta["census"], meta.get("counts"))
        code_dtype = np.uint32 if meta["code_dtype"] == "uint32" else np.uint64
        self.palette: U64s = np.array([int(x) for x in meta["palette"]] or [0], np.uint64)
        codes_path, masks_path = folder / code_file(code_dtype), folder / MASK_FILE
        total = self.offsets[-1]
        for path, size in ((codes_path, np.dtype(code_dtype).itemsize), (masks_path, 2)):
            if not path.is_file() or path.stat().st_size != total * size:
                raise TableError(f"{path} is missing or truncated")
        self.codes: npt.NDArray[Any] = _map(codes_path, code_dtype)
        self.mask_ids: npt.NDArray[Any] = _map(masks_path, np.uint16)
        self.codec = bb.make_codec(geom.holes, geom.height)
        self.pegs0 = bin(geom.start).count("1")
        self._holes = np.uint64(geom.holes)
        self._shifts = geom.shifts_array
        self._offsets = np.array(self.offsets, np.int64)
        self.keys = _Positions(self)  # bitboards, for checks; lookups use the codes
        self.masks = _Masks(self)

    @property
    def scores(self) -> list[int]:
        return self.census.scores

    def __len__(self) -> int:
        return self.offsets[-1]

    def decode(self, lo: int, hi: int) -> U64s:
        """Positions ``lo..hi`` of the table as bitboards."""
        return bb.decode_many(self.codes, lo, hi, self._offsets, self.pegs0, self.codec)

    def _span(self, position: int) -> tuple[int, int] | None:
        level = self.pegs0 - bin(position).count("1")
        if not 0 <= level < len(self.offsets) - 1:
            return None
        return self.offsets[level], self.offsets[level + 1]

    def mask(self, position: int) -> int | None:
        """Reachable dead-end scores (bit s-1) of a position, or None when the start cannot reach it."""
        span = self._span(position)
        if span is None:
            return None
        code = bb.encode_one(np.uint64(self.geom.canonical(position)), self.codec)
        idx = int(k.search_sorted(self.codes, span[0], span[1], code))
        return None if idx < 0 else int(self.palette[self.mask_ids[idx]])

    def warm(self) -> Table:
        """Load the walk's compiled code and read the table's pages in now, not on the first requests.

        A walk binary-searches every level: on pages not read from disk yet, each probe waits for the disk,
        which would slow the first requests' moves many times over.  The pages are the page cache's, shared by
        every process that maps the table; each process maps only those its walks use.
        """
        _read_ahead(self.codes)
        _read_ahead(self.mask_ids)
        if self.scores:
            self.walk(self.geom.start, self.scores[0], [0.5] * self.pegs0)
        return self

    def walk(self, position: int, score: int, draws: list[float]) -> list[int]:
        """Positions from a table position toward a dead end with ``score`` pegs, picking with ``draws``."""
        g = self.geom
        path = k.walk(np.uint64(position), np.uint64(1 << (score - 1)), np.array(draws, np.float64), self._holes,
                      self._shifts, g.group, g.width, g.height, self.codes, self.mask_ids, self.palette,
                      self._offsets, self.pegs0, self.codec)
        return [int(x) for x in path]


def _progress_bar() -> tuple[cen.Progress | None, contextlib.AbstractContextManager[Any]]:
    """A rich progress bar on a terminal, nothing otherwise."""
    if not sys.stderr.isatty():
        return None, contextlib.nullcontext()
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(), TimeElapsedColumn(),
                   transient=True)
    tasks: dict[str, Any] = {}

    def update(phase: str, done: int, total: int) -> None:
        if phase not in tasks:
            label = "census: levels" if phase == "census" else "score table"
            tasks[phase] = bar.add_task(label, total=total)
        bar.update(tasks[phase], completed=done)

    return update, bar


def build(geom: BitboardLayout, root: Path | None = None, progress: cen.Progress | None = None,
          show_progress: bool = True) -> Table:
    """Run the census into a fresh entry and move it into place; returns the mapped table."""
    final = entry_dir(geom, root)
    final.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".build-{geom.board.name}-", dir=final.parent))
    try:
        store = FileStore(work)
        bar: contextlib.AbstractContextManager[Any] = contextlib.nullcontext()
        if progress is None and show_progress:
            progress, bar = _progress_bar()
        with bar:
            try:
                result = cen.run(geom, store, progress, scratch=work)  # scratch on the cache's disk, not /tmp
            finally:
                store.finish()
        meta = {"format": FORMAT, "fingerprint": fingerprint(geom), "board": geom.board.name,
                "offsets": store.offsets, "code_dtype": np.dtype(store.code_dtype).name,
                "palette": store.masks_used, "census": result.to_json(),
                "counts": result.counts_json(),
                "built": time.time()}
        (work / "meta.json").write_text(json.dumps(meta))
        _install(work, final)
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
    _drop_stale(geom, final)
    return Table(geom, final)


def _install(work: Path, final: Path) -> None:
    """Rename the finished entry into place; a valid one another process installed first wins."""
    try:
        os.replace(work, final)
        return
    except OSError:
        pass
    old = final.with_name(final.name + f".old-{os.getpid()}")
    with contextlib.suppress(OSError):
        os.replace(final, old)
    with contextlib.suppress(OSError):
        os.replace(work, final)
    shutil.rmtree(old, ignore_errors=True)


def _drop_stale(geom: BitboardLayout, keep: Path) -> None:
    """Remove entries of the same board under older fingerprints (and leftover builds of dead processes)."""
    for path in keep.parent.glob(f"{geom.board.name}-*"):
        if path != keep and path.is_dir():
            shutil.rmtree(path, ignore_errors=True)


def open_table(geom: BitboardLayout, root: Path | None = None) -> Table | None:
    """The cached table, or None when it is missing or stale."""
    folder = entry_dir(geom, root)
    if not folder.is_dir():
        return None
    try:
        return Table(geom, folder)
    except TableError:
        return None


def load(geom: BitboardLayout | None = None, root: Path | None = None, rebuild: bool = False,
         progress: cen.Progress | None = None, show_progress: bool = True) -> Table:
    """The table for a board, built (and cached) when missing, stale or ``rebuild`` is asked."""
    geom = geom or load_geometry()
    if not rebuild:
        table = open_table(geom, root)
        if table is not None:
            return table
    return build(geom, root, progress, show_progress)


class Background:
    """Builds or opens the table on a thread, so a service answers while the census runs."""

    def __init__(self, geom: BitboardLayout | None = None, root: Path | None = None) -> None:
        self.geom = geom or load_geometry()
        self.root = root
        self.table: Table | None = open_table(self.geom, root)
        if self.table is not None:
            self.table.warm()
        self.error: str | None = None
        self.ready = threading.Event()
        self._thread: threading.Thread | None = None
        if self.table is not None:
            self.ready.set()

    def start(self) -> None:
        if self.ready.is_set() or self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="solver-census", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.table = load(self.geom, self.root, show_progress=False).warm()
        except Exception as exc:  # reported on every later request instead of killing the thread silently
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.ready.set()

    def wait(self, timeout: float | None = None) -> Table | None:
        self.ready.wait(timeout)
        return self.table
