"""The ``pegtwin`` command: each area adds its subcommands from its own ``commands`` module.

A bad argument prints one clear line and exits 2 (argparse's convention); a
:class:`CliError` raised by a command prints its message and exits with its code.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Callable, Sequence

from . import __version__

# Modules that contribute subcommands through ``add_commands(subparsers)``, with the commands each adds.
# Running one command imports only its module, so a service process does not carry the others' libraries
# (numba, scipy, pyrender); ``--help`` imports them all. tests/unit/test_cli.py keeps this table true.
COMMANDS: dict[str, tuple[str, ...]] = {
    "pegtwin.solver.commands": ("census", "solve", "verify", "solver"),
    "pegtwin.planner.commands": ("planner", "plan"),
    "pegtwin.animator.commands": ("animator", "check"),
    "pegtwin.renderer.commands": ("renderer", "render"),
    "pegtwin.gateway.commands": ("gateway", "demo", "replay"),
    "pegtwin.runtime.commands": ("up", "watch"),
    "pegtwin.contracts.commands": ("schemas",),
    "pegtwin.export.commands": ("export",),
    "pegtwin.foxglove.record": ("record",),
    "pegtwin.boardsim": ("board-sim",),
}
COMMAND_MODULES = tuple(COMMANDS)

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


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``command``, only the module that provides it is imported."""
    parser = _Parser(prog="pegtwin", description="A live digital twin of English peg solitaire over MQTT.")
    parser.add_argument("--version", action="version", version=f"pegtwin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    wanted = [m for m, names in COMMANDS.items() if command in names] or list(COMMANDS)
    for name in wanted:
        importlib.import_module(name).add_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(args_in[0] if args_in else None)
    argv = args_in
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
    except BrokenPipeError:  # ``pegtwin census --json | head``: the reader has all it wanted
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 141
