"""The envelope every pegtwin message shares.

Every payload on the bus is a msgpack map that carries ``type``, ``version``
and ``ts`` beside its own fields, so any subscriber can tell what it holds
without knowing the topic.  Subclasses pin ``type`` with a ``Literal`` and
keep ``version`` at 1 until a field changes incompatibly.
"""

from __future__ import annotations

import time
from typing import Annotated, ClassVar, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StringConstraints

GAME_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
GameId = Annotated[str, StringConstraints(pattern=GAME_ID_PATTERN)]
Cell = Annotated[int, Field(ge=0, le=48, description="cell index, row-major on the 7x7 grid")]


def _listed_tuple(value: object) -> object:
    # msgpack has one array type; the decoder validates strictly, so turn arrays into tuples here.
    return tuple(value) if isinstance(value, list) else value


Vec3 = Annotated[tuple[float, float, float], BeforeValidator(_listed_tuple)]
Quat = Annotated[tuple[float, float, float, float], BeforeValidator(_listed_tuple)]


def _now() -> float:
    return time.time()


class Part(BaseModel):
    """A structure nested inside a message: no envelope of its own."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)


class Message(BaseModel):
    """Base of every message: unknown fields are ignored so producers may add fields."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False, ser_json_bytes="base64")

    TYPE: ClassVar[str] = ""
    version: Literal[1] = 1
    ts: float = Field(default_factory=_now, description="sender's unix time in seconds")

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: object) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        field = cls.model_fields.get("type")
        if field is not None and isinstance(field.default, str):
            cls.TYPE = field.default

    @classmethod
    def content_type(cls) -> str:
        """MIME type set on MQTT v5 publishes, e.g. ``application/vnd.pegtwin.move.v1+msgpack``."""
        name = cls.TYPE.removeprefix("pegtwin.")
        return f"application/vnd.pegtwin.{name}.v1+msgpack"
