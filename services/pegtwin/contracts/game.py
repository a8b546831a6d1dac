"""Messages of a game's life: the request, each move, the whole solution, the status."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from .base import TYPE_DOC, Cell, GameId, Message, Part

Score = Annotated[int, Field(ge=1, le=49, description="pegs left at the end of a game")]
# A followed game has no fixed length: a resync can put pegs back, so moves keep counting past 31.
MAX_MOVE_SEQ = 1_000_000


class GameRequest(Message):
    """A client asks for a game: a target score from the standard start, a board to continue, or to follow one."""

    type: Literal["pegtwin.game_request"] = Field(default="pegtwin.game_request", description=TYPE_DOC)
    game_id: GameId | None = Field(default=None, description="client-chosen id; generated when absent")
    score: int | None = Field(default=None, ge=1, le=32, description="target number of pegs left")
    board: list[Cell] | None = Field(
        default=None, max_length=49, description="occupied cells of a mid-game board; best continuation"
    )
    realtime: bool = Field(default=True, description="pace poses at wall clock (false: as fast as possible)")
    fps: int = Field(default=60, ge=1, le=240, description="pose frames per second the animator streams")
    seed: int | None = Field(default=None, ge=0, le=2**63 - 1,
                             description="picks among equal games; the same seed gives the same game")
    follow: bool = Field(default=False, description="true: follow a board a person plays (observations on the "
                         "game's observed channel); no solving, 'score' must be absent and 'board' is the start "
                         "(the standard start when absent); the game's phase is following until it ends")

    @model_validator(mode="after")
    def _score_or_board(self) -> GameRequest:
        if self.follow and self.score is not None:
            raise ValueError("a followed game has no target 'score'; leave it out")
        if self.score is None and self.board is None and not self.follow:
            raise ValueError("give either 'score' or 'board', or 'follow': true")
        if self.board is not None and len(set(self.board)) != len(self.board):
            raise ValueError("'board' lists a cell twice")
        return self


class Move(Message):
    """One jump, published as soon as the solver knows it (QoS 1, in ``seq`` order)."""

    type: Literal["pegtwin.move"] = Field(default="pegtwin.move", description=TYPE_DOC)
    game_id: GameId = Field(description="the game this move belongs to; equals the id in the topic")
    seq: int = Field(ge=1, le=MAX_MOVE_SEQ, description="1-based move number; at most 48 in a solved game, "
                     "higher in a followed game (resyncs put pegs back and moves keep counting)")
    from_cell: Cell = Field(description="the peg that moves (the paper's move_index_1)")
    to_cell: Cell = Field(description="the hole it lands in (move_index_2)")
    over_cell: Cell = Field(description="the peg jumped over and removed (move_index_3)")
    pegs_left: int = Field(ge=1, le=48, description="pegs on the board after this move")
    total: int | None = Field(default=None, ge=0, le=48, description="moves in the whole game, when known")


class MoveStep(Part):
    """A move inside a solution: the same cells as :class:`Move`."""

    from_cell: Cell = Field(description="the peg that moves (the paper's move_index_1)")
    to_cell: Cell = Field(description="the hole it lands in (move_index_2)")
    over_cell: Cell = Field(description="the peg jumped over and removed (move_index_3)")


class Solution(Message):
    """The whole game (retained): what the paper's CSV file carried."""

    type: Literal["pegtwin.solution"] = Field(default="pegtwin.solution", description=TYPE_DOC)
    game_id: GameId = Field(description="the game; equals the id in the topic")
    start: list[Cell] = Field(max_length=49, description="occupied cells before the first move")
    moves: list[MoveStep] = Field(max_length=48, description="every move in play order; move i has seq i + 1")
    score: int = Field(ge=1, le=49, description="pegs left at the end")
    best: int | None = Field(default=None, ge=1, le=49,
                             description="best score reachable from the start board, when known")
    source: Literal["table", "search"] = Field(description="census lookup, or bounded search")


Phase = Literal["accepted", "solving", "streaming", "done", "failed", "following"]


class GameStatus(Message):
    """Where a game stands (retained); ``error`` says why when ``phase`` is failed."""

    type: Literal["pegtwin.game_status"] = Field(default="pegtwin.game_status", description=TYPE_DOC)
    game_id: GameId = Field(description="the game; equals the id in the topic")
    phase: Phase = Field(description="accepted: request taken; solving: searching; streaming: moves, plan and "
                         "poses flowing; following: a followed game is being observed (its moves come from the "
                         "observations); "
                         "done: the last pose is out, or the game ended; failed: see error. New phases may be added "
                         "within v1: treat an unknown phase as still running")
    service: str = Field(default="solver", max_length=32, description="which service set this phase")
    instance: str | None = Field(default=None, max_length=128,
                                 description="the instance of that service handling the game (scale-out)")
    error: str | None = Field(default=None, max_length=2000,
                              description="why the game failed, for a person; set only when phase is failed")
    score: int | None = Field(default=None, ge=1, le=49, description="pegs left at the end of the chosen game")
    moves_total: int | None = Field(default=None, ge=0, le=MAX_MOVE_SEQ,
                                    description="moves in the chosen game, once known (a followed game: moves "
                                    "played when it ended)")
    achievable: list[Score] | None = Field(default=None, max_length=48,
                                           description="scores that can be reached, on a score error")
