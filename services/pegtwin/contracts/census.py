"""The solver's census of its board, published once built so no other service reads the solver's files."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, StringConstraints

from .base import TYPE_DOC, Message, Part

# Counts of move sequences outgrow msgpack's 64-bit integers on the English board, so they travel as digits.
BigCount = Annotated[str, StringConstraints(pattern=r"^[0-9]{1,60}$")]


class CensusLayer(Part):
    """Every position reachable from the start after ``moves`` moves."""

    moves: int = Field(ge=0, le=48, description="moves made from the start board")
    pegs: int = Field(ge=1, le=49, description="pegs on the board after those moves")
    positions: int = Field(ge=0, le=2**63 - 1, description="distinct positions (boards) reachable in that many moves")
    canonical: int = Field(ge=0, le=2**63 - 1,
                           description="the same positions counted once per orbit of the board's symmetries")
    sequences: BigCount = Field(description="distinct move sequences of that length from the start, "
                                            "as decimal digits (exact; may exceed 64 bits)")


class CensusDeadEnds(Part):
    """The positions with no legal move left that end with one score."""

    score: int = Field(ge=1, le=49, description="pegs left on the board at the dead end")
    positions: int = Field(ge=0, le=2**63 - 1, description="distinct dead-end positions with that score")
    canonical: int = Field(ge=0, le=2**63 - 1, description="the same counted once per symmetry orbit")
    games: BigCount = Field(description="move sequences from the start that end at one of these dead ends, "
                                        "as decimal digits (exact; may exceed 64 bits)")


class CensusPhase(Part):
    """Time one phase of the computation took."""

    name: str = Field(max_length=32, description="the phase, e.g. census (levels forward) or fold (scores back)")
    seconds: float = Field(ge=0, description="wall-clock seconds the phase took")


class BoardCensus(Message):
    """Retained: how many positions each level holds and how many games end with each score.

    The solver publishes it when its table is built or opened; the gateway serves it on ``GET /api/census``.
    """

    type: Literal["pegtwin.census"] = Field(default="pegtwin.census", description=TYPE_DOC)
    board: str = Field(max_length=64, description="name of the board the census is of, e.g. english")
    layers: list[CensusLayer] = Field(max_length=64, description="one entry per number of moves, from 0 up")
    dead_ends: list[CensusDeadEnds] = Field(max_length=64, description="one entry per achievable score, ascending")
    seconds: float = Field(ge=0, description="wall-clock seconds the whole computation took")
    phases: list[CensusPhase] = Field(default_factory=list, max_length=32,
                                      description="the phases of the computation in the order they ran")
