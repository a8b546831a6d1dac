"""Plan segments: motion primitives with their animator parameters, path and events."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .base import Cell, GameId, Message, Part, Vec3

Primitive = Literal["idle", "run", "pick", "carry", "place", "dance"]
AnimState = Literal["Idle", "RunForward", "MiningLoop", "Dance"]


class ParamKey(Part):
    """Animator parameters (Table I) from time ``t`` on, seconds from the segment start."""

    t: float = Field(ge=0)
    speed: float = Field(ge=0)
    throw: bool
    dance: int = Field(ge=0, le=16)


class PathPoint(Part):
    """Root position on the board at time ``t`` (segment-relative), heading about +Y in radians.

    Heading 0 faces +Z and pi/2 faces +X; headings are continuous (unwrapped) through a game's plan, so
    interpolating two neighbouring points linearly turns the shortest way.
    """

    t: float = Field(ge=0)
    x: float
    z: float
    heading: float


class BoardEvent(Part):
    """A board event: peg ``peg`` (named by its starting cell) grabbed, released or removed at ``cell``."""

    kind: Literal["grab", "release", "remove"]
    peg: Cell
    cell: Cell


class PlanEvent(BoardEvent):
    """A board event planned at time ``t``, seconds from the segment start."""

    t: float = Field(ge=0)


class PlanSegment(Message):
    """One primitive of the plan, published as soon as its move is planned (QoS 1)."""

    type: Literal["pegtwin.plan_segment"] = "pegtwin.plan_segment"
    game_id: GameId
    index: int = Field(ge=0, le=1_000_000, description="0-based position of the segment in the game's plan")
    seq: int = Field(ge=0, le=48, description="move this segment belongs to; 0 before the first move")
    primitive: Primitive
    state: AnimState = Field(description="animator state the primitive plays in")
    t0: float = Field(ge=0, description="start, seconds since the game's first frame")
    duration: float = Field(gt=0)
    params: list[ParamKey] = Field(min_length=1, max_length=4096)
    path: list[PathPoint] = Field(default_factory=list, max_length=4096)
    events: list[PlanEvent] = Field(default_factory=list, max_length=16)
    target: Vec3 | None = Field(
        default=None, description="hand target, world metres: the peg top, over its hole when picking or placing"
    )
    peg: int | None = Field(default=None, ge=0, le=48,
                            description="the peg acted on or run to (named by its start cell)")
    cell: int | None = Field(default=None, ge=0, le=48, description="the cell run to, picked from or placed into")
    held: int | None = Field(default=None, ge=0, le=48, description="the peg in hand when the segment starts")
    last: bool = Field(default=False, description="the game's final segment")
    realtime: bool = Field(default=True, description="the request's pacing, copied so the animator need not see it")
    fps: int = Field(default=60, ge=1, le=240, description="the request's frame rate, copied likewise")
