"""Plan segments: motion primitives with their animator parameters, path and events."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .base import TYPE_DOC, Cell, GameId, Message, Part, Vec3
from .game import MAX_MOVE_SEQ

Primitive = Literal["idle", "run", "pick", "carry", "place", "dance"]
AnimState = Literal["Idle", "RunForward", "MiningLoop", "Dance"]


class ParamKey(Part):
    """Animator parameters (Table I) from time ``t`` on, seconds from the segment start."""

    t: float = Field(ge=0, description="seconds from the segment start at which these values take effect")
    speed: float = Field(ge=0, description="Table I Speed: root ground speed divided by the primitives' "
                         "speed_reference (3 m/s), so 1.0 is a full run; > 0.4 starts RunForward, < 0.2 ends it")
    throw: bool = Field(description="Table I Throw: true while the avatar picks or places a peg (MiningLoop)")
    dance: int = Field(ge=0, le=16, description="Table I Dance: 1 starts the closing dance; 0 otherwise")


class PathPoint(Part):
    """Root position on the board at time ``t`` (segment-relative), heading about +Y in radians.

    Heading 0 faces +Z and pi/2 faces +X; headings are continuous (unwrapped) through a game's plan, so
    interpolating two neighbouring points linearly turns the shortest way.
    """

    t: float = Field(ge=0, description="seconds from the segment start")
    x: float = Field(description="root position on the board plane, world metres along +X")
    z: float = Field(description="root position on the board plane, world metres along +Z")
    heading: float = Field(description="facing about +Y, radians: 0 faces +Z, pi/2 faces +X; unwrapped")


class BoardEvent(Part):
    """A board event: peg ``peg`` (named by its starting cell) grabbed, released or removed at ``cell``."""

    kind: Literal["grab", "release", "remove"] = Field(
        description="grab: the hand takes the peg from its hole; release: the hand puts it into cell; "
        "remove: the jumped peg leaves the board (thrown aside)")
    peg: Cell = Field(description="the peg, named by the cell it stood on at the game's start (or last resync)")
    cell: Cell = Field(description="the hole where it happens: grabbed from, released into, removed from")


class PlanEvent(BoardEvent):
    """A board event planned at time ``t``, seconds from the segment start."""

    t: float = Field(ge=0, description="seconds from the segment start")


class PlanSegment(Message):
    """One primitive of the plan, published as soon as its move is planned (QoS 1)."""

    type: Literal["pegtwin.plan_segment"] = Field(default="pegtwin.plan_segment", description=TYPE_DOC)
    game_id: GameId = Field(description="the game; equals the id in the topic")
    index: int = Field(ge=0, le=1_000_000, description="0-based position of the segment in the game's plan")
    seq: int = Field(ge=0, le=MAX_MOVE_SEQ, description="move this segment belongs to; 0 before the first "
                     "move (above 48 only in a followed game)")
    primitive: Primitive = Field(description="the motion primitive (data/primitives.json): idle, run to a peg, "
                                 "pick it, carry it, place it, dance at the end")
    state: AnimState = Field(description="animator state the primitive plays in")
    t0: float = Field(ge=0, description="start, seconds since the game's first frame")
    duration: float = Field(gt=0, description="seconds the segment lasts; the next starts at t0 + duration")
    params: list[ParamKey] = Field(min_length=1, max_length=4096,
                                   description="animator parameter keys in time order; each holds until the next")
    path: list[PathPoint] = Field(default_factory=list, max_length=4096,
                                  description="root path keys in time order, interpolated linearly; empty: the "
                                  "root stays where the previous segment left it")
    events: list[PlanEvent] = Field(default_factory=list, max_length=16,
                                    description="board events at their planned times, in time order")
    target: Vec3 | None = Field(
        default=None, description="hand target, world metres: the peg top, over its hole when picking or placing"
    )
    peg: int | None = Field(default=None, ge=0, le=48,
                            description="the peg acted on or run to (named by its start cell)")
    cell: int | None = Field(default=None, ge=0, le=48, description="the cell run to, picked from or placed into")
    held: int | None = Field(default=None, ge=0, le=48, description="the peg in hand when the segment starts")
    last: bool = Field(default=False, description="the game's final segment")
    board: list[Cell] | None = Field(default=None, max_length=49,
                                     description="a new start from this segment on (a followed game's resync): "
                                     "the occupied cells (0..48, row-major), each peg named again by its cell; "
                                     "null in every other segment")
    realtime: bool = Field(default=True, description="the request's pacing, copied so the animator need not see it")
    fps: int = Field(default=60, ge=1, le=240, description="the request's frame rate, copied likewise")
