"""The ``pegtwin`` command: each area adds its subcommands from its own ``commands`` module.

A bad argument prints one clear line and exits 2 (argparse's convention); a
:class:`CliError` raised by a command prints its message and exits with its code.
Every such line ends with what to do: the command's own ``hint``, else the one
:func:`hint_for` finds for the failure behind the error (a broker that does not
answer, a port in use, a path that cannot be written, a file that is not a
recording or not a valid game CSV, a score or board with no game).  An ``OSError``
that reaches :func:`main` is shown the same way, never as a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

from . import __version__

# Modules that contribute subcommands through ``add_commands(subparsers)``, with the commands each adds.
# Running one command imports only its module, so a service process does not carry the others' libraries
# (numba, scipy, pyrender); ``--help`` imports them all, and each imports at its top only what its parser needs
# (its handlers import the rest). tests/unit/test_cli.py keeps this table true and the parser light.
COMMANDS: dict[str, tuple[str, ...]] = {
    "pegtwin.solver.commands": ("census", "solve", "verify", "solver"),
    "pegtwin.planner.commands": ("planner", "plan"),
    "pegtwin.animator.commands": ("animator", "check"),
    "pegtwin.renderer.commands": ("renderer", "render"),
    "pegtwin.gateway.commands": ("gateway",),
    "pegtwin.runtime.commands": ("up", "demo", "replay", "watch"),
    "pegtwin.schemas": ("schemas",),
    "pegtwin.export.commands": ("export",),
    "pegtwin.foxglove.record": ("record",),
    "pegtwin.boardsim": ("board-sim",),
}
COMMAND_MODULES = tuple(COMMANDS)

Handler = Callable[[argparse.Namespace], int]


class CliError(Exception):
    """An error to print as one line, exiting with ``code``; ``hint`` says what to do (else :func:`hint_for`)."""

    def __init__(self, message: str, code: int = 2, hint: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.hint = hint


BROKER_HINT = "check that a broker runs at that URL (e.g. mosquitto -p PORT) or pass --broker with one that does"
PATH_HINT = "choose a path you can write (e.g. another --out)"

# What to do, by the failure behind an error: (module, exception class, hint).  The module is only looked up
# in sys.modules, so this table imports nothing (an exception of a module never imported cannot occur).
HINTS: tuple[tuple[str, str, str], ...] = (
    ("pegtwin.bus", "BusError", BROKER_HINT),
    ("pegtwin.recording", "NotARecording", "pass an MCAP recording, such as the recording.mcap pegtwin demo writes"),
    ("pegtwin.game.csvfile", "CsvError", "fix that row: game_id,game_score,move_index_1,move_index_2,move_index_3, "
                                         "all integers (pegtwin solve writes such a file)"),
    ("pegtwin.solver.games", "UnknownScore", "ask for one of those scores"),
    ("pegtwin.solver.games", "IllegalBoard", "list each occupied hole once, as cells 0..48 row-major on the 7x7 "
                                             "grid (centre 24), e.g. --board 10,17,24"),
)
ERRNO_HINTS: dict[int, str] = {
    errno.EADDRINUSE: "choose another --port, or stop the program that listens there",
    errno.EADDRNOTAVAIL: "choose an address of this machine (e.g. --host 127.0.0.1)",
    errno.ECONNREFUSED: BROKER_HINT,
    errno.EHOSTUNREACH: BROKER_HINT,
    errno.ETIMEDOUT: BROKER_HINT,
    errno.EACCES: PATH_HINT,
    errno.EPERM: PATH_HINT,
    errno.EROFS: PATH_HINT,
    errno.ENOTDIR: PATH_HINT,
    errno.EISDIR: PATH_HINT,
    errno.ENOSPC: "free some disk space or choose another --out",
    errno.ENOENT: "check the path",
}


def _chain(exc: BaseException) -> Iterator[BaseException]:
    """``exc`` and what it was raised from or while handling (``raise ... from None`` keeps ``__context__``)."""
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        yield current
        current = current.__cause__ or current.__context__


def hint_for(exc: BaseException) -> str | None:
    """What the user can do about ``exc``, from its own hint, its type or its errno, looking down its chain."""
    for link in _chain(exc):
        hint = getattr(link, "hint", None)
        if isinstance(hint, str) and hint:
            return hint
        for module_name, class_name, text in HINTS:
            cls = getattr(sys.modules.get(module_name), class_name, None)
            if isinstance(cls, type) and isinstance(link, cls):
                return text
        if isinstance(link, OSError) and link.errno in ERRNO_HINTS:
            return ERRNO_HINTS[link.errno]
    return None


def one_line(command: str | None, exc: BaseException) -> str:
    """``pegtwin COMMAND: what failed; what to do`` on a single line."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, OSError) and not isinstance(exc, CliError) and exc.filename is not None \
            and str(exc.filename) not in text:
        text = f"{text}: {exc.filename}"
    hint = hint_for(exc)
    prefix = f"pegtwin {command}" if command else "pegtwin"
    return f"{prefix}: {text}; {hint}" if hint else f"{prefix}: {text}"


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
        print(one_line(args.command, exc), file=sys.stderr)
        return exc.code
    except BrokenPipeError:  # ``pegtwin census --json | head``: the reader has all it wanted
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 141
    except OSError as exc:  # a path, port or connection the user gave: one line, not a traceback
        print(one_line(args.command, exc), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


N = TypeVar("N", int, float)


def number_type(parse: Callable[[str], N], what: str, ok: Callable[[N], bool], bound: str) -> Callable[[str], N]:
    """An argparse type: ``parse`` the text as ``what``, and refuse it unless ``ok`` (saying ``bound``)."""

    def convert(text: str) -> N:
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{text!r}: {bound}")
        return value

    return convert


port_number = number_type(int, "a port number", lambda p: 0 <= p <= 65535, "a port is 0..65535 (0: any free one)")
positive_number = number_type(float, "a number", lambda v: v > 0, "must be greater than 0")
