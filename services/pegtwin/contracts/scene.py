"""The retained scene: the skeleton and the board every pose and frame refers to."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .base import TYPE_DOC, Cell, Message, Part, Vec3

JointName = Annotated[str, Field(max_length=64)]


class Joint(Part):
    """One joint: its parent (-1 for the root) and its rest offset from the parent, metres."""

    name: str = Field(max_length=64, description="joint name, unique in the skeleton (e.g. hand_r)")
    parent: int = Field(ge=-1, le=127, description="index of the parent joint in Skeleton.joints; -1 for the root "
                        "(joint 0); always smaller than this joint's index")
    offset: Vec3 = Field(description="rest translation from the parent joint, metres, in the parent's frame; "
                         "ignored for the root")


class Skeleton(Part):
    """A joint hierarchy in parent-before-child order, rest pose facing +Z, +Y up."""

    name: str = Field(max_length=64, description="skeleton name")
    joints: list[Joint] = Field(min_length=1, max_length=128,
                                description="every joint, parents before children; Pose.rotations follows this order")
    hands: list[JointName] = Field(max_length=16, description="joint names of the hands: [right, left]")
    feet: list[JointName] = Field(max_length=16, description="joint names of the feet")
    foot_clearance: float = Field(default=0.0, ge=0.0, description="height of the foot joint over the sole")


class BoardCell(Part):
    """A hole: its index and its world position on the board's top surface."""

    cell: Cell = Field(description="the hole's cell index, row-major on the 7x7 grid (centre 24)")
    x: float = Field(description="world metres along +X of the hole's centre on the top surface")
    y: float = Field(description="world metres along +Y (up) of the top surface at the hole")
    z: float = Field(description="world metres along +Z of the hole's centre")


class BoardGeometry(Part):
    """Board layout in world units; cells are the playable holes only."""

    name: str = Field(max_length=64, description="board layout name (data/boards/<name>.json)")
    rows: int = Field(ge=1, le=49, description="rows of the grid; cell = row * cols + col")
    cols: int = Field(ge=1, le=49, description="columns of the grid")
    spacing: float = Field(gt=0, description="distance between neighbouring holes, metres")
    top_y: float = Field(description="world height (+Y) of the board's top surface, metres")
    hole_radius: float = Field(gt=0, description="radius of a hole, metres")
    peg_radius: float = Field(gt=0, description="radius of a peg, metres")
    peg_height: float = Field(gt=0, description="height of a peg above its base, metres")
    cells: list[BoardCell] = Field(max_length=49, description="every playable hole with its world position")
    start: list[Cell] = Field(max_length=49, description="occupied cells at the standard start")


class Scene(Message):
    """What a client needs before the first pose: skeleton, board, units (retained)."""

    type: Literal["pegtwin.scene"] = Field(default="pegtwin.scene", description=TYPE_DOC)
    units: Literal["m"] = Field(default="m", description="length unit of every position and offset: metres")
    up: Literal["+Y"] = Field(default="+Y", description="the world's up axis; the board lies in the X-Z plane")
    skeleton: Skeleton = Field(description="the avatar's joint hierarchy that every Pose refers to")
    board: BoardGeometry = Field(description="the board every Pose, PlanSegment and Frame refers to")
    rotation_layout: Literal["xyzw-float32-le"] = Field(
        default="xyzw-float32-le",
        description="how Pose.rotations packs one quaternion a joint: x, y, z, w as little-endian float32, 16 bytes",
    )
