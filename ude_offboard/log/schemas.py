"""JSON encodings and JSON Schemas of the MCAP log (DESIGN.md §6).

MAVLink messages are logged as JSON objects whose schema is generated from pymavlink's message
definitions (the message class carries field names, C types, array lengths and units):

- integer fields -> ``integer`` with the C type's range, ``char[N]`` -> ``string`` (pymavlink
  decodes it up to the first NUL), other arrays -> ``array`` of exactly N items,
- ``float``/``double`` -> ``number`` or ``null`` (see non-finite floats below),
- ``header`` -> ``{"msgid", "sysid", "compid", "seq"}`` of the frame. The header is nested
  because MAVLink messages have fields named ``seq`` (MISSION_ITEM, ...); no MAVLink message has
  a field named ``header``.

Non-finite floats: JSON has no NaN or infinity. Every non-finite float is written as ``null``
and its value is recorded in the top-level object ``"nonfinite"``, which maps the field's path
to ``"NaN"``, ``"Infinity"`` or ``"-Infinity"``. Paths join object keys with ``.`` and array
indices with ``[i]``: ``{"q": [1.0, null], "nonfinite": {"q[1]": "NaN"}}``. ``decode_json``
restores the floats. The raw topics keep every frame's exact bytes anyway, so a replay
rebuilds the exact frame from ``/mavlink/raw/*``, not from the JSON.

The controller state (``/ude/state``) is a caller-defined mapping; its schema is derived from
the first record (types only, no required keys, extra keys allowed).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

NONFINITE_KEY = "nonfinite"
HEADER_KEY = "header"

_INT_RANGES: dict[str, tuple[int, int]] = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}

_NONFINITE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "description": "non-finite floats written as null: field path -> NaN | Infinity | -Infinity",
    "additionalProperties": {"type": "string", "enum": ["NaN", "Infinity", "-Infinity"]},
}

_HEADER_SCHEMA: dict[str, Any] = {
    "type": "object",
    "description": "MAVLink frame header",
    "properties": {
        "msgid": {"type": "integer", "minimum": 0, "maximum": 2**24 - 1},
        "sysid": {"type": "integer", "minimum": 0, "maximum": 255},
        "compid": {"type": "integer", "minimum": 0, "maximum": 255},
        "seq": {"type": "integer", "minimum": 0, "maximum": 255},
    },
    "required": ["msgid", "sysid", "compid", "seq"],
}


def _scalar_schema(ctype: str) -> dict[str, Any]:
    if ctype in ("float", "double"):
        return {"type": ["number", "null"]}
    for name, (lo, hi) in _INT_RANGES.items():
        # pymavlink spells HEARTBEAT.mavlink_version "uint8_t_mavlink_version" in some versions
        if ctype == name or ctype.startswith(name + "_"):
            return {"type": "integer", "minimum": lo, "maximum": hi}
    if ctype == "char":
        return {"type": "string", "maxLength": 1}
    raise ValueError(f"MAVLink field type: expected a C scalar type, found {ctype!r}")


def mavlink_json_schema(msg_class: type) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of one MAVLink message type, from its pymavlink class."""
    properties: dict[str, Any] = {HEADER_KEY: _HEADER_SCHEMA}
    names: list[str] = list(msg_class.fieldnames)
    units: dict[str, str] = getattr(msg_class, "fieldunits_by_name", {}) or {}
    enums: dict[str, str] = getattr(msg_class, "fieldenums_by_name", {}) or {}
    # pymavlink lists fieldtypes in declaration order but array_lengths in wire order
    lengths = dict(zip(msg_class.ordered_fieldnames, msg_class.array_lengths, strict=True))
    for name, ctype in zip(names, msg_class.fieldtypes, strict=True):
        length = lengths[name]
        if length and ctype == "char":
            prop: dict[str, Any] = {"type": "string", "maxLength": length}
        elif length:
            prop = {
                "type": "array",
                "items": _scalar_schema(ctype),
                "minItems": length,
                "maxItems": length,
            }
        else:
            prop = _scalar_schema(ctype)
        notes = [f"{ctype}[{length}]" if length else ctype]
        if name in units:
            notes.append(f"unit {units[name]}")
        if name in enums:
            notes.append(f"enum {enums[name]}")
        prop["description"] = ", ".join(notes)
        properties[name] = prop
    properties[NONFINITE_KEY] = _NONFINITE_SCHEMA
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"mavlink.{msg_class.msgname}",
        "description": f"MAVLink {msg_class.msgname} (id {msg_class.id}), decoded by pymavlink",
        "type": "object",
        "properties": properties,
        "required": [HEADER_KEY, *names],
        "additionalProperties": False,
    }


def mavlink_to_json_obj(msg: Any) -> dict[str, Any]:
    """The JSON object of a decoded pymavlink message (floats may still be non-finite)."""
    header = msg.get_header()
    obj: dict[str, Any] = {
        HEADER_KEY: {
            "msgid": msg.get_msgId(),
            "sysid": header.srcSystem,
            "compid": header.srcComponent,
            "seq": header.seq,
        }
    }
    for name in msg.fieldnames:
        value = getattr(msg, name)
        if isinstance(value, bytes | bytearray):
            # char[N] that is not valid text: keep every byte, one char per byte
            value = value.decode("latin-1")
        obj[name] = value
    return obj


def _nonfinite_name(x: float) -> str:
    if math.isnan(x):
        return "NaN"
    return "Infinity" if x > 0 else "-Infinity"


def _sanitize(value: Any, path: str, found: dict[str, str]) -> Any:
    if isinstance(value, float):
        if math.isfinite(value):
            return value
        found[path] = _nonfinite_name(value)
        return None
    if isinstance(value, Mapping):
        return {k: _sanitize(v, f"{path}.{k}" if path else str(k), found) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_sanitize(v, f"{path}[{i}]", found) for i, v in enumerate(value)]
    return value


_DUMPS = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode


def encode_json(obj: Mapping[str, Any]) -> bytes:
    """Compact JSON bytes of ``obj``; non-finite floats become null + the "nonfinite" map."""
    try:
        return _DUMPS(obj).encode()
    except ValueError:
        pass
    found: dict[str, str] = {}
    clean = _sanitize(obj, "", found)
    clean[NONFINITE_KEY] = found
    return _DUMPS(clean).encode()


_NONFINITE_VALUES = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _parse_path(path: str) -> list[str | int]:
    parts: list[str | int] = []
    for dotted in path.split("."):
        name, _, rest = dotted.partition("[")
        if name:
            parts.append(name)
        if rest:
            for index in ("[" + rest).split("[")[1:]:
                parts.append(int(index.rstrip("]")))
    return parts


def restore_nonfinite(obj: dict[str, Any]) -> dict[str, Any]:
    """Put the non-finite floats listed in ``obj["nonfinite"]`` back in place (in place)."""
    found = obj.pop(NONFINITE_KEY, None)
    if not found:
        return obj
    for path, name in found.items():
        parts = _parse_path(path)
        target: Any = obj
        try:
            for part in parts[:-1]:
                target = target[part]
            target[parts[-1]] = _NONFINITE_VALUES[name]
        except (KeyError, IndexError, TypeError, ValueError):
            continue
    return obj


def decode_json(data: bytes) -> Any:
    """Decode a JSON message written by ``encode_json`` (non-finite floats restored)."""
    obj = json.loads(data)
    if isinstance(obj, dict) and NONFINITE_KEY in obj:
        restore_nonfinite(obj)
    return obj


def _value_schema(value: Any) -> dict[str, Any]:
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int | float):
        return {"type": ["number", "null"]}
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, Mapping):
        return {
            "type": "object",
            "properties": {str(k): _value_schema(v) for k, v in value.items()},
        }
    if isinstance(value, list | tuple):
        if value and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            return {"type": "array", "items": {"type": ["number", "null"]}}
        return {"type": "array"}
    return {}


def state_json_schema(first: Mapping[str, Any], title: str = "ude.State") -> dict[str, Any]:
    """JSON Schema of a state mapping, derived from its first record (types only)."""
    schema = _value_schema(first)
    schema["properties"][NONFINITE_KEY] = _NONFINITE_SCHEMA
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": "controller internals per control step (keys defined by the runner)",
        **schema,
    }


EVENT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "ude.Event",
    "description": "flight event: mode drop, failsafe, stage change, ...",
    "type": "object",
    "properties": {
        "kind": {"type": "string"},
        "text": {"type": "string"},
        NONFINITE_KEY: _NONFINITE_SCHEMA,
    },
    "required": ["kind", "text"],
}


def schema_bytes(schema: Mapping[str, Any]) -> bytes:
    """Schema data for an MCAP Schema record (encoding "jsonschema")."""
    return json.dumps(schema, sort_keys=True).encode()
