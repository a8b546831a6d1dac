"""An alias of :func:`pegtwin.game.csvfile.to_csv` for ``gateway/demo.py``'s import; once that module moves
to ``runtime/`` and imports the CSV from ``pegtwin.game``, this one has no caller and goes."""

from ..game.csvfile import to_csv

__all__ = ["to_csv"]
