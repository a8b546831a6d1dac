"""The contract: checked-in schemas match the models, payloads validate independently, bad bytes say why."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import jsonschema
import msgpack
import pytest

from pegtwin.contracts import MODELS, DecodeError, GameRequest, Move, decode, encode
from pegtwin.contracts import topics as t
from pegtwin.contracts.examples import examples
from pegtwin.contracts.schema_gen import stale

SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"


def as_json_view(value: Any) -> Any:
    """msgpack-decoded payload as its JSON view (bytes as base64), the form the schemas describe."""
    if isinstance(value, bytes):
        return base64.b64encode(value).decode()
    if isinstance(value, dict):
        return {k: as_json_view(v) for k, v in value.items()}
    if isinstance(value, list):
        return [as_json_view(v) for v in value]
    return value


def validate_payload(payload: bytes) -> str:
    """Validate wire bytes against the checked-in JSON Schema of their type; returns the type."""
    data = msgpack.unpackb(payload, raw=False)
    schema = json.loads((SCHEMAS / f"{data['type']}.schema.json").read_text())
    jsonschema.Draft202012Validator(schema).validate(as_json_view(data))
    return str(data["type"])


def test_checked_in_schemas_are_fresh() -> None:
    assert stale(SCHEMAS) == [], "run: pegtwin schemas"


def test_every_model_has_an_example_that_round_trips_and_validates() -> None:
    samples = examples()
    assert set(samples) == set(MODELS)
    for name, msg in samples.items():
        wire = encode(msg)
        assert decode(wire) == msg
        assert validate_payload(wire) == name


def test_schema_rejects_what_pydantic_rejects() -> None:
    data = msgpack.unpackb(encode(examples()["pegtwin.move"]), raw=False)
    data["from_cell"] = 49
    schema = json.loads((SCHEMAS / "pegtwin.move.schema.json").read_text())
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(data, schema, cls=jsonschema.Draft202012Validator)
    with pytest.raises(DecodeError, match="from_cell"):
        decode(msgpack.packb(data))


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\xc1", "not msgpack"),
        (msgpack.packb([1, 2]), "not a msgpack map"),
        (msgpack.packb({"version": 1}), "missing or non-string 'type'"),
        (msgpack.packb({"type": "pegtwin.nope", "version": 1}), "unknown type"),
        (msgpack.packb({"type": "pegtwin.move", "version": 2}), "unsupported version 2"),
        (msgpack.packb({"type": "pegtwin.move", "version": 1, "game_id": "a/b"}), "invalid pegtwin.move"),
        (msgpack.packb({"type": "pegtwin.game_request", "version": 1, "score": float("nan")}), "invalid"),
    ],
)
def test_decode_errors_name_the_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(DecodeError, match=reason):
        decode(payload)


def test_accept_limits_types_per_topic() -> None:
    wire = encode(GameRequest(score=1))
    with pytest.raises(DecodeError, match="not accepted here"):
        decode(wire, Move)


def test_game_request_needs_score_or_board_and_distinct_cells() -> None:
    with pytest.raises(ValueError, match="either 'score' or 'board'"):
        GameRequest()
    with pytest.raises(ValueError, match="twice"):
        GameRequest(board=[1, 1])


def test_topics_refuse_wildcards_in_ids() -> None:
    for bad in ("a/b", "+", "#", "", "x" * 65):
        with pytest.raises(ValueError):
            t.game(bad, "moves")
    assert t.game_id_of(t.game("g-1", "pose")) == "g-1"
    assert t.channel_for(t.game("g-1", "pose")).qos == 0  # type: ignore[union-attr]
    assert t.channel_for(t.game("g-1", "moves")).qos == 1  # type: ignore[union-attr]


def test_content_type_names_type_and_version() -> None:
    assert Move.content_type() == "application/vnd.pegtwin.move.v1+msgpack"


def test_asyncapi_lists_every_channel_with_qos() -> None:
    import yaml

    doc = yaml.safe_load((SCHEMAS / "asyncapi.yaml").read_text())
    assert doc["asyncapi"] == "3.0.0"
    assert {c.name for c in t.CHANNELS} == set(doc["channels"])
    for ch in t.CHANNELS:
        binding = doc["operations"][f"{ch.name}Publish"]["bindings"]["mqtt"]
        assert (binding["qos"], binding["retain"]) == (ch.qos, ch.retain)
        ref = doc["components"]["messages"][ch.message.removeprefix("pegtwin.")]["payload"]["schema"]["$ref"]
        assert (SCHEMAS / ref).is_file()
