"""The retained scene: the skeleton and the board every pose and frame refers to."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .base import Cell, Message, Part, Vec3

JointName = Annotated[str, Field(max_length=64)]


class Joint(Part):
    """One joint: its parent (-1 for the root) and its rest offset from the parent, metres."""

    name: str = Field(max_length=64)
    parent: int = Field(ge=-1, le=127)
    offset: Vec3


class Skeleton(Part):
    """A joint hierarchy in parent-before-child order, rest pose facing +Z, +Y up."""

    name: str = Field(max_length=64)
    joints: list[Joint] = Field(min_length=1, max_length=128)
    hands: list[JointName] = Field(max_length=16, description="joint names of the hands: [right, left]")
    feet: list[JointName] = Field(max_length=16, description="joint names of the feet")
    foot_clearance: float = Field(default=0.0, ge=0.0, description="height of the foot joint over the sole")


class BoardCell(Part):
    """A hole: its index and its world position on the board's top surface."""

    cell: Cell
    x: float
    y: float
    z: float


class BoardGeometry(Part):
    """Board layout in world units; cells are the playable holes only."""

    name: str = Field(max_length=64)
    rows: int = Field(ge=1, le=49)
    cols: int = Field(ge=1, le=49)
    spacing: float = Field(gt=0, description="distance between neighbouring holes")
    top_y: float = Field(description="height of the board's top surface")
    hole_radius: float = Field(gt=0)
    peg_radius: float = Field(gt=0)
    peg_height: float = Field(gt=0)
    cells: list[BoardCell] = Field(max_length=49)
    start: list[Cell] = Field(max_length=49, description="occupied cells at the standard start")


class Scene(Message):
    """What a client needs before the first pose: skeleton, board, units (retained)."""

    type: Literal["pegtwin.scene"] = "pegtwin.scene"
    units: Literal["m"] = "m"
    up: Literal["+Y"] = "+Y"
    skeleton: Skeleton
    board: BoardGeometry
    rotation_layout: Literal["xyzw-float32-le"] = Field(
        default="xyzw-float32-le", description="how Pose.rotations packs one quaternion a joint"
    )
