"""Skeleton poses at the stream's frame rate."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .base import GameId, Message, Quat, Vec3
from .plan import AnimState, BoardEvent

__all__ = ["BoardEvent", "Pose"]  # BoardEvent lives with PlanEvent; poses carry it too

MAX_FRAME = 10**8  # over 19 days of poses at 60 fps: no game is that long


class Pose(Message):
    """One frame of the avatar: state, parameters, root, local joint rotations, held peg, events."""

    type: Literal["pegtwin.pose"] = "pegtwin.pose"
    game_id: GameId
    frame: int = Field(ge=0, le=MAX_FRAME)
    t: float = Field(ge=0, description="seconds since the game's first frame")
    seq: int = Field(ge=0, le=48, description="move being played; 0 before the first")
    state: AnimState
    speed: float
    throw: bool
    dance: int = Field(ge=0, le=16)
    root_pos: Vec3
    root_rot: Quat = Field(description="root rotation quaternion x, y, z, w")
    rotations: bytes = Field(max_length=4 * 4 * 128, description="local joint rotations, see Scene.rotation_layout")
    held_peg: int | None = Field(default=None, ge=0, le=48)
    held_pos: Vec3 | None = None
    events: list[BoardEvent] = Field(default_factory=list, max_length=16)
    last: bool = False
