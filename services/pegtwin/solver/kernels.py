"""The numba loops of the census: expand a level into the next, and fold scores back up.

Exact path counts live in two uint64 words (lo, hi): the number of move sequences
reaching a middle level passes 2**64 on the English board.  An add that would pass
2**128 sets the overflow flag, so a count is either exact or reported as lost.

The tables are open-addressing hash tables in flat uint64 arrays (one row per slot,
0 marks a free slot since no position is the empty board).  Probes are random over
100+ MB, so the loops hash a batch of children first and prefetch their rows: the
cache misses then overlap instead of queueing one after another.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba.core import cgutils, types
from numba.extending import intrinsic

from .bitboard import MAX_MOVES, I64s, U64s, Word, canonical, children, jit, orbit_size, popcount

U64 = np.uint64
EMPTY = U64(0)
BATCH = 64  # parents whose children are hashed and prefetched together
_MIX1 = U64(0xBF58476D1CE4E5B9)
_MIX2 = U64(0x94D049BB133111EB)


def _prefetch(typingctx: Any, arr: Any, idx: Any) -> Any:
    """Hint the cache to fetch ``arr[idx]`` for writing: hash probes are independent, so overlap their misses."""
    sig = types.void(arr, idx)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(  # type: ignore[no-untyped-call]
            context, builder, aryty, ary, [args[1]], wraparound=False)
        i8p = ir.PointerType(ir.IntType(8))
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")  # type: ignore[no-untyped-call]
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 1), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


prefetch = cast(Callable[[U64s, int], None], intrinsic(_prefetch))


@jit(inline="always")
def mix(key: np.uint64) -> np.uint64:
    """splitmix64's finaliser: position keys share many bits, their hashes must not."""
    z = (key ^ (key >> U64(30))) * _MIX1
    z = (z ^ (z >> U64(27))) * _MIX2
    return z ^ (z >> U64(31))


@jit(inline="always")
def slot_of(key: np.uint64, cap: int) -> Word:
    """Home slot of a key in a table of ``cap`` slots (high hash bits, multiply-shift range cut)."""
    return np.int64(((mix(key) >> U64(32)) * U64(cap)) >> U64(32))


@jit(inline="always")
def find_slot(table: U64s, key: np.uint64, s: Word) -> Word:
    """From home slot ``s``, the slot of a table of (key, value) rows holding ``key``, or the free one it would take."""
    cap = table.shape[0] // 2
    while True:
        k = table[2 * s]
        if k == key or k == EMPTY:  # noqa: SIM109 - plain compares compile to two branches in numba
            return s
        s += 1
        if s == cap:
            s = 0


@jit(inline="always")
def add128(a: U64s, i: int, b: U64s, j: int, c_lo: np.uint64, c_hi: np.uint64, overflow: U64s) -> None:
    """``(b[j], a[i]) += (c_hi, c_lo)`` as one 128-bit number; sets ``overflow[0]`` past 2**128.

    The high word is touched only on a carry or a nonzero ``c_hi``: most counts fit 64 bits.
    """
    s = a[i] + c_lo
    a[i] = s
    if s < c_lo or c_hi != U64(0):
        carry = U64(1) if s < c_lo else U64(0)
        t = b[j] + c_hi
        u = t + carry
        if t < c_hi or u < t:
            overflow[0] = U64(1)
        b[j] = u


@jit(inline="always")
def _level_stats(
    x: np.uint64, f_lo: np.uint64, f_hi: np.uint64, m: int, group: int, width: int,
    height: int, stats: I64s, seq: U64s, dead: I64s, dead_f: U64s, overflow: U64s,
) -> None:
    orb = orbit_size(x, group, width, height)
    stats[0] += orb
    add128(seq, 0, seq, 1, f_lo, f_hi, overflow)
    if m == 0:
        p = popcount(x)
        dead[2 * p] += 1
        dead[2 * p + 1] += orb
        add128(dead_f, 2 * p, dead_f, 2 * p + 1, f_lo, f_hi, overflow)


@jit(inline="always")
def _batch_buffers() -> tuple[U64s, I64s, U64s, I64s, I64s]:
    """Scratch for :func:`_hash_batch`: one parent's children, move counts, children's keys, slots, parents."""
    return (np.empty(MAX_MOVES, np.uint64), np.empty(BATCH, np.int64), np.empty(BATCH * MAX_MOVES, np.uint64),
            np.empty(BATCH * MAX_MOVES, np.int64), np.empty(BATCH * MAX_MOVES, np.int64))


@jit(inline="always")
def _hash_batch(
    keys: U64s, i: int, e: int, holes: np.uint64, shifts: I64s, group: int, width: int, height: int,
    table: U64s, moves: I64s, buf: U64s, ck: U64s, cs: I64s, cp: I64s,
) -> int:
    """Canonical children of parents ``i..e`` with their home slots, each slot's row prefetched.

    Hashing a batch before probing any of it lets the cache misses of the probes overlap
    instead of queueing.  ``moves[p - i]`` gets each parent's move count; returns the child count.
    """
    cap = table.shape[0] // 2
    q = 0
    for p in range(i, e):
        m = children(keys[p], holes, shifts, buf)
        moves[p - i] = m
        for j in range(m):
            c = canonical(buf[j], group, width, height)
            s = slot_of(c, cap)
            prefetch(table, 2 * s)
            ck[q] = c
            cs[q] = s
            cp[q] = p
            q += 1
    return q


@jit(nogil=True)
def expand(
    keys: U64s, flo: U64s, fhi: U64s, holes: np.uint64, shifts: I64s, group: int, width: int,
    height: int, table: U64s, thi: U64s, max_fill: int,
    stats: I64s, seq: U64s, dead: I64s, dead_f: U64s, overflow: U64s,
) -> int:
    """Sum the parents' counts into their children's rows of the table; returns the table's fill.

    ``table`` holds 16-byte rows (key, count lo), four to a cache line; the count's high word
    goes to ``thi``, written only on a carry, so its pages mostly stay untouched (and cost no
    memory).  Each child class gets the sum, over moves from canonical parents, of the
    parent's count: with counts kept per orbit, that is the number of sequences reaching the
    child's orbit.  Returns -1 once the fill passes ``max_fill`` (the caller retries with a
    bigger table).  Also gathers the parent level's figures: ``stats[0]`` distinct positions,
    ``seq`` its sequences (lo, hi), ``dead`` [canonical, positions] and ``dead_f`` games (lo, hi)
    per peg count.  (Splitting the table between threads by hash bits was tried: on two
    shared cores each thread regenerating every child cost more than it saved.)
    """
    buf, moves, ck, cs, cp = _batch_buffers()
    fill = 0
    n = keys.shape[0]
    for i in range(0, n, BATCH):
        e = min(n, i + BATCH)
        q = _hash_batch(keys, i, e, holes, shifts, group, width, height, table, moves, buf, ck, cs, cp)
        for p in range(i, e):
            _level_stats(keys[p], flo[p], fhi[p], moves[p - i], group, width, height, stats, seq, dead, dead_f,
                         overflow)
        late = 0  # rows whose high word needs a carry or a high part: kept apart so that the hot
        for r in range(q):  # loop never loads from ``thi`` (compilers hoist such loads out of a branch)
            c = ck[r]
            s = find_slot(table, c, cs[r])
            if table[2 * s] == EMPTY:
                table[2 * s] = c
                fill += 1
            lo = table[2 * s + 1] + flo[cp[r]]
            table[2 * s + 1] = lo
            h = fhi[cp[r]]
            if lo < flo[cp[r]] or h != U64(0):
                if lo < flo[cp[r]]:
                    if h == ~U64(0):
                        overflow[0] = U64(1)
                    h += U64(1)
                cs[late] = s  # cs[late] is no longer needed: late <= r
                ck[late] = h
                late += 1
        for r in range(late):
            t = thi[cs[r]] + ck[r]
            if t < ck[r]:
                overflow[0] = U64(1)
            thi[cs[r]] = t
        if fill > max_fill:
            return -1
    return fill


@jit(nogil=True)
def compact(table: U64s, thi: U64s, count: int) -> tuple[U64s, U64s, I64s, U64s]:
    """The occupied rows of an expand table: keys, count lo words, and the few nonzero hi words (index, value)."""
    keys = np.empty(count, np.uint64)
    lo = np.empty(count, np.uint64)
    n_hi = 0
    for s in range(thi.shape[0]):
        if thi[s] != U64(0):
            n_hi += 1
    hi_at = np.empty(n_hi, np.int64)
    hi = np.empty(n_hi, np.uint64)
    j = 0
    h = 0
    for s in range(table.shape[0] // 2):
        if table[2 * s] != EMPTY:
            keys[j] = table[2 * s]
            lo[j] = table[2 * s + 1]
            if thi[s] != U64(0):
                hi_at[h] = j
                hi[h] = thi[s]
                h += 1
            j += 1
    return keys, lo, hi_at, hi


@jit(nogil=True)
def index_table(keys: U64s, masks: U64s, cap: int) -> U64s:
    """Rows (key, score mask) of one level, hashed: the children's side of the fold."""
    table = np.zeros(2 * cap, np.uint64)
    for i in range(keys.shape[0]):
        k = keys[i]
        t = find_slot(table, k, slot_of(k, cap))
        table[2 * t] = k
        table[2 * t + 1] = masks[i]
    return table


@jit(nogil=True)
def fold(
    keys: U64s, lo: int, hi: int, holes: np.uint64, shifts: I64s, group: int, width: int,
    height: int, table: U64s, out: U64s,
) -> int:
    """Dead-end scores reachable from positions ``lo..hi``: a dead end's own peg count, else its children's union.

    Bit ``p - 1`` of ``out[i]`` stands for ending with ``p`` pegs; ``table`` maps the next
    level's keys to their masks.  Returns how many children were missing from it (0, unless
    the census and the fold disagree).  Releases the GIL, so blocks can run on threads.
    """
    buf, moves, ck, cs, cp = _batch_buffers()
    missing = 0
    for i in range(lo, hi, BATCH):
        e = min(hi, i + BATCH)
        q = _hash_batch(keys, i, e, holes, shifts, group, width, height, table, moves, buf, ck, cs, cp)
        for p in range(i, e):
            out[p] = (U64(1) << U64(popcount(keys[p]) - 1)) if moves[p - i] == 0 else U64(0)
        for r in range(q):
            s = find_slot(table, ck[r], cs[r])
            if table[2 * s] == EMPTY:
                missing += 1
            else:
                out[cp[r]] |= table[2 * s + 1]
    return missing


@jit()
def search_sorted(keys: U64s, lo: int, hi: int, key: np.uint64) -> int:
    """Index of ``key`` in the sorted slice ``keys[lo:hi]``, or -1."""
    while lo < hi:
        mid = (lo + hi) >> 1
        k = keys[mid]
        if k < key:
            lo = mid + 1
        elif k > key:
            hi = mid
        else:
            return mid
    return -1


@jit(nogil=True)
def walk(
    x: np.uint64, bit: np.uint64, draws: Any, holes: np.uint64, shifts: I64s, group: int, width: int,
    height: int, keys: U64s, masks: Any, offsets: I64s, pegs0: int,
) -> U64s:
    """Positions from ``x`` to a dead end in ``bit``'s score, each step a uniform pick among the children
    whose table mask has ``bit`` (``draws[i]`` in [0, 1) makes pick ``i``).  Ends early if the table
    has no such child (the caller checks the end)."""
    path = np.zeros(draws.shape[0] + 1, np.uint64)
    buf = np.empty(MAX_MOVES, np.uint64)
    ok = np.empty(MAX_MOVES, np.uint64)
    path[0] = x
    n = 1
    while n < path.shape[0]:
        level = pegs0 - popcount(x) + 1
        if level + 1 >= offsets.shape[0]:
            break
        lo, hi = offsets[level], offsets[level + 1]
        m = children(x, holes, shifts, buf)
        q = 0
        for j in range(m):
            idx = search_sorted(keys, lo, hi, canonical(buf[j], group, width, height))
            if idx >= 0 and U64(masks[idx]) & bit:
                ok[q] = buf[j]
                q += 1
        if q == 0:
            break
        pick: Word = min(q - 1, np.int64(draws[n - 1] * q))
        x = U64(ok[pick])
        path[n] = x
        n += 1
    return path[:n].copy()
