"""``python -m pegtwin.renderer renderer|render ...``: the renderer's commands alone.

``pegtwin <command>`` builds its parser from every area's ``commands`` module,
and some of those import numba and scipy at once: about 100 MB resident that a
renderer process never uses.  This entry point registers only the renderer's
commands, so a renderer started this way stays within its memory budget.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from ..cli import CliError, _Parser
from .commands import add_commands


def main(argv: Sequence[str] | None = None) -> int:
    parser = _Parser(prog="python -m pegtwin.renderer", description="pegtwin's renderer commands only.")
    add_commands(parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser))
    args = parser.parse_args(argv)
    if getattr(args, "handler", None) is None:
        parser.print_help()
        return 2
    try:
        code: int = args.handler(args)
        return code
    except CliError as exc:
        print(f"pegtwin {args.command}: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
