"""Hypothesis strategies for malformed payloads: what a hostile or broken client puts on an input topic.

Every payload drawn here must be rejected (dead-lettered) by a service that reads the topic: random
bytes, truncated or padded msgpack, non-maps, non-string keys, nesting too deep, maps too big, wrong
types, values out of their declared range, missing fields, huge arrays, NaN and infinities (at any
depth), unknown versions and types, oversized ids and ids with ``/``, ``+`` or ``#``, and moves that
no game on the board can contain. Each payload carries a unique marker so a test can pair it with
its dead letter.

"Wrong" is decided from each field's annotation, not by asking the decoder: a value is of a wrong
type when the annotation admits no value of its kind (an int where a string goes, a list where a
map goes), and out of range when it lies outside the bounds the field declares. So a payload that
the contract lets through is a contract (or service) bug, never a generator quirk.
"""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Callable
from functools import cache
from typing import Any

import annotated_types
import msgpack
from hypothesis import strategies as st
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from pegtwin.contracts import MODELS
from pegtwin.contracts.examples import examples

I64 = st.integers(min_value=-(2**63), max_value=2**63 - 1)
U64_MAX = 2**64 - 1
BAD_IDS = st.one_of(
    st.text(min_size=65, max_size=300),
    st.sampled_from(["a/b", "+", "#", "x/+/#", "", "a b", "ü", "a\x00b", "../g1", "g1\n", "$SYS"]),
)
ENVELOPE = ("type", "version", "ts")
DEEP_PLACEHOLDER = "\x00deep-placeholder\x00"

# Values of each kind, as msgpack can carry them; a field's annotation says which kinds it admits.
KIND_VALUES: dict[str, st.SearchStrategy[Any]] = {
    "int": I64,
    "float": st.floats(allow_nan=False, allow_infinity=False).filter(lambda f: f != int(f)),
    "str": st.text(max_size=20),
    "bytes": st.binary(max_size=8),
    "bool": st.booleans(),
    "none": st.none(),
    "list": st.lists(I64, max_size=3),
    "map": st.dictionaries(st.text(max_size=3), I64, max_size=2),
}


def _kinds(annotation: Any) -> set[str]:
    """The kinds of wire value an annotation admits (strict decoding: an int is a fine float)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _kinds(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return set().union(*(_kinds(a) for a in typing.get_args(annotation)))
    if origin is typing.Literal:
        return {"bool" if isinstance(v, bool) else "int" if isinstance(v, int) else "str"
                for v in typing.get_args(annotation)}
    if origin in (list, tuple) or annotation in (list, tuple):
        return {"list"}
    if annotation is type(None) or annotation is None:
        return {"none"}
    if annotation is bool:
        return {"bool"}
    if annotation is int:
        return {"int"}
    if annotation is float:
        return {"int", "float"}
    if annotation is str:
        return {"str"}
    if annotation is bytes:
        return {"bytes"}
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return {"map"}
    raise TypeError(f"no wire kind known for {annotation!r}")


def _bad_numbers(field: FieldInfo, integer: bool) -> list[st.SearchStrategy[Any]]:
    """Numbers below or above the bounds a field declares (none when it declares none)."""
    out: list[st.SearchStrategy[Any]] = []
    bound: Any
    for m in field.metadata:
        if isinstance(m, annotated_types.Ge | annotated_types.Gt):
            bound, strict = (m.ge, False) if isinstance(m, annotated_types.Ge) else (m.gt, True)
            if integer:
                out.append(st.integers(min_value=-(2**63), max_value=int(bound) - (0 if strict else 1)))
            else:
                out.append(st.floats(max_value=float(bound), exclude_max=not strict, allow_nan=False,  # type: ignore[arg-type]
                                     allow_infinity=False))
        elif isinstance(m, annotated_types.Le | annotated_types.Lt):
            bound, strict = (m.le, False) if isinstance(m, annotated_types.Le) else (m.lt, True)
            if integer:
                out.append(st.integers(min_value=int(bound) + (0 if strict else 1), max_value=U64_MAX))
            else:
                out.append(st.floats(min_value=float(bound), exclude_min=not strict, allow_nan=False,  # type: ignore[arg-type]
                                     allow_infinity=False))
    return out


@cache
def fields_of(type_name: str) -> dict[str, FieldInfo]:
    """The model's own fields: the envelope is mutated by the kinds that target it."""
    return {k: f for k, f in MODELS[type_name].model_fields.items() if k not in ENVELOPE}


@cache
def _base(type_name: str) -> dict[str, Any]:
    data: dict[str, Any] = msgpack.unpackb(msgpack.packb(examples()[type_name].model_dump(mode="python"),
                                                         use_bin_type=True), raw=False)
    return data


def _required(type_name: str) -> list[str]:
    return [k for k, f in fields_of(type_name).items() if f.is_required()] + ["type", "version"]


def _float_paths(value: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Where the floats are, at any depth (root position, quaternion parts, path points...)."""
    if isinstance(value, float):
        return [path]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _float_paths(v, (*path, k))]
    if isinstance(value, list):
        return [p for i, v in enumerate(value) for p in _float_paths(v, (*path, i))]
    return []


def _set(data: Any, path: tuple[Any, ...], value: Any) -> None:
    for key in path[:-1]:
        data = data[key]
    data[path[-1]] = value


def _out_of_range(draw: st.DrawFn, type_name: str) -> tuple[str, Any] | None:
    """A field and a number outside the bounds it declares (or a string outside its Literal)."""
    options: list[tuple[str, st.SearchStrategy[Any]]] = []
    for name, field in fields_of(type_name).items():
        kinds = _kinds(field.annotation)
        if "int" in kinds or "float" in kinds:
            options += [(name, bad) for bad in _bad_numbers(field, integer="float" not in kinds)]
        literal = _literal_strings(field.annotation)
        if literal:
            options.append((name, st.text(max_size=12).filter(_outside(literal))))
    if not options:
        return None
    name, values = draw(st.sampled_from(options))
    return name, draw(values)


def _outside(values: frozenset[str]) -> Callable[[str], bool]:
    return lambda s: s not in values


def _literal_strings(annotation: Any) -> frozenset[str]:
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return frozenset(v for v in typing.get_args(annotation) if isinstance(v, str))
    if origin in (typing.Union, types.UnionType, typing.Annotated):
        args = typing.get_args(annotation)
        return frozenset().union(*(_literal_strings(a) for a in (args[:1] if origin is typing.Annotated else args)))
    return frozenset()


KINDS = ("bytes", "truncated", "trailing", "nonmap", "intkey", "deep", "bigmap", "missing", "wrong", "range",
         "version", "nan", "huge", "id", "unknown")


@st.composite
def malformed(draw: st.DrawFn, type_name: str, marker: str, game_id: str | None = None) -> bytes:
    """One malformed payload aimed at a topic whose consumers expect ``type_name``.

    ``game_id`` (when the type has one) is the game the payload claims to belong to: pass the id in
    the topic, so only the payload's own faults can get it rejected.
    """
    kind = draw(st.sampled_from(KINDS))
    if kind == "bytes":
        return b"\xc1" + marker.encode() + draw(st.binary(max_size=200))  # 0xc1 is never valid msgpack
    if kind == "nonmap":
        return bytes(msgpack.packb([marker, draw(I64)]))
    data: dict[Any, Any] = {"marker": marker}  # first, so a cut payload still carries it
    data.update(_base(type_name))  # unknown fields are ignored by design: the marker never makes it invalid
    if game_id is not None and "game_id" in data:
        data["game_id"] = game_id
    own = sorted(fields_of(type_name))
    if kind in ("truncated", "trailing"):
        whole = bytes(msgpack.packb(data, use_bin_type=True))
        if kind == "trailing":
            return whole + draw(st.binary(min_size=1, max_size=16))
        return whole[:draw(st.integers(min_value=len(marker) + 24, max_value=len(whole) - 1))]
    if kind == "intkey":
        data[draw(st.integers(min_value=-5, max_value=5))] = 1
    elif kind == "deep":  # arrays in arrays, deeper than any decoder should follow (msgpack cannot pack it)
        data[draw(st.sampled_from(own))] = DEEP_PLACEHOLDER
        deep = b"\x91" * draw(st.integers(min_value=600, max_value=3000)) + b"\x00"
        return bytes(msgpack.packb(data, use_bin_type=True)).replace(msgpack.packb(DEEP_PLACEHOLDER), deep)
    elif kind == "bigmap":
        data.update({f"k{i}": 0 for i in range(draw(st.integers(min_value=10_001, max_value=12_000)))})
    elif kind == "missing":
        data.pop(draw(st.sampled_from(_required(type_name))))
    elif kind == "wrong":
        name = draw(st.sampled_from(own))
        allowed = _kinds(fields_of(type_name)[name].annotation)
        wrong = sorted(set(KIND_VALUES) - allowed)
        data[name] = draw(KIND_VALUES[draw(st.sampled_from(wrong))])
    elif kind == "range":
        picked = _out_of_range(draw, type_name)
        if picked is None:
            data["version"] = 0
        else:
            data[picked[0]] = picked[1]
    elif kind == "version":
        data["version"] = draw(st.one_of(st.integers(min_value=2, max_value=10**6),
                                         st.integers(min_value=-(2**63), max_value=0),
                                         st.text(max_size=5), st.just(1.5), st.none()))
    elif kind == "nan":
        paths = _float_paths({k: v for k, v in data.items() if k != "marker"})
        _set(data, draw(st.sampled_from(paths)), draw(st.sampled_from([math.nan, math.inf, -math.inf])))
    elif kind == "huge":
        data[draw(st.sampled_from(own))] = [0] * draw(st.integers(min_value=5_000, max_value=20_000))
    elif kind == "id":
        if "game_id" in data:
            data["game_id"] = draw(BAD_IDS)
        else:
            data["type"] = draw(st.text(max_size=40).filter(lambda s: s not in MODELS))
    elif kind == "unknown":
        data["type"] = draw(st.sampled_from(["pegtwin.nope", "", "PEGTWIN.MOVE", "pegtwin.move ", None, 7, b"x"]))
    return bytes(msgpack.packb(data, use_bin_type=True))


def _move(game_id: str, marker: str, **fields: int | None) -> bytes:
    data: dict[str, Any] = {"marker": marker}
    data.update(_base("pegtwin.move"))
    data.update(game_id=game_id, **fields)
    return bytes(msgpack.packb(data, use_bin_type=True))


def illegal_move(game_id: str, seq: int, marker: str) -> bytes:
    """A well-formed move that no legal game contains: from, over and to are not a jump line."""
    return _move(game_id, marker, seq=seq, from_cell=24, to_cell=24, over_cell=24)


@st.composite
def illegal_moves(draw: st.DrawFn, game_id: str, marker: str, jumps: frozenset[tuple[int, int, int]],
                  holes: int) -> bytes:
    """A move the contract accepts but no game on the board can hold, whatever came before it.

    ``jumps`` are the board's (from, over, to) lines and ``holes`` its number of holes. Such a move may
    be sent on a running game's topic: it must be rejected without taking the place of a good move.
    """
    seq = draw(st.integers(min_value=1, max_value=48))
    kind = draw(st.sampled_from(["line", "pegs", "total"]))
    if kind == "line":
        cells = st.integers(min_value=0, max_value=48)
        f, o, t = draw(st.tuples(cells, cells, cells).filter(lambda j: j not in jumps))
        return _move(game_id, marker, seq=seq, from_cell=f, over_cell=o, to_cell=t,
                     pegs_left=draw(st.integers(min_value=1, max_value=48)), total=None)
    f, o, t = draw(st.sampled_from(sorted(jumps)))
    if kind == "pegs":  # more pegs left than the board can hold after this many moves
        seq = min(seq, holes - 1)
        pegs = draw(st.integers(min_value=holes - seq + 1, max_value=48))
        return _move(game_id, marker, seq=seq, from_cell=f, over_cell=o, to_cell=t, pegs_left=pegs, total=None)
    total = draw(st.integers(min_value=0, max_value=47))  # a game that ends before this move
    seq = draw(st.integers(min_value=total + 1, max_value=48))
    return _move(game_id, marker, seq=seq, from_cell=f, over_cell=o, to_cell=t,
                 pegs_left=draw(st.integers(min_value=1, max_value=holes - seq)) if seq < holes else 1, total=total)
