"""The compatibility policy as code: what a v1 schema may change without a version bump.

``breaking_changes(old, new)`` compares two JSON Schemas of one message type (draft 2020-12, as
``schema_gen`` writes them) and lists every change that docs/contract.md's policy calls breaking:
a field removed, a field newly required, a type changed, a bound narrowed, an allowed value removed.
New optional fields, new enum values and wider bounds pass.
"""

from __future__ import annotations

from typing import Any

Schema = dict[str, Any]
_LOWER = ("minimum", "exclusiveMinimum", "minLength", "minItems")
_UPPER = ("maximum", "exclusiveMaximum", "maxLength", "maxItems")


def _resolve(node: Schema, root: Schema) -> Schema:
    ref = node.get("$ref")
    if isinstance(ref, str) and ref.startswith("#/$defs/"):
        target = root.get("$defs", {}).get(ref.removeprefix("#/$defs/"), {})
        return {**target, **{k: v for k, v in node.items() if k != "$ref"}}
    return node


def _variants(node: Schema, root: Schema) -> list[Schema]:
    """The alternatives of a node (anyOf members), each resolved; a plain node is its own one variant."""
    node = _resolve(node, root)
    if "anyOf" in node:
        return [_resolve(v, root) for v in node["anyOf"]]
    return [node]


def _values(node: Schema) -> set[Any] | None:
    """The finite set of values a node allows (enum or const), or None when it is open."""
    if "enum" in node:
        return {repr(v) for v in node["enum"]}
    if "const" in node:
        return {repr(node["const"])}
    return None


def _types(variants: list[Schema]) -> set[str]:
    out: set[str] = set()
    for v in variants:
        t = v.get("type")
        if isinstance(t, str):
            out.add(t)
        elif isinstance(t, list):
            out.update(str(x) for x in t)
        elif "properties" in v:
            out.add("object")
    return out


def _compare(old: Schema, new: Schema, old_root: Schema, new_root: Schema, where: str, out: list[str],
             depth: int = 0) -> None:
    if depth > 16:
        return
    ov, nv = _variants(old, old_root), _variants(new, new_root)
    lost = _types(ov) - _types(nv)
    if lost:
        out.append(f"{where}: type {sorted(lost)} no longer allowed")
    old_vals = set().union(*(v for v in map(_values, ov) if v is not None)) if all(map(_values, ov)) else None
    new_vals = set().union(*(v for v in map(_values, nv) if v is not None)) if all(map(_values, nv)) else None
    if old_vals is not None and new_vals is not None and old_vals - new_vals:
        out.append(f"{where}: values {sorted(old_vals - new_vals)} removed")
    for o in ov:
        n = next((x for x in nv if _types([x]) == _types([o])), None)
        if n is None:
            continue
        for key in _LOWER:
            if key in n and (key not in o or n[key] > o[key]):
                out.append(f"{where}: {key} raised from {o.get(key)} to {n[key]}")
        for key in _UPPER:
            if key in n and (key not in o or n[key] < o[key]):
                out.append(f"{where}: {key} lowered from {o.get(key)} to {n[key]}")
        if "items" in o and "items" in n:
            _compare(o["items"], n["items"], old_root, new_root, f"{where}[]", out, depth + 1)
        if "prefixItems" in o and "prefixItems" in n:
            for i, (a, b) in enumerate(zip(o["prefixItems"], n["prefixItems"], strict=False)):
                _compare(a, b, old_root, new_root, f"{where}[{i}]", out, depth + 1)
        if "properties" in o:
            _compare_object(o, n, old_root, new_root, where, out, depth + 1)


def _compare_object(old: Schema, new: Schema, old_root: Schema, new_root: Schema, where: str, out: list[str],
                    depth: int) -> None:
    old_props: dict[str, Schema] = old.get("properties", {})
    new_props: dict[str, Schema] = new.get("properties", {})
    for name, schema in old_props.items():
        if name not in new_props:
            out.append(f"{where}.{name}: field removed")
        else:
            _compare(schema, new_props[name], old_root, new_root, f"{where}.{name}", out, depth)
    newly_required = set(new.get("required", [])) - set(old.get("required", []))
    for name in sorted(newly_required):
        out.append(f"{where}.{name}: field is now required")


def breaking_changes(old: Schema, new: Schema) -> list[str]:
    """Every change from ``old`` to ``new`` that the compatibility policy forbids within a major version."""
    out: list[str] = []
    name = str(old.get("title", "message"))
    _compare_object(old, new, old, new, name, out, 0)
    return out
