"""Skeleton poses at the stream's frame rate."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .base import GameId, Message, Part, Quat, Vec3
from .plan import AnimState


class BoardEvent(Part):
    """Something that happened to the board at this frame."""

    kind: Literal["grab", "release", "remove"]
    peg: int = Field(ge=0)
    cell: int = Field(ge=0)


class Pose(Message):
    """One frame of the avatar: state, parameters, root, local joint rotations, held peg, events."""

    type: Literal["pegtwin.pose"] = "pegtwin.pose"
    game_id: GameId
    frame: int = Field(ge=0)
    t: float = Field(ge=0, description="seconds since the game's first frame")
    seq: int = Field(ge=0, description="move being played; 0 before the first")
    state: AnimState
    speed: float
    throw: bool
    dance: int
    root_pos: Vec3
    root_rot: Quat = Field(description="root rotation quaternion x, y, z, w")
    rotations: bytes = Field(max_length=4 * 4 * 128, description="local joint rotations, see Scene.rotation_layout")
    held_peg: int | None = None
    held_pos: Vec3 | None = None
    events: list[BoardEvent] = Field(default_factory=list, max_length=16)
    last: bool = False
