"""Which peg stands where: the grab, release and remove events of a game, folded one by one.

Pegs are named by their starting cell (``PlanEvent.peg``, ``Pose.held_peg``), and a ledger starts from any
board, not only the standard start.  The strict operations (:meth:`PegLedger.grab`, ``release``,
``remove``, ``play``) refuse an event the board contradicts, naming it; the checkers judge a stream by them.
The forcing ones (``take``, ``put``, ``drop``) believe the event whatever the ledger thought, for a viewer
that must heal from lost messages rather than judge them.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

from .rules import Jump, blocked

EventKind = Literal["grab", "release", "remove"]


class LedgerError(ValueError):
    """An event the ledger contradicts.  ``about``: "hand" (what is held) or "board" (what stands where)."""

    def __init__(self, about: Literal["hand", "board"], message: str) -> None:
        self.about = about
        super().__init__(message)


class PegLedger:
    """The pegs of one game: cell -> peg standing there, and the peg in hand."""

    def __init__(self, start: Iterable[int]) -> None:
        self.start = frozenset(start)
        self.reset()

    def reset(self) -> None:
        """Back to the start board, nothing in hand."""
        self.pegs: dict[int, int] = {c: c for c in sorted(self.start)}  # cell -> peg
        self.held: int | None = None

    @property
    def occupied(self) -> frozenset[int]:
        return frozenset(self.pegs)

    def cell_of(self, peg: int) -> int | None:
        """The cell where ``peg`` stands, or None (held, removed or never on the board)."""
        return next((c for c, p in self.pegs.items() if p == peg), None)

    def standing(self) -> dict[int, int]:
        """peg -> cell of every standing peg."""
        return {p: c for c, p in self.pegs.items()}

    # --- strict: an event the board contradicts is refused, the ledger left as it was -----------------------

    def grab(self, peg: int, cell: int) -> None:
        if self.held is not None:
            raise LedgerError("hand", f"grabs peg {peg} while holding peg {self.held}")
        if self.pegs.get(cell) != peg:
            raise LedgerError("board", f"grabs peg {peg} at cell {cell}, where peg {self.pegs.get(cell)} stands")
        del self.pegs[cell]
        self.held = peg

    def release(self, peg: int, cell: int) -> None:
        if self.held != peg:
            raise LedgerError("hand", f"releases peg {peg} while holding {self.held}")
        if cell in self.pegs:
            raise LedgerError("board", f"releases peg {peg} onto cell {cell}, where peg {self.pegs[cell]} stands")
        self.pegs[cell] = peg
        self.held = None

    def remove(self, peg: int, cell: int) -> None:
        if self.pegs.get(cell) != peg:
            raise LedgerError("board", f"removes peg {peg} at cell {cell}, where peg {self.pegs.get(cell)} stands")
        del self.pegs[cell]

    def apply(self, kind: EventKind, peg: int, cell: int) -> None:
        """One board event by its kind."""
        {"grab": self.grab, "release": self.release, "remove": self.remove}[kind](peg, cell)

    def play(self, jump: Jump) -> tuple[int, int]:
        """A whole jump at once (grab, release, remove); the moving and the jumped peg."""
        f, o, t = jump
        why = blocked(self.pegs, jump)
        if why is not None:
            raise LedgerError("board", why)
        if self.held is not None:
            raise LedgerError("hand", f"jumps from cell {f} while holding peg {self.held}")
        peg, jumped = self.pegs.pop(f), self.pegs.pop(o)
        self.pegs[t] = peg
        return peg, jumped

    # --- forcing: the event is believed, whatever the ledger thought --------------------------------------------

    def take(self, peg: int) -> None:
        """``peg`` no longer stands anywhere (lifted, or gone)."""
        cell = self.cell_of(peg)
        if cell is not None:
            del self.pegs[cell]

    def put(self, peg: int, cell: int) -> None:
        """``peg`` stands at ``cell``, replacing whatever the ledger had there and wherever it stood before."""
        self.take(peg)
        self.pegs[cell] = peg
