"""The numba loops of the census: expand a level into the next, and fold scores back up.

Exact path counts live in two uint64 words (lo, hi): the number of move sequences
reaching a middle level passes 2**64 on the English board.  An add that would pass
2**128 sets the overflow flag, so a count is either exact or reported as lost.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .bitboard import MAX_MOVES, I64s, U64s, canonical, children, has_move, orbit_size, popcount

U64 = np.uint64
EMPTY = U64(0)  # no position is the empty board, so 0 marks a free hash slot
_MIX1 = U64(0xBF58476D1CE4E5B9)
_MIX2 = U64(0x94D049BB133111EB)


@nb.njit(cache=True, inline="always")
def slot_of(key: np.uint64, cap: np.int64) -> np.int64:
    """Home slot of a key in a table of ``cap`` slots (splitmix64, then a multiply-shift range cut)."""
    z = key
    z = (z ^ (z >> U64(30))) * _MIX1
    z = (z ^ (z >> U64(27))) * _MIX2
    z = z ^ (z >> U64(31))
    return np.int64(((z >> U64(32)) * U64(cap)) >> U64(32))


@nb.njit(cache=True, inline="always")
def add128(lo: U64s, hi: U64s, i: np.int64, a_lo: np.uint64, a_hi: np.uint64, overflow: U64s) -> None:
    s = lo[i] + a_lo
    carry = U64(1) if s < a_lo else U64(0)
    t = hi[i] + a_hi
    c2 = t < a_hi
    u = t + carry
    if c2 or u < t:
        overflow[0] = U64(1)
    lo[i] = s
    hi[i] = u


@nb.njit(cache=True, nogil=True)
def expand(
    keys: U64s, flo: U64s, fhi: U64s, first: np.int64,
    holes: np.uint64, shifts: I64s, group: np.int64, width: np.int64, height: np.int64,
    tkeys: U64s, tlo: U64s, thi: U64s, fill: I64s, max_fill: np.int64,
    level: I64s, seq_lo: U64s, seq_hi: U64s, dead: I64s, dead_lo: U64s, dead_hi: U64s, overflow: U64s,
) -> np.int64:
    """Add the children of parents ``first..`` to the hash table; returns the next parent to do.

    Stops early (so the caller can grow the table) once ``fill[0]`` passes ``max_fill``.
    Each child class gets the sum, over moves from canonical parents, of the parent's
    count: with counts kept per orbit, that is the number of sequences reaching its orbit.
    ``level[0]`` gathers the distinct positions of the parent level, ``seq_lo/hi[0]`` its sequences;
    ``dead`` [canonical, positions] per peg count, ``dead_lo/hi`` games per peg count.
    """
    cap = tkeys.shape[0]
    buf = np.empty(MAX_MOVES, np.uint64)
    i = first
    n = keys.shape[0]
    while i < n:
        x = keys[i]
        a_lo = flo[i]
        a_hi = fhi[i]
        orb = orbit_size(x, group, width, height)
        level[0] += orb
        add128(seq_lo, seq_hi, 0, a_lo, a_hi, overflow)
        m = children(x, holes, shifts, buf)
        if m == 0:
            p = popcount(x)
            dead[2 * p] += 1
            dead[2 * p + 1] += orb
            add128(dead_lo, dead_hi, p, a_lo, a_hi, overflow)
        for j in range(m):
            c = canonical(buf[j], group, width, height)
            s = slot_of(c, cap)
            while True:
                k = tkeys[s]
                if k == c:
                    break
                if k == EMPTY:
                    tkeys[s] = c
                    fill[0] += 1
                    break
                s += 1
                if s == cap:
                    s = 0
            add128(tlo, thi, s, a_lo, a_hi, overflow)
        i += 1
        if fill[0] > max_fill:
            break
    return i


@nb.njit(cache=True, nogil=True)
def compact(tkeys: U64s, tlo: U64s, thi: U64s, count: np.int64) -> tuple[U64s, U64s, U64s]:
    """The occupied slots of a table, as three dense arrays."""
    keys = np.empty(count, np.uint64)
    lo = np.empty(count, np.uint64)
    hi = np.empty(count, np.uint64)
    j = 0
    for s in range(tkeys.shape[0]):
        if tkeys[s] != EMPTY:
            keys[j] = tkeys[s]
            lo[j] = tlo[s]
            hi[j] = thi[s]
            j += 1
    return keys, lo, hi


@nb.njit(cache=True, nogil=True)
def rehash(tkeys: U64s, tlo: U64s, thi: U64s, cap: np.int64) -> tuple[U64s, U64s, U64s]:
    nkeys = np.zeros(cap, np.uint64)
    nlo = np.zeros(cap, np.uint64)
    nhi = np.zeros(cap, np.uint64)
    for s in range(tkeys.shape[0]):
        k = tkeys[s]
        if k != EMPTY:
            t = slot_of(k, cap)
            while nkeys[t] != EMPTY:
                t += 1
                if t == cap:
                    t = 0
            nkeys[t] = k
            nlo[t] = tlo[s]
            nhi[t] = thi[s]
    return nkeys, nlo, nhi


@nb.njit(cache=True, nogil=True)
def index_table(keys: U64s, masks: U64s, cap: np.int64) -> tuple[U64s, U64s]:
    """An open-addressing table key -> mask for one level (the children's side of the fold)."""
    tk = np.zeros(cap, np.uint64)
    tm = np.zeros(cap, np.uint64)
    for i in range(keys.shape[0]):
        k = keys[i]
        t = slot_of(k, cap)
        while tk[t] != EMPTY:
            t += 1
            if t == cap:
                t = 0
        tk[t] = k
        tm[t] = masks[i]
    return tk, tm


@nb.njit(cache=True, inline="always")
def lookup(tk: U64s, tm: U64s, key: np.uint64) -> np.uint64:
    cap = tk.shape[0]
    t = slot_of(key, cap)
    while True:
        k = tk[t]
        if k == key:
            return tm[t]
        if k == EMPTY:
            return U64(0)
        t += 1
        if t == cap:
            t = 0


@nb.njit(cache=True, nogil=True, parallel=True)
def fold(
    keys: U64s, holes: np.uint64, shifts: I64s, group: np.int64, width: np.int64, height: np.int64,
    tk: U64s, tm: U64s, bad: U64s,
) -> U64s:
    """Dead-end scores reachable from each position: its own peg count at a dead end, else its children's union.

    Bit ``p - 1`` stands for ending with ``p`` pegs.  ``bad[0]`` counts children missing from the
    next level's table, which would mean the census and the fold disagree.
    """
    n = keys.shape[0]
    out = np.empty(n, np.uint64)
    missing = 0
    for i in nb.prange(n):
        buf = np.empty(MAX_MOVES, np.uint64)
        x = keys[i]
        m = children(x, holes, shifts, buf)
        if m == 0:
            out[i] = U64(1) << U64(popcount(x) - 1)
            continue
        acc = U64(0)
        for j in range(m):
            got = lookup(tk, tm, canonical(buf[j], group, width, height))
            if got == U64(0):
                missing += 1
            acc |= got
        out[i] = acc
    bad[0] += U64(missing)
    return out


@nb.njit(cache=True)
def search_sorted(keys: U64s, lo: np.int64, hi: np.int64, key: np.uint64) -> np.int64:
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


@nb.njit(cache=True)
def child_masks(
    x: np.uint64, holes: np.uint64, shifts: I64s, group: np.int64, width: np.int64, height: np.int64,
    keys: U64s, masks: U64s, lo: np.int64, hi: np.int64,
) -> tuple[U64s, U64s]:
    """Children of ``x`` and the score masks the table gives them (0 when a child is not in the level)."""
    buf = np.empty(MAX_MOVES, np.uint64)
    m = children(x, holes, shifts, buf)
    kids = buf[:m].copy()
    out = np.zeros(m, np.uint64)
    for j in range(m):
        idx = search_sorted(keys, lo, hi, canonical(kids[j], group, width, height))
        if idx >= 0:
            out[j] = U64(masks[idx])
    return kids, out


@nb.njit(cache=True)
def is_dead_end(x: np.uint64, holes: np.uint64, shifts: I64s) -> bool:
    return not has_move(x, holes, shifts)
