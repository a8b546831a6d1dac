"""The JSON projection for dashboards (Home Assistant, Node-RED, Grafana's MQTT source, MQTT Explorer).

These payloads are plain JSON objects (content type ``application/json``), not msgpack: dashboards cannot
decode msgpack. The gateway derives them from the msgpack channels. They carry no envelope, so a dashboard's
template reads ``value_json.pegs_left`` directly; their ``type`` travels as the MQTT 5 user property.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, RootModel

from .base import Cell


class JsonView(BaseModel):
    """Base of the dashboard payloads: JSON, extra keys allowed (producers may add keys within v1)."""

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)

    TYPE: ClassVar[str] = ""

    @classmethod
    def content_type(cls) -> str:
        return "application/json"


class LastMove(BaseModel):
    """The most recent move the avatar completed on the twin's board."""

    model_config = ConfigDict(extra="allow", frozen=True)

    seq: int = Field(ge=1, description="1-based move number")
    from_cell: Cell = Field(description="the peg that moved")
    over_cell: Cell = Field(description="the peg jumped over and removed")
    to_cell: Cell = Field(description="the hole it landed in")


class GameSummary(JsonView):
    """Where one game stands, at most two updates a second (retained)."""

    TYPE: ClassVar[str] = "pegtwin.json.game_summary"

    game_id: str = Field(description="the game")
    phase: str = Field(description="the game's status phase (GameStatus.phase: accepted, solving, streaming, "
                       "following, done, failed; more may be added), or requested / unknown before any status")
    pegs_left: int | None = Field(description="pegs on the twin's board now (after the moves the avatar has "
                                  "completed); null before the start board is known")
    moves_played: int = Field(ge=0, description="moves the avatar has completed on the twin's board")
    moves_total: int | None = Field(description="moves in the whole game, when known")
    target_score: int | None = Field(description="pegs left the game aims for: the request's score when the "
                                      "gateway saw the request, else the chosen game's score; null for a best "
                                      "continuation")
    best_score: int | None = Field(description="fewest pegs reachable from the game's start board, when known")
    animator_state: str | None = Field(description="Table I animator state of the latest pose (Idle, RunForward, "
                                       "MiningLoop, Dance), null before the first pose")
    last_move: LastMove | None = Field(description="the most recent completed move, null before the first")
    pose_rate_hz: float = Field(ge=0, description="poses of this game the gateway received over the last second, Hz")
    latency_ms: float | None = Field(description="age of the latest pose when the gateway received it (receipt "
                                     "time minus the pose's ts), milliseconds; null before the first pose")
    updated: float = Field(description="unix time of this summary, seconds")


class MoveView(JsonView):
    """One move of a game as the solver published it."""

    TYPE: ClassVar[str] = "pegtwin.json.move"

    game_id: str = Field(description="the game")
    seq: int = Field(ge=1, description="1-based move number")
    from_cell: Cell = Field(description="the peg that moves (the paper's move_index_1)")
    over_cell: Cell = Field(description="the peg jumped over and removed (move_index_3)")
    to_cell: Cell = Field(description="the hole it lands in (move_index_2)")
    pegs_left: int = Field(description="pegs on the board after this move")
    total: int | None = Field(description="moves in the whole game, when known")


class ServiceSummary(JsonView):
    """One service instance: presence and what it has done (retained)."""

    TYPE: ClassVar[str] = "pegtwin.json.service_summary"

    service: str = Field(description="solver, planner, animator, renderer or gateway")
    instance: str = Field(description="the instance name (changes at every restart)")
    state: Literal["online", "offline"] = Field(description="online while the instance is up")
    version: str | None = Field(description="pegtwin version of the instance")
    started: float | None = Field(description="unix time the instance started, seconds")
    uptime_s: float | None = Field(description="seconds since the instance started, at `updated`; null once offline")
    protocol: str | None = Field(description="MQTT protocol the instance speaks: 5 or 3.1.1")
    dead_letters: int = Field(ge=0, description="inputs this service rejected that the gateway has seen")
    updated: float = Field(description="unix time of this summary, seconds")


class Availability(RootModel[Annotated[Literal["online", "offline"], Field(description="online or offline")]]):
    """Plain text ``online`` or ``offline``: online while at least one instance of the service is (retained)."""

    TYPE: ClassVar[str] = "pegtwin.json.availability"

    @classmethod
    def content_type(cls) -> str:
        return "text/plain"


class DiscoveryConfig(JsonView):
    """A Home Assistant MQTT discovery config (retained); the keys follow Home Assistant's documented format."""

    TYPE: ClassVar[str] = "pegtwin.json.discovery"

    name: str = Field(description="entity name shown in Home Assistant")
    unique_id: str = Field(description="stable id of the entity: one per service or per game sensor, not per "
                           "instance, so restarts add no entities")
    state_topic: str = Field(description="topic the entity's state is read from")
    device: dict[str, object] = Field(description="the pegtwin device every entity groups under (identifiers, "
                                      "name, manufacturer, model, sw_version)")


JSON_MODELS: dict[str, type[JsonView] | type[Availability]] = {
    m.TYPE: m for m in (GameSummary, MoveView, ServiceSummary, Availability, DiscoveryConfig)
}


def json_examples() -> dict[str, BaseModel]:
    """One valid example of every dashboard payload (AsyncAPI examples, contract tests)."""
    ts = 1_760_000_000.0
    items: list[JsonView | Availability] = [
        GameSummary(game_id="g1", phase="streaming", pegs_left=25, moves_played=7, moves_total=31, target_score=1,
                    best_score=1, animator_state="RunForward",
                    last_move=LastMove(seq=7, from_cell=17, over_cell=10, to_cell=3), pose_rate_hz=60.0,
                    latency_ms=0.4, updated=ts),
        MoveView(game_id="g1", seq=1, from_cell=26, over_cell=25, to_cell=24, pegs_left=31, total=31),
        ServiceSummary(service="solver", instance="solver-1a2b", state="online", version="0.1.0", started=ts - 60,
                       uptime_s=60.0, protocol="5", dead_letters=0, updated=ts),
        Availability("online"),
        DiscoveryConfig(name="pegs left", unique_id="pegtwin_current_pegs_left", state_topic="pegtwin/v1/json/current",
                        device={"identifiers": ["pegtwin"], "name": "pegtwin"}),
    ]
    return {type(m).TYPE: m for m in items}
