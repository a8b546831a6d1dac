"""The ``pegtwin`` command: each area adds its subcommands from its own ``commands`` module.

A bad argument prints one clear line and exits 2 (argparse's convention); a
:class:`CliError` raised by a command prints its message and exits with its code.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from . import __version__

# Modules that contribute subcommands through ``add_commands(subparsers)``.
COMMAND_MODULES = (
    "pegtwin.solver.commands",
    "pegtwin.planner.commands",
    "pegtwin.animator.commands",
    "pegtwin.renderer.commands",
    "pegtwin.gateway.commands",
    "pegtwin.runtime.commands",
    "pegtwin.contracts.commands",
)

Handler = Callable[[argparse.Namespace], int]


class CliError(Exception):
    """An error to print as one line, exiting with ``code``."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        # One line, not argparse's usage block: scripts and people read it alike.
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pegtwin", description="A live digital twin of English peg solitaire over MQTT.")
    parser.add_argument("--version", action="version", version=f"pegtwin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and (name == exc.name or name.startswith(exc.name + ".")):
                continue
            raise
        module.add_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        return handler(args)
    except CliError as exc:
        print(f"pegtwin {args.command}: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        return 130
