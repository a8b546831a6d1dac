"""The paper's CSV now lives in :mod:`pegtwin.game.csvfile`; this name stays only for ``gateway/demo.py``,
which another change moves to ``runtime/`` (its import goes there, then this module goes)."""

from ..game.csvfile import to_csv

__all__ = ["to_csv"]
