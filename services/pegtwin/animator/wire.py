"""Pose payloads encoded ahead of time, with the envelope's ``ts`` written in at the moment of sending.

Encoding a pose through pydantic costs tens of microseconds; a realtime tick
must not, and 100 games at 60 FPS are 6,000 poses a second.  So the service
packs each evaluated frame straight to msgpack as a map with the Pose model's
fields in the model's order (the field list is read from the model, so the
contract stays the one source of truth; a test holds these bytes equal to
``contracts.encode(pose)``), and ``ts``, a float64 right after its key, is
patched in place when the frame goes out.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import msgpack

from ..contracts import BoardEvent, Pose
from ..kinematics import pack_rotations
from .evaluator import Frames

_TS_KEY = b"\xa2ts\xcb"  # msgpack: the 2-character string "ts", then a float64 marker
_FIELDS = tuple(Pose.model_fields)
_EVENT_FIELDS = tuple(BoardEvent.model_fields)
_DEFAULTS: dict[str, Any] = {n: f.get_default(call_default_factory=True) for n, f in Pose.model_fields.items()
                             if n != "ts"}


@dataclass(slots=True)
class Outgoing:
    payload: bytearray
    ts_at: int
    frame: int
    last: bool

    def stamped(self, ts: float) -> bytes:
        struct.pack_into(">d", self.payload, self.ts_at, ts)
        return bytes(self.payload)


def _outgoing(payload: bytes, frame: int, last: bool) -> Outgoing:
    at = payload.find(_TS_KEY)  # the envelope's keys come before any binary field, so the first hit is ts
    if at < 0:
        raise ValueError("pose payload has no float64 ts")
    return Outgoing(bytearray(payload), at + len(_TS_KEY), frame, last)


def pack_frames(frames: Frames, game_id: str) -> list[Outgoing]:
    """Every frame of a batch as codec-identical payloads, without building Pose objects."""
    rp, rr, hp = frames.root_pos.tolist(), frames.root_rot.tolist(), frames.held_pos.tolist()
    out = []
    values = dict(_DEFAULTS, ts=0.0, game_id=game_id)
    for i in range(len(frames)):
        held = frames.held_peg[i]
        values.update(
            frame=frames.frame[i], t=frames.t[i], seq=frames.seq[i], state=frames.state[i],
            speed=frames.speed[i], throw=frames.throw[i], dance=frames.dance[i],
            root_pos=rp[i], root_rot=rr[i], rotations=pack_rotations(frames.local[i]),
            held_peg=held, held_pos=hp[i] if held is not None else None,
            events=[{k: getattr(e, k) for k in _EVENT_FIELDS} for e in frames.events[i]],
            last=frames.last[i], board=frames.board[i] if frames.board else None,
        )
        payload = msgpack.packb({k: values[k] for k in _FIELDS}, use_bin_type=True)
        out.append(_outgoing(payload, frames.frame[i], frames.last[i]))
    return out
