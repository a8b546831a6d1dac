"""The rules of peg solitaire, in one pure module every service, checker and command uses.

:mod:`.rules` (a jump, the legal jumps, applying one), :mod:`.ledger` (which peg, named by its starting
cell, stands where as grab, release and remove events arrive) and :mod:`.csvfile` (the paper's Table VI CSV).
The board layouts themselves are data (``pegtwin.boards``).
"""

from .csvfile import HEADER, CheckedGame, CsvError, CsvGame, read_games, to_csv, verify
from .ledger import LedgerError, PegLedger
from .rules import IllegalJump, Jump, apply_jump, blocked, is_dead_end, legal_jumps, replay, why_illegal

__all__ = [
    "HEADER", "CheckedGame", "CsvError", "CsvGame", "IllegalJump", "Jump", "LedgerError", "PegLedger", "apply_jump",
    "blocked", "is_dead_end", "legal_jumps", "read_games", "replay", "to_csv", "verify", "why_illegal",
]
