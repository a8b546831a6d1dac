"""Recovery after a restart: an instance that lost what it had received asks for it again."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .base import TYPE_DOC, GameId, Message
from .service import ServiceName


class PlanResend(Message):
    """A restarted downstream instance asks the planner for a game's plan again, from ``from_index`` on.

    The answer goes to the replay channel, never the live plan stream, so a segment is on the plan
    channel once however often it is resent.
    """

    type: Literal["pegtwin.plan_resend"] = Field(default="pegtwin.plan_resend", description=TYPE_DOC)
    game_id: GameId = Field(description="the game to resend; equals the id in the topic")
    service: ServiceName = Field(description="the asking service")
    instance: str = Field(max_length=128, description="the asking instance")
    from_index: int = Field(default=0, ge=0, le=1_000_000, description="first plan segment wanted")
    realtime: bool | None = Field(default=None, description="the game's pacing, for a planner that must re-plan")
    fps: int | None = Field(default=None, ge=1, le=240, description="the game's frame rate, likewise")
