"""Hypothesis strategies for malformed payloads: what a hostile or broken client puts on an input topic.

Every payload drawn here must be rejected (dead-lettered) by a service that reads the topic: random
bytes, non-maps, wrong types, missing fields, huge arrays, NaN and infinities, unknown versions,
oversized ids and ids with ``/``, ``+`` or ``#``, and moves that break the rules of the game.
Each payload carries a unique marker so a test can pair it with its dead letter.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
from hypothesis import strategies as st

from pegtwin.contracts import MODELS
from pegtwin.contracts.examples import examples

I64 = st.integers(min_value=-(2**63), max_value=2**63 - 1)
BAD_IDS = st.one_of(
    st.text(min_size=65, max_size=300),
    st.sampled_from(["a/b", "+", "#", "x/+/#", "", "a b", "ü", "a\x00b"]),
)
WRONG_VALUES = st.one_of(
    st.just(float("nan")), st.just(math.inf), st.just(-math.inf),
    st.text(max_size=20), st.lists(I64, max_size=3), st.dictionaries(st.text(max_size=3), I64, max_size=2),
    st.integers(min_value=2**40, max_value=2**62), st.integers(min_value=-(2**63), max_value=-1), st.binary(max_size=8),
)


def _base(type_name: str) -> dict[str, Any]:
    data: dict[str, Any] = msgpack.unpackb(msgpack.packb(examples()[type_name].model_dump(mode="python")),
                                           raw=False)
    return data


def _required(type_name: str) -> list[str]:
    return [k for k, f in MODELS[type_name].model_fields.items() if f.is_required()] + ["type"]


@st.composite
def malformed(draw: st.DrawFn, type_name: str, marker: str) -> bytes:
    """One malformed payload aimed at a topic whose consumers expect ``type_name``."""
    kind = draw(st.sampled_from(["bytes", "nonmap", "missing", "wrong", "version", "nan", "huge", "id", "unknown"]))
    if kind == "bytes":
        return b"\xc1" + marker.encode() + draw(st.binary(max_size=200))  # 0xc1 is never valid msgpack
    if kind == "nonmap":
        return bytes(msgpack.packb([marker, draw(I64)]))
    data = _base(type_name)
    data["marker"] = marker  # unknown fields are ignored by design, so the marker never makes it invalid
    if kind == "missing":
        data.pop(draw(st.sampled_from(_required(type_name))), None)
    elif kind == "wrong":
        field = draw(st.sampled_from(sorted(k for k in data if k not in ("marker", "type", "version"))))
        value = draw(WRONG_VALUES)
        # Swapping in an equal value would leave the payload valid; change it for sure.
        data[field] = value if value != data[field] else {"not": data[field]}
        if field == "ts" and isinstance(value, int) and not isinstance(value, bool):
            data[field] = float("nan")  # an int timestamp is a fine float
    elif kind == "version":
        data["version"] = draw(st.one_of(st.integers(min_value=2, max_value=10**6), st.integers(min_value=-(2**63), max_value=0),
                                         st.text(max_size=5)))
    elif kind == "nan":
        floats = [k for k, v in data.items() if isinstance(v, float) and k != "ts"] or ["ts"]
        data[draw(st.sampled_from(floats))] = draw(st.sampled_from([float("nan"), math.inf, -math.inf]))
    elif kind == "huge":
        data[draw(st.sampled_from(sorted(k for k in data if k not in ("marker", "type", "version"))))] = (
            [0] * draw(st.integers(min_value=5_000, max_value=20_000)))
    elif kind == "id":
        if "game_id" in data:
            data["game_id"] = draw(BAD_IDS)
        else:
            data["type"] = draw(st.text(max_size=40).filter(lambda s: s not in MODELS))
    elif kind == "unknown":
        data["type"] = draw(st.sampled_from(["pegtwin.nope", "", "PEGTWIN.MOVE", "pegtwin.move "]))
    return bytes(msgpack.packb(data, use_bin_type=True))


def illegal_move(game_id: str, seq: int, marker: str) -> bytes:
    """A well-formed move that no legal game contains: from, over and to are not a jump line."""
    data = _base("pegtwin.move")
    data.update(game_id=game_id, seq=seq, from_cell=24, to_cell=24, over_cell=24, marker=marker)
    return bytes(msgpack.packb(data, use_bin_type=True))
