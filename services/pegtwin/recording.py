"""Recordings of a game's messages as MCAP files: the bytes as they were on the bus.

MCAP (the robotics log format) is chosen so existing tools (``mcap`` CLI,
Foxglove) can list and filter a recording.  Each topic is an MCAP channel with
message encoding ``msgpack`` (the exact wire payload) and a ``jsonschema``
schema named after the message type, generated from the same pydantic models.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from .contracts import DecodeError, unpack
from .contracts.registry import model_for

MESSAGE_ENCODING = "msgpack"


@dataclass(frozen=True)
class Record:
    topic: str
    t: float  # unix seconds the message was received
    payload: bytes


class RecordingWriter:
    """Append messages to an MCAP file; safe to call from one thread at a time."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fh: BinaryIO = open(self.path, "wb")  # noqa: SIM115
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="pegtwin")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.count = 0

    def _schema_id(self, type_name: str) -> int:
        sid = self._schemas.get(type_name)
        if sid is None:
            model = model_for(type_name)
            schema = json.dumps(model.model_json_schema()).encode() if model else b""
            sid = self._writer.register_schema(name=type_name, encoding="jsonschema" if model else "", data=schema)
            self._schemas[type_name] = sid
        return sid

    def write(self, topic: str, payload: bytes, t: float | None = None) -> None:
        cid = self._channels.get(topic)
        if cid is None:
            try:
                type_name = str(unpack(payload).get("type", "")) if payload else ""
            except DecodeError:
                type_name = ""
            cid = self._writer.register_channel(topic=topic, message_encoding=MESSAGE_ENCODING,
                                                schema_id=self._schema_id(type_name) if type_name else 0)
            self._channels[topic] = cid
        ns = int((time.time() if t is None else t) * 1e9)
        self._writer.add_message(channel_id=cid, log_time=ns, data=payload, publish_time=ns, sequence=self.count)
        self.count += 1

    def close(self) -> None:
        if not self._fh.closed:
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._fh.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class NotARecording(ValueError):
    """The path holds no readable MCAP recording (missing, or not MCAP)."""


def read_recording(path: str | Path) -> Iterator[Record]:
    """Every message of a recording in log-time order; raises :class:`NotARecording` for a file that is not MCAP."""
    p = Path(path)
    if not p.is_file():
        raise NotARecording(f"no recording at {p}")
    with open(p, "rb") as fh:
        try:
            reader = make_reader(fh)
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                yield Record(channel.topic, message.log_time / 1e9, bytes(message.data))
        except ValueError:
            raise
        except Exception as exc:  # mcap raises its own error types for a bad file
            raise NotARecording(f"{p} is not a readable MCAP recording: {exc}") from None
