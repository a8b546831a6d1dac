"""Rendered frames and the renderer's per-frame statistics."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .base import GameId, Message
from .pose import MAX_FRAME


class Frame(Message):
    """A rendered JPEG of the game at pose ``frame``."""

    type: Literal["pegtwin.frame"] = "pegtwin.frame"
    game_id: GameId
    frame: int = Field(ge=0, le=MAX_FRAME)
    t: float = Field(ge=0)
    width: int = Field(gt=0, le=16384)
    height: int = Field(gt=0, le=16384)
    jpeg: bytes = Field(max_length=16 * 1024 * 1024)


class RenderStats(Message):
    """Per-frame profile, like the paper's Tables VI and VII."""

    type: Literal["pegtwin.render_stats"] = "pegtwin.render_stats"
    game_id: GameId
    frame: int = Field(ge=0, le=MAX_FRAME)
    cpu_ms: float = Field(ge=0)
    encode_ms: float = Field(ge=0)
    draw_calls: int = Field(ge=0, le=2**31)
    triangles: int = Field(ge=0, le=2**40)
    rss_mb: float = Field(ge=0)
    fps: float = Field(ge=0)
    dropped: int = Field(ge=0, le=2**40, description="poses skipped because a newer one had arrived")
    backend: str = Field(max_length=64)
