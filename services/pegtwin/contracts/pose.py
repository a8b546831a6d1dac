"""Skeleton poses at the stream's frame rate."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .base import TYPE_DOC, Binary, Cell, GameId, Message, Quat, Vec3, base64_schema
from .game import MAX_MOVE_SEQ
from .plan import AnimState, BoardEvent

__all__ = ["BoardEvent", "BoardLog", "Pose"]  # BoardEvent lives with PlanEvent; poses carry it too

MAX_FRAME = 10**8  # over 19 days of poses at 60 fps: no game is that long
# Events since a start: three a move and a move a peg less, so a game has at most 3 * 48; a followed game starts
# again at each resync.  The bound leaves room for the odd extra release (a stop puts the held peg down).
MAX_LOGGED_EVENTS = 1024


class Pose(Message):
    """One frame of the avatar: state, parameters, root, local joint rotations, held peg, events."""

    type: Literal["pegtwin.pose"] = Field(default="pegtwin.pose", description=TYPE_DOC)
    game_id: GameId = Field(description="the game; equals the id in the topic")
    frame: int = Field(ge=0, le=MAX_FRAME, description="0-based frame number; frame k is at t = k / fps")
    t: float = Field(ge=0, description="seconds since the game's first frame")
    seq: int = Field(ge=0, le=MAX_MOVE_SEQ, description="move being played; 0 before the first (above 48 "
                     "only in a followed game)")
    state: AnimState = Field(description="Table I animator state playing at this frame")
    speed: float = Field(description="Table I Speed at this frame (see ParamKey.speed)")
    throw: bool = Field(description="Table I Throw at this frame (see ParamKey.throw)")
    dance: int = Field(ge=0, le=16, description="Table I Dance at this frame (see ParamKey.dance)")
    root_pos: Vec3 = Field(description="world position of the root joint (joint 0, the pelvis), metres, +Y up; "
                           "the root's rest offset is ignored")
    root_rot: Quat = Field(description="world rotation of the root frame, unit quaternion x, y, z, w; joint 0's "
                           "local rotation composes on top of it: world_rot[0] = root_rot * local[0]")
    rotations: Annotated[Binary, base64_schema(4 * 4 * 128)] = Field(
        max_length=4 * 4 * 128,
        description="local rotation of every joint in skeleton order, each relative to its parent: 16 bytes a joint, "
        "float32 little-endian x, y, z, w (Scene.rotation_layout). Joint i > 0 has world_rot[i] = "
        "world_rot[parent] * local[i] and world_pos[i] = world_pos[parent] + rotate(world_rot[parent], offset[i])")
    held_peg: int | None = Field(default=None, ge=0, le=48,
                                 description="the peg in the hand (named by its start cell), or null")
    held_pos: Vec3 | None = Field(default=None, description="world position of the held peg's base, metres: "
                                  "one peg height (Scene.board.peg_height) below the right hand; null when empty")
    events: list[BoardEvent] = Field(default_factory=list, max_length=16,
                                     description="board events that happen at this frame, in order")
    last: bool = Field(default=False, description="the game's final pose; no more follow")
    board: list[Cell] | None = Field(default=None, max_length=49,
                                     description="a new start at this frame (a followed game's resync), before its "
                                     "events: the occupied cells (0..48, row-major), each peg named again by its "
                                     "cell, nothing in hand; null in every other pose")


class BoardLog(Message):
    """Every board event the avatar has played so far, so a client that joins mid-game can rebuild the board.

    Retained; the animator sends it again after each pose that carries events or a new start, and at frame 0.
    To rebuild: start from ``board`` when it is set (a resync: pegs named by their cells), else from the game's
    start (``Solution.start``, the board's standard start when there is no solution), apply ``events`` in order,
    then follow the pose stream from frame ``frame + 1``; the peg in hand is the newest pose's ``held_peg``.
    """

    type: Literal["pegtwin.board_log"] = Field(default="pegtwin.board_log", description=TYPE_DOC)
    game_id: GameId = Field(description="the game; equals the id in the topic")
    frame: int = Field(ge=0, le=MAX_FRAME, description="the last pose frame whose events are in this log")
    t: float = Field(ge=0, description="that frame's time, seconds since the game's first frame")
    board: list[Cell] | None = Field(default=None, max_length=49,
                                     description="the last new start (a followed game's resync, Pose.board) that "
                                     "the events follow: the occupied cells, each peg named by its cell; null when "
                                     "the events follow the game's own start")
    events: list[BoardEvent] = Field(default_factory=list, max_length=MAX_LOGGED_EVENTS,
                                     description="every board event since that start, in the order played")
