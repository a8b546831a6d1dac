"""The envelope every pegtwin message shares.

Every payload on the bus is a msgpack map that carries ``type``, ``version``
and ``ts`` beside its own fields, so any subscriber can tell what it holds
without knowing the topic.  Subclasses pin ``type`` with a ``Literal`` and
keep ``version`` at 1 until a field changes incompatibly.
"""

from __future__ import annotations

import base64
import binascii
import time
from typing import Annotated, ClassVar, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PlainSerializer,
    StringConstraints,
    ValidationInfo,
    WithJsonSchema,
)

GAME_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
GameId = Annotated[str, StringConstraints(pattern=GAME_ID_PATTERN)]
Cell = Annotated[int, Field(ge=0, le=48, description="cell index, row-major on the 7x7 grid")]
TYPE_DOC = "message type: names the schema of this payload; fixed for each message"


def _listed_tuple(value: object) -> object:
    # msgpack has one array type; the decoder validates strictly, so turn arrays into tuples here.
    return tuple(value) if isinstance(value, list) else value


Vec3 = Annotated[tuple[float, float, float], BeforeValidator(_listed_tuple)]
Quat = Annotated[tuple[float, float, float, float], BeforeValidator(_listed_tuple)]


def _from_base64(value: object, info: ValidationInfo) -> object:
    # The JSON view carries bytes as standard base64 (RFC 4648 section 4); the wire carries msgpack bin, so a
    # string there (validated in python mode) is refused as the wrong type, never read as base64.
    if info.mode == "json" and isinstance(value, str):
        try:
            return base64.b64decode(value, validate=True)
        except binascii.Error as exc:
            raise ValueError(f"not standard base64: {exc}") from None
    return value


def _to_base64(value: bytes) -> str:
    return base64.b64encode(value).decode("ascii")


# Raw bytes: msgpack bin on the wire; in any JSON view (schemas, `pegtwin watch`, examples) standard base64 with
# padding, the alphabet Foxglove and most JSON tools expect (not base64url).  Each field adds base64_schema(n).
Binary = Annotated[bytes, BeforeValidator(_from_base64), PlainSerializer(_to_base64, return_type=str, when_used="json")]


def base64_schema(max_bytes: int) -> WithJsonSchema:
    """The JSON view of a Binary field of at most ``max_bytes``: a base64 string of at most that many bytes."""
    return WithJsonSchema({"type": "string", "contentEncoding": "base64", "maxLength": 4 * -(-max_bytes // 3)},
                          mode="validation")


def _now() -> float:
    return time.time()


class Part(BaseModel):
    """A structure nested inside a message: no envelope of its own."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)


class Message(BaseModel):
    """Base of every message: unknown fields are ignored so producers may add fields."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)

    TYPE: ClassVar[str] = ""
    version: Literal[1] = Field(default=1, description="contract major version; bumped only by a breaking change "
                                "(see docs/contract.md, compatibility policy)")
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
