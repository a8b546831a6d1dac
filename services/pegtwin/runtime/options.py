"""``pegtwin demo``'s options, checked once: a bad one is a one-line :class:`CliError`."""

from __future__ import annotations

import argparse
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from ..cli import CliError
from ..contracts import GameRequest
from ..gateway.api import validation_reason


@dataclass(frozen=True)
class DemoOptions:
    request: GameRequest
    out: Path
    browser: bool
    broker: str | None
    port: int
    timeout: float
    video: str = "stream"

    @property
    def game_id(self) -> str:
        assert self.request.game_id is not None  # from_args always names the game
        return self.request.game_id

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> DemoOptions:
        board = _board(args.board)
        score = args.score if args.score is not None or board is not None else 1
        try:
            request = GameRequest(game_id=f"demo-{uuid.uuid4().hex[:8]}", score=score, board=board,
                                  realtime=not args.fast, fps=args.fps)
        except ValidationError as exc:
            raise CliError(validation_reason(exc)) from None
        out = _writable_dir(Path(args.out))
        video = args.video if args.video != "auto" else ("render" if args.fast else "stream")
        return cls(request, out, not args.no_browser, args.broker, args.port, args.timeout, video)


def _board(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(c) for c in text.replace(" ", "").split(",") if c]
    except ValueError:
        raise CliError(f"--board must list cell numbers separated by commas, got {text!r}") from None


def _writable_dir(out: Path) -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"cannot create --out directory {out}: {exc.strerror}") from None
    if not os.access(out, os.W_OK):
        raise CliError(f"--out directory {out} is not writable")
    return out
