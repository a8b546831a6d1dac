"""``pegtwin board-sim``: a person playing a real board, seen by a camera, as a client that publishes observations.

The core (:class:`BoardSim`) has no bus and no clock of its own: each camera tick is given the time, plays a
move when one is due (a person's pace: a uniform pause in ``--pace``), and returns the snapshot, a noisy one
(a random cell flipped for that snapshot alone, ``--flicker``) or none (lost, ``--skip``).  :func:`run`
drives it with an injected clock and sleep.  The command asks for the followed game first, waits for the
solver to follow it, then streams snapshots until the board is at a dead end.
"""

from __future__ import annotations

import argparse
import random
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from .boards import Board, load_board
from .cli import number_type
from .game.rules import Jump, after, legal_jumps

Player = Literal["best", "random", "greedy"]
FINAL_SNAPSHOTS = 3  # clean snapshots of the last board, so that the twin sees the end through any noise


@dataclass(frozen=True)
class SimConfig:
    player: Player = "greedy"
    pace: tuple[float, float] = (2.0, 6.0)  # seconds between moves
    rate: float = 2.0  # snapshots a second
    flicker: float = 0.0
    skip: float = 0.0
    seed: int | None = None


class BoardSim:
    """The true board, the player's next move time, and the camera's noise."""

    def __init__(self, board: Board, config: SimConfig, start: frozenset[int] | None = None,
                 hint: Callable[[], Jump | None] = lambda: None) -> None:
        self.board = board
        self.config = config
        self.rng = random.Random(config.seed)
        self.cells: frozenset[int] = start if start is not None else board.start
        self.played: list[Jump] = []
        self._hint = hint
        self._next_move: float | None = None
        self._final_left = FINAL_SNAPSHOTS

    @property
    def finished(self) -> bool:
        return self._final_left <= 0

    def choose(self) -> Jump | None:
        jumps = legal_jumps(self.board, self.cells)
        if not jumps:
            return None
        if self.config.player == "best":
            hint = self._hint()
            if hint is not None and hint in jumps:
                return hint
        if self.config.player == "random":
            return self.rng.choice(jumps)
        # greedy (and best without a usable hint): keep the most moves open next
        scored = [(len(legal_jumps(self.board, after(self.cells, j))), self.rng.random(), j) for j in jumps]
        return max(scored)[2]

    def step(self, now: float) -> list[int] | None:
        """One camera tick at ``now``: the snapshot sent, or None when it is lost."""
        lo, hi = self.config.pace
        if self._next_move is None:
            self._next_move = now + self.rng.uniform(lo, hi)
        elif now >= self._next_move:
            jump = self.choose()
            if jump is not None:
                self.cells = after(self.cells, jump)
                self.played.append(jump)
                self._next_move = now + self.rng.uniform(lo, hi)
        dead = not legal_jumps(self.board, self.cells)
        if self.rng.random() < self.config.skip:
            return None
        seen = set(self.cells)
        if self.rng.random() < self.config.flicker:
            seen ^= {self.rng.choice(self.board.cells)}
            if seen:
                return sorted(seen)
        if dead:
            self._final_left -= 1
        return sorted(seen) if seen else sorted(self.cells)


def run(sim: BoardSim, send: Callable[[int, list[int]], None], clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep, stop: Callable[[], bool] = lambda: False) -> int:
    """Tick the camera at its rate until the game is over (or ``stop``); the number of snapshots sent."""
    seq = 0
    period = 1.0 / sim.config.rate
    tick = clock()
    while not sim.finished and not stop():
        snapshot = sim.step(clock())
        if snapshot is not None:
            seq += 1
            send(seq, snapshot)
        tick += period
        sleep(max(0.0, tick - clock()))
    return seq


# ----------------------------------------------------------------------------------------- command line

def _range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split("-", 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not MIN-MAX seconds, e.g. 2-6") from None
    if not 0 <= lo <= hi:
        raise argparse.ArgumentTypeError(f"{text!r}: need 0 <= MIN <= MAX")
    return lo, hi


_probability = number_type(float, "a probability", lambda p: 0 <= p <= 1, "a probability is between 0 and 1")
_rate = number_type(float, "a rate in Hz", lambda hz: 0.2 <= hz <= 30, "the rate must be 0.2 to 30 Hz")


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from .runtime.serve import add_bus_args

    p = sub.add_parser("board-sim", help="play a real board like a person and publish camera snapshots")
    p.add_argument("game_id", metavar="GAME_ID", help="the followed game to ask for and play")
    add_bus_args(p, instance=False)
    p.add_argument("--player", choices=("best", "random", "greedy"), default="greedy",
                   help="how the person plays (best: the twin's hint)")
    p.add_argument("--pace", type=_range, default=(2.0, 6.0), help="seconds a move, MIN-MAX (default 2-6)")
    p.add_argument("--rate", type=_rate, default=2.0, help="camera snapshots a second (default 2)")
    p.add_argument("--flicker", type=_probability, default=0.0, help="chance a snapshot has one cell flipped")
    p.add_argument("--skip", type=_probability, default=0.0, help="chance a snapshot is lost")
    p.add_argument("--seed", type=int, default=None, help="the same seed plays the same game")
    p.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the solver to follow the game")
    p.set_defaults(handler=_main)


def _main(args: argparse.Namespace) -> int:
    from .cli import CliError
    from .contracts import BoardAnalysis, BoardObservation, GameRequest, GameStatus
    from .contracts import topics as t
    from .contracts.base import GAME_ID_PATTERN
    from .runtime.serve import bus_from_args

    if not re.fullmatch(GAME_ID_PATTERN, args.game_id):
        raise CliError(f"bad game id {args.game_id!r}: use 1 to 64 letters, digits, '-' or '_'")
    bus = bus_from_args("board", args, announce=False)
    following = threading.Event()
    hint: list[Jump | None] = [None]
    failed: list[str] = []

    def on_status(topic: str, status: GameStatus) -> None:
        if status.phase == "following":
            following.set()
        elif status.phase == "failed":
            failed.append(status.error or "failed")
            following.set()

    def on_analysis(topic: str, a: BoardAnalysis) -> None:
        hint[0] = None if a.hint is None else (a.hint.from_cell, a.hint.over_cell, a.hint.to_cell)

    bus.subscribe(t.game(args.game_id, "status"), on_status, GameStatus)
    bus.subscribe(t.game(args.game_id, "analysis"), on_analysis, BoardAnalysis)
    try:
        bus.start()
    except Exception as exc:
        raise CliError(f"cannot reach the broker at {args.broker}: {exc}", code=1) from None
    try:
        bus.publish(t.REQUESTS_GAME, GameRequest(game_id=args.game_id, follow=True))
        if not following.wait(args.wait):
            raise CliError(f"no solver followed game {args.game_id!r} within {args.wait:g} s", code=1)
        if failed:
            raise CliError(f"game {args.game_id!r} failed: {failed[0]}", code=1)
        sim = BoardSim(load_board(), SimConfig(args.player, args.pace, args.rate, args.flicker, args.skip,
                                               args.seed), hint=lambda: hint[0])
        topic = t.game(args.game_id, "observed")
        sent = run(sim, lambda seq, cells: bus.publish(topic, BoardObservation(
            game_id=args.game_id, seq=seq, cells=cells, source="board-sim")))
        print(f"game {args.game_id}: {len(sim.played)} moves, {len(sim.cells)} pegs left, {sent} snapshots; "
              f"final board {','.join(map(str, sorted(sim.cells)))}")
        return 0
    finally:
        bus.close()
