"""Service presence (birth and last will) and rejected input."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .base import GameId, Message

ServiceName = Literal["solver", "planner", "animator", "renderer", "gateway"]


class ServiceStatus(Message):
    """Retained presence of one service instance; the broker publishes ``offline`` as its will."""

    type: Literal["pegtwin.service_status"] = "pegtwin.service_status"
    service: ServiceName
    instance: str = Field(max_length=128)
    state: Literal["online", "offline"]
    pid: int | None = Field(default=None, ge=0, le=2**32)
    host: str | None = Field(default=None, max_length=255)
    protocol: str | None = Field(default=None, max_length=16,
                                 description="MQTT protocol the instance speaks: 5 or 3.1.1")
    started: float | None = Field(default=None, description="unix time the instance started")
    package_version: str | None = Field(default=None, max_length=64)


class DeadLetter(Message):
    """An input a service rejected, with the reason; the original bytes travel with it."""

    type: Literal["pegtwin.dead_letter"] = "pegtwin.dead_letter"
    service: str = Field(max_length=32)
    instance: str = Field(max_length=128)
    topic: str = Field(max_length=65535, description="topic the rejected payload arrived on")
    reason: str = Field(max_length=4000)
    payload: bytes = Field(max_length=64 * 1024, description="the original payload, cut to its first 64 KiB")
    payload_size: int = Field(ge=0, le=2**32, description="size of the original payload in bytes")


class GameClaim(Message):
    """Retained record of which instance of a service handles a game (see bus.ownership)."""

    type: Literal["pegtwin.game_claim"] = "pegtwin.game_claim"
    game_id: GameId
    service: ServiceName
    instance: str = Field(max_length=128)
    since: float | None = Field(default=None, description="start time of the claiming process: a claim naming "
                                "this instance from an earlier start is a game to resume")
    progress: int | None = Field(default=None, ge=0, le=10**8,
                                 description="last output published for the game (planner: "
                                 "plan segment index; animator: pose frame); a restart resumes after it")
    realtime: bool | None = Field(default=None, description="the game's pacing, so a restart keeps it")
    fps: int | None = Field(default=None, ge=1, le=240, description="the game's frame rate, likewise")
