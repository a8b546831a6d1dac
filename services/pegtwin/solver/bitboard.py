"""A board as one 64-bit word: cell (row, col) is bit ``8 * row + col``.

The 8-bit row stride turns the grid's symmetries into a handful of word operations
(a vertical flip is a byte swap, a horizontal flip three delta swaps, a transpose
three more), and a jump in one direction for every peg at once into two shifts.
Which of the eight grid symmetries a layout has, and which jumps it allows, is
derived from :class:`pegtwin.boards.Board` data, never assumed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import cache, cached_property
from typing import Any, TypeVar, cast

import numba as nb
import numpy as np
import numpy.typing as npt

from ..boards import Board, load_board

F = TypeVar("F", bound=Callable[..., Any])


def jit(**options: Any) -> Callable[[F], F]:
    """``numba.njit`` with its compiled code cached on disk, typed for mypy."""
    return cast(Callable[[F], F], nb.njit(cache=True, **options))


U64 = np.uint64
# A machine integer inside numba code: numba infers int64 or uint64 where mypy sees only numpy scalars.
Word = Any
U64s = npt.NDArray[np.uint64]
I64s = npt.NDArray[np.int64]
I32s = npt.NDArray[np.int32]
STRIDE = 8
MAX_MOVES = 4 * 64  # an upper bound on the jumps from one position (4 directions x 64 bits)

_M1 = U64(0x5555555555555555)
_M2 = U64(0x3333333333333333)
_M4 = U64(0x0F0F0F0F0F0F0F0F)
_B8 = U64(0x00FF00FF00FF00FF)
_B16 = U64(0x0000FFFF0000FFFF)
_T1 = U64(0x00AA00AA00AA00AA)
_T2 = U64(0x0000CCCC0000CCCC)
_T4 = U64(0x00000000F0F0F0F0)


@jit(inline="always")
def _shr(x: np.uint64, s: int) -> np.uint64:
    """Shift toward lower bits by ``s`` (toward higher bits when negative)."""
    if s >= 0:
        return x >> U64(s)
    return x << U64(-s)


@jit(inline="always")
def _shl(x: np.uint64, s: int) -> np.uint64:
    if s >= 0:
        return x << U64(s)
    return x >> U64(-s)


@jit(inline="always")
def hflip(x: np.uint64, width: int) -> np.uint64:
    """Mirror every row (column c -> width-1-c): reverse each byte, then shift the row back into place."""
    x = ((x >> U64(1)) & _M1) | ((x & _M1) << U64(1))
    x = ((x >> U64(2)) & _M2) | ((x & _M2) << U64(2))
    x = ((x >> U64(4)) & _M4) | ((x & _M4) << U64(4))
    keep = U64((1 << width) - 1) * U64(0x0101010101010101)
    return (x >> U64(STRIDE - width)) & keep


@jit(inline="always")
def vflip(x: np.uint64, height: int) -> np.uint64:
    """Mirror the rows (row r -> height-1-r): a byte swap, shifted back down."""
    x = ((x >> U64(8)) & _B8) | ((x & _B8) << U64(8))
    x = ((x >> U64(16)) & _B16) | ((x & _B16) << U64(16))
    x = (x >> U64(32)) | (x << U64(32))
    return x >> U64(STRIDE * (STRIDE - height))


@jit(inline="always")
def transpose(x: np.uint64) -> np.uint64:
    """Swap rows and columns of the 8x8 bit matrix (Hacker's Delight, three delta swaps)."""
    t = (x ^ (x >> U64(7))) & _T1
    x = x ^ t ^ (t << U64(7))
    t = (x ^ (x >> U64(14))) & _T2
    x = x ^ t ^ (t << U64(14))
    t = (x ^ (x >> U64(28))) & _T4
    x = x ^ t ^ (t << U64(28))
    return x


@jit(inline="always")
def image(x: np.uint64, k: int, width: int, height: int) -> np.uint64:
    """Symmetry ``k`` (0..7) of the grid: transpose if bit 2, then mirror rows if bit 0, columns if bit 1."""
    if k & 4:
        x = transpose(x)
    if k & 1:
        x = hflip(x, width)
    if k & 2:
        x = vflip(x, height)
    return x


@jit(inline="always")
def images(x: np.uint64, width: int, height: int) -> tuple[np.uint64, ...]:
    """All eight grid images of ``x``, indexed like :func:`image`."""
    h = hflip(x, width)
    t = transpose(x)
    th = hflip(t, width)
    return (x, h, vflip(x, height), vflip(h, height), t, th, vflip(t, height), vflip(th, height))


@jit(inline="always")
def canonical(x: np.uint64, group: int, width: int, height: int) -> np.uint64:
    """The least image of ``x`` under the symmetries whose bit is set in ``group`` (bit k: symmetry k)."""
    imgs = images(x, width, height)
    best = x
    for k in range(1, 8):
        if group >> k & 1 and imgs[k] < best:
            best = imgs[k]
    return best


@jit(inline="always")
def _fixed(imgs: tuple[np.uint64, ...], x: np.uint64, group: int) -> Word:
    """How many of the symmetries in ``group`` map ``x`` (whose images are ``imgs``) to itself."""
    fixed = 0
    for k in range(8):
        if group >> k & 1 and imgs[k] == x:
            fixed += 1
    return fixed


@jit(inline="always")
def orbit_of(order: int, fixed: int) -> Word:
    """The orbit's size: the group's order over the stabiliser's, both powers of two (a shift, not a division)."""
    return order >> (np.int64(fixed > 1) + np.int64(fixed > 2) + np.int64(fixed > 4))


@jit(inline="always")
def orbit_size(x: np.uint64, group: int, width: int, height: int) -> Word:
    """How many distinct positions the symmetries map ``x`` to: the group's order over the stabiliser's."""
    return orbit_of(popcount(U64(group)), _fixed(images(x, width, height), x, group))


@jit(inline="always")
def popcount(x: np.uint64) -> Word:
    x = x - ((x >> U64(1)) & _M1)
    x = (x & _M2) + ((x >> U64(2)) & _M2)
    x = (x + (x >> U64(4))) & _M4
    return np.int64((x * U64(0x0101010101010101)) >> U64(56))


@jit(inline="always")
def _jumps(x: np.uint64, holes: np.uint64, shifts: I64s, moved: U64s, group: int, width: int, height: int,
           out: U64s, canon: bool) -> tuple[Word, Word]:
    """Every position one jump from ``x`` into ``out``, canonical when ``canon``; returns how many (0: a dead end).

    Also returns how many symmetries fix ``x`` when ``canon`` (from the images it needs anyway), else 1.

    For a direction of bit offset s, the pegs that can jump are those with a peg at +s and
    an empty hole at +2s: ``x & (x >> s) & (empty >> 2s)``, all at once.  The padding column
    (and rows beyond the board) hold no peg, so no jump wraps around an edge.  (``canon`` is
    a constant at every call, so the compiler keeps one branch.)
    """
    imgs = images(x, width, height)  # unused (and dropped by the compiler) when not canon
    # a symmetry outside the group stands in as the identity (``moved`` does the same), so that
    # every child takes the least of eight images without a branch
    i0 = imgs[0]
    i1 = imgs[1] if group >> 1 & 1 else x
    i2 = imgs[2] if group >> 2 & 1 else x
    i3 = imgs[3] if group >> 3 & 1 else x
    i4 = imgs[4] if group >> 4 & 1 else x
    i5 = imgs[5] if group >> 5 & 1 else x
    i6 = imgs[6] if group >> 6 & 1 else x
    i7 = imgs[7] if group >> 7 & 1 else x
    empty = holes & ~x
    n = 0
    for d in range(shifts.shape[0]):
        s = shifts[d]
        movers = x & _shr(x, s) & _shr(empty, 2 * s)
        while movers:
            b = movers & (~movers + U64(1))
            movers ^= b
            if canon:
                m = moved[d, popcount(b - U64(1))]
                out[n] = min(min(min(i0 ^ m[0], i1 ^ m[1]), min(i2 ^ m[2], i3 ^ m[3])),
                             min(min(i4 ^ m[4], i5 ^ m[5]), min(i6 ^ m[6], i7 ^ m[7])))
            else:
                out[n] = x ^ b ^ _shl(b, s) ^ _shl(b, 2 * s)
            n += 1
    return n, _fixed(imgs, x, group) if canon else 1


_NOT_MOVED = np.zeros((1, 64, 8), np.uint64)  # :func:`children` reads no move images


@jit(inline="always")
def children(x: np.uint64, holes: np.uint64, shifts: I64s, out: U64s) -> int:
    """Write every position one jump from ``x`` into ``out``; returns how many (0: a dead end)."""
    n: int = _jumps(x, holes, shifts, _NOT_MOVED, 1, 1, 1, out, False)[0]
    return n


@jit()
def move_images(holes: np.uint64, shifts: I64s, width: int, height: int, group: int) -> U64s:
    """``[d, b, k]``: the eight images of the three cells a jump in direction ``d`` from bit ``b`` changes.

    Every symmetry is a permutation of the board's bits, so it maps ``a ^ b`` to the XOR of
    the images: a child's images are its parent's XOR the move's, eight XORs instead of the
    word shuffles of :func:`images` for every child.  A symmetry outside ``group`` gets the
    move itself (the identity's image).
    """
    out = np.zeros((shifts.shape[0], 64, 8), np.uint64)
    for d in range(shifts.shape[0]):
        s = shifts[d]
        for b in range(64):
            one = U64(1) << U64(b)
            move = one ^ _shl(one, s) ^ _shl(one, 2 * s)
            if popcount(move) == 3 and move & holes == move:
                imgs = images(move, width, height)
                for k in range(8):
                    out[d, b, k] = imgs[k] if group >> k & 1 else move
    return out


@jit(inline="always")
def canonical_children(x: np.uint64, holes: np.uint64, shifts: I64s, moved: U64s, group: int, width: int,
                       height: int, out: U64s) -> int:
    """:func:`children` of ``x``, each already :func:`canonical`; ``moved`` is :func:`move_images`' table."""
    n: int = _jumps(x, holes, shifts, moved, group, width, height, out, True)[0]
    return n


@jit(inline="always")
def canonical_children_fixed(x: np.uint64, holes: np.uint64, shifts: I64s, moved: U64s, group: int, width: int,
                             height: int, out: U64s) -> tuple[Word, Word]:
    """:func:`canonical_children`, and how many symmetries fix ``x`` (see :func:`orbit_of`)."""
    return _jumps(x, holes, shifts, moved, group, width, height, out, True)


def make_codec(holes: int, rows: int) -> U64s:
    """Lookup rows that turn a bitboard into its compact code (cell bits side by side, in cell order) and back.

    Rows ``0..rows-1`` map row ``r``'s byte to its cells' bits, already at their place in the
    code; rows ``rows..2*rows-1`` map a row's chunk of the code back to its byte in the word.
    The last row holds ``rows``, ``drop``, the code's bits, then each row's code offset and chunk mask.  On a
    board of 33 cells the code drops its lowest bit (the first cell): within a level the
    peg count gives it back, so a code fits 32 bits and keeps the order of the words.
    Byte tables, not ``pext``: ``pext`` is microcoded on some CPUs.
    """
    n_cells = bin(holes).count("1")
    out = np.zeros((2 * rows + 1, 256), np.uint64)
    off = 0
    for r in range(rows):
        row_holes = holes >> (STRIDE * r) & 0xFF
        cols = [c for c in range(STRIDE) if row_holes >> c & 1]
        for byte in range(256):
            packed = sum(1 << (off + i) for i, c in enumerate(cols) if byte >> c & 1)
            out[r, byte] = packed
        for chunk in range(1 << len(cols)):
            out[rows + r, chunk] = sum(1 << (STRIDE * r + c) for i, c in enumerate(cols) if chunk >> i & 1)
        out[2 * rows, 3 + r] = off
        out[2 * rows, 3 + rows + r] = (1 << len(cols)) - 1
        off += len(cols)
    out[2 * rows, 0] = rows
    out[2 * rows, 1] = 1 if n_cells == 33 else 0
    out[2 * rows, 2] = n_cells - int(out[2 * rows, 1])  # bits of a code
    return out


def code_bits(codec: U64s) -> int:
    """How many bits a code of the codec takes."""
    return int(codec[-1, 2])


@jit(inline="always")
def encode(x: np.uint64, codec: U64s) -> Word:
    """The compact code of bitboard ``x`` (see :func:`make_codec`)."""
    rows = codec.shape[0] // 2
    c = U64(0)
    for r in range(rows):
        c |= codec[r, (x >> U64(STRIDE * r)) & U64(0xFF)]
    return c >> codec[2 * rows, 1]


@jit(inline="always")
def decode(c: np.uint64, pegs: int, codec: U64s) -> np.uint64:
    """The bitboard of code ``c`` of a position with ``pegs`` pegs."""
    rows = codec.shape[0] // 2
    y = U64(c)
    if codec[2 * rows, 1]:
        y = (y << U64(1)) | U64(pegs - popcount(y))
    x = U64(0)
    for r in range(rows):
        x |= codec[rows + r, (y >> codec[2 * rows, 3 + r]) & codec[2 * rows, 3 + rows + r]]
    return x


@jit()
def encode_one(x: np.uint64, codec: U64s) -> np.uint64:
    return U64(encode(x, codec))


@jit()
def encode_many(xs: U64s, codec: U64s, out: Any) -> None:
    for i in range(xs.shape[0]):
        out[i] = encode(xs[i], codec)


@jit()
def decode_many(codes: Any, lo: int, hi: int, offsets: I64s, pegs0: int, codec: U64s) -> U64s:
    """Bitboards of ``codes[lo:hi]``, a slice of a table whose level ``l`` spans ``offsets[l]..offsets[l+1]``."""
    out = np.empty(max(0, hi - lo), np.uint64)
    level = 0
    for i in range(lo, hi):
        while offsets[level + 1] <= i:
            level += 1
        out[i - lo] = decode(U64(codes[i]), pegs0 - level, codec)
    return out


@jit()
def canonical_many(xs: U64s, group: int, width: int, height: int) -> U64s:
    out = np.empty_like(xs)
    for i in range(xs.shape[0]):
        out[i] = canonical(xs[i], group, width, height)
    return out


@jit()
def image_many(xs: U64s, k: int, width: int, height: int) -> U64s:
    out = np.empty_like(xs)
    for i in range(xs.shape[0]):
        out[i] = image(xs[i], k, width, height)
    return out


@jit()
def children_of(x: np.uint64, holes: np.uint64, shifts: I64s) -> U64s:
    out = np.empty(MAX_MOVES, np.uint64)
    n = children(x, holes, shifts, out)
    return out[:n].copy()


def _grid_map(k: int, rows: int, cols: int) -> tuple[int, int] | None:
    """The grid shape symmetry ``k`` lands in, or None when it does not map the grid onto itself."""
    if k & 4 and rows != cols:
        return None
    return rows, cols


def _apply_rc(k: int, r: int, c: int, rows: int, cols: int) -> tuple[int, int]:
    """Symmetry ``k`` on grid coordinates, in the same order as :func:`image`."""
    if k & 4:
        r, c = c, r
    if k & 1:
        c = cols - 1 - c
    if k & 2:
        r = rows - 1 - r
    return r, c


def _cell_map(board: Board, k: int) -> dict[int, int]:
    out = {}
    for cell in board.cells:
        r, c = _apply_rc(k, *board.rc(cell), board.rows, board.cols)
        out[cell] = r * board.cols + c
    return out


@dataclass(frozen=True)
class BitboardLayout:
    """What the word-level kernels need to know about a board, derived from its data."""

    board: Board
    holes: int  # bit mask of the playable cells
    start: int  # bit mask of the standard start
    shifts: tuple[int, ...]  # bit offset of each jump direction
    group: int  # bit k set: symmetry k maps the board (holes, jumps and start) onto itself
    cell_bit: tuple[int, ...]  # cell index -> bit index, for every grid cell

    @property
    def width(self) -> int:
        return self.board.cols

    @property
    def height(self) -> int:
        return self.board.rows

    @property
    def shifts_array(self) -> I64s:
        return np.array(self.shifts, dtype=np.int64)

    @cached_property
    def moved(self) -> U64s:
        """The images of every jump's three cells (see :func:`move_images`)."""
        return move_images(U64(self.holes), self.shifts_array, self.width, self.height, self.group)

    @property
    def symmetries(self) -> tuple[int, ...]:
        return tuple(k for k in range(8) if self.group >> k & 1)

    def permutation(self, k: int) -> dict[int, int]:
        """Symmetry ``k`` as a map of cells, computed on coordinates (a second route, for checks)."""
        return _cell_map(self.board, k)

    # --------------------------------------------------------- conversions
    def mask(self, cells: Iterable[int]) -> int:
        m = 0
        for cell in cells:
            m |= 1 << self.cell_bit[cell]
        return m

    def cells(self, mask: int) -> list[int]:
        """Occupied cells of a mask, ascending."""
        return [cell for cell in self.board.cells if mask >> self.cell_bit[cell] & 1]

    def bit(self, cell: int) -> int:
        return 1 << self.cell_bit[cell]

    def canonical(self, mask: int) -> int:
        return int(canonical(U64(mask), self.group, self.width, self.height))

    def children(self, mask: int) -> list[int]:
        return [int(c) for c in children_of(U64(mask), U64(self.holes), self.shifts_array)]

    def move_of(self, parent: int, child: int) -> tuple[int, int, int]:
        """The jump (from, over, to) that turns ``parent`` into ``child``: the peg jumped over sits halfway."""
        gone, came = parent & ~child, child & ~parent
        if gone.bit_count() == 2 and came.bit_count() == 1:
            to = came.bit_length() - 1
            a, b = (gone & -gone).bit_length() - 1, gone.bit_length() - 1
            over, frm = (a, b) if 2 * a == b + to else (b, a)
            jump = (self._cell_of[frm], self._cell_of[over], self._cell_of[to])
            if 2 * over == frm + to and jump in self._jumps:
                return jump
        raise ValueError("the two positions are not one jump apart")

    @cached_property
    def _cell_of(self) -> dict[int, int]:
        return {self.cell_bit[c]: c for c in self.board.cells}

    @cached_property
    def _jumps(self) -> frozenset[tuple[int, int, int]]:
        return frozenset(self.board.jumps())


def geometry_of(board: Board) -> BitboardLayout:
    """Bit layout, jump offsets and symmetry group of a board; refuses layouts the word cannot hold."""
    if board.rows > STRIDE or board.cols > STRIDE - 1:
        raise ValueError(f"board {board.name!r} is {board.rows}x{board.cols}; the bitboard holds at most 8x7")
    cell_bit = tuple((c // board.cols) * STRIDE + c % board.cols for c in range(board.rows * board.cols))
    holes = sum(1 << cell_bit[c] for c in board.cells)
    start = sum(1 << cell_bit[c] for c in board.start)
    shifts = tuple(dr * STRIDE + dc for dr, dc in board.directions)
    cells = board.cell_set
    jumps = set(board.jumps())
    group = 0
    for k in range(8):
        if _grid_map(k, board.rows, board.cols) is None:
            continue
        perm = _cell_map(board, k)
        if set(perm.values()) != cells:
            continue
        if {(perm[f], perm[o], perm[t]) for f, o, t in jumps} != jumps:
            continue
        if {perm[c] for c in board.start} != board.start:
            continue  # the reachable set is symmetric only under symmetries that fix the start
        group |= 1 << k
    if board.symmetry == "none":
        group = 1  # the layout asks to be treated without symmetry
    return BitboardLayout(board, holes, start, shifts, group, cell_bit)


@cache
def load_geometry(name: str = "english") -> BitboardLayout:
    return geometry_of(load_board(name))
