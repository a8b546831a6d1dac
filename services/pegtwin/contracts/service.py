"""Service presence (birth and last will) and rejected input."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .base import TYPE_DOC, Binary, GameId, Message, base64_schema

ServiceName = Literal["solver", "planner", "animator", "renderer", "gateway"]


class ServiceStatus(Message):
    """Retained presence of one service instance; the broker publishes ``offline`` as its will."""

    type: Literal["pegtwin.service_status"] = Field(default="pegtwin.service_status", description=TYPE_DOC)
    service: ServiceName = Field(description="which service this instance is")
    instance: str = Field(max_length=128, description="the instance name, unique among live instances; the MQTT "
                          "client id")
    state: Literal["online", "offline"] = Field(description="online: the birth, published on connect; offline: the "
                                                "last will, published by the broker when the instance is gone")
    pid: int | None = Field(default=None, ge=0, le=2**32, description="operating-system process id")
    host: str | None = Field(default=None, max_length=255, description="host name the instance runs on")
    protocol: str | None = Field(default=None, max_length=16,
                                 description="MQTT protocol the instance speaks: 5 or 3.1.1")
    started: float | None = Field(default=None, description="unix time the instance started")
    package_version: str | None = Field(default=None, max_length=64, description="pegtwin version of the instance")


class DeadLetter(Message):
    """An input a service rejected, with the reason; the original bytes travel with it."""

    type: Literal["pegtwin.dead_letter"] = Field(default="pegtwin.dead_letter", description=TYPE_DOC)
    service: str = Field(max_length=32, description="the service that rejected the input")
    instance: str = Field(max_length=128, description="the instance that rejected it")
    topic: str = Field(max_length=65535, description="topic the rejected payload arrived on")
    reason: str = Field(max_length=4000, description="why it was rejected, for a person (e.g. the failed field)")
    payload: Annotated[Binary, base64_schema(64 * 1024)] = Field(
        max_length=64 * 1024, description="the original payload bytes, cut to their first 64 KiB")
    payload_size: int = Field(ge=0, le=2**32, description="size of the original payload in bytes")


class GameClaim(Message):
    """Retained record of which instance of a service handles a game (see bus.ownership)."""

    type: Literal["pegtwin.game_claim"] = Field(default="pegtwin.game_claim", description=TYPE_DOC)
    game_id: GameId = Field(description="the claimed game; equals the id in the topic")
    service: ServiceName = Field(description="the service whose instance claims the game")
    instance: str = Field(max_length=128, description="the claiming instance")
    since: float | None = Field(default=None, description="start time of the claiming process: a claim naming "
                                "this instance from an earlier start is a game to resume")
    progress: int | None = Field(default=None, ge=0, le=10**8,
                                 description="last output published for the game (planner: "
                                 "plan segment index; animator: pose frame); a restart resumes after it")
    realtime: bool | None = Field(default=None, description="the game's pacing, so a restart keeps it")
    fps: int | None = Field(default=None, ge=1, le=240, description="the game's frame rate, likewise")
