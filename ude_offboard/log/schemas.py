"""JSON encodings and JSON Schemas of the MCAP log (docs/design.md §6).

MAVLink messages are logged as JSON objects whose schema is generated from pymavlink's message
definitions (the message class carries field names, C types, array lengths and units):

- integer fields -> ``integer`` with the C type's range, ``char[N]`` -> ``string`` (pymavlink
  decodes it up to the first NUL), other arrays -> ``array`` of exactly N items,
- ``float``/``double`` -> ``number`` (not required: see non-finite floats below),
- ``header`` -> ``{"msgid", "sysid", "compid", "seq"}`` of the frame. The header is nested
  because MAVLink messages have fields named ``seq`` (MISSION_ITEM, ...); no MAVLink message has
  a field named ``header``.

Every schema uses one plain type per property, objects with ``properties`` and arrays with
typed ``items``: the subset Foxglove's JSON Schema parser accepts (it rejects ``"type": [...]``
and ``null``), so Foxglove can plot every field.

Non-finite floats: JSON has no NaN or infinity. A field whose value is, or is an array
containing, a non-finite float is left out of the object, and the top-level object
``"nonfinite"`` gives its value with each non-finite number written as the string ``"NaN"``,
``"Infinity"`` or ``"-Infinity"``. Keys of nested objects are joined with ``.``:
``{"q1": 1.0, "nonfinite": {"body_roll_rate": "NaN", "ctl.q": [1.0, "NaN", 0.0, 0.0]}}``.
Messages stay valid against their schemas (float fields are not required) and Foxglove shows
a gap. ``decode_json`` puts the floats back. The raw topics keep every frame's exact bytes
anyway, so a replay rebuilds the exact frame from ``/mavlink/raw/*``, not from the JSON.

The controller state (``/ude/state``) is a caller-defined mapping; its schema is derived from
the first record (types only, no required keys, extra keys allowed; keys whose first value
gives no Foxglove-usable type, such as None or a list of lists, are left undeclared).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import orjson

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
    "description": "fields left out because they hold non-finite floats: path -> value with "
    "NaN | Infinity | -Infinity as strings",
    "properties": {},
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


def _is_float_type(ctype: str) -> bool:
    return ctype in ("float", "double")


def _scalar_schema(ctype: str) -> dict[str, Any]:
    if _is_float_type(ctype):
        return {"type": "number"}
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
    required = [HEADER_KEY]
    units: dict[str, str] = getattr(msg_class, "fieldunits_by_name", {}) or {}
    enums: dict[str, str] = getattr(msg_class, "fieldenums_by_name", {}) or {}
    # pymavlink lists fieldtypes in declaration order but array_lengths in wire order
    lengths = dict(zip(msg_class.ordered_fieldnames, msg_class.array_lengths, strict=True))
    for name, ctype in zip(msg_class.fieldnames, msg_class.fieldtypes, strict=True):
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
        if _is_float_type(ctype):
            notes.append("absent when non-finite (see nonfinite)")
        else:
            required.append(name)
        prop["description"] = ", ".join(notes)
        properties[name] = prop
    properties[NONFINITE_KEY] = _NONFINITE_SCHEMA
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"mavlink.{msg_class.msgname}",
        "description": f"MAVLink {msg_class.msgname} (id {msg_class.id}), decoded by pymavlink",
        "type": "object",
        "properties": properties,
        "required": required,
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


# Types that hold no float: the walks below ask the exact type first, since most values are
# these, floats or sequences of numbers, and an isinstance() of an ABC (Mapping) costs several
# times a type's lookup.
_NO_FLOAT = frozenset((str, int, bool, type(None)))


def _has_nonfinite(value: Any) -> bool:
    cls = type(value)
    if cls is float:
        return not math.isfinite(value)
    if cls in _NO_FLOAT:
        return False
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, list | tuple):
        for v in value:
            if type(v) is float:
                if not math.isfinite(v):
                    return True
            elif _has_nonfinite(v):
                return True
        return False
    if isinstance(value, Mapping):
        for v in value.values():
            if _has_nonfinite(v):
                return True
    return False


def _marked(value: Any) -> Any:
    """The value with every non-finite float replaced by its name."""
    if isinstance(value, float) and not math.isfinite(value):
        return _nonfinite_name(value)
    if isinstance(value, list | tuple):
        return [_marked(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _marked(v) for k, v in value.items()}
    return value


def _sanitize(obj: Mapping[str, Any], prefix: str, found: dict[str, Any]) -> dict[str, Any]:
    """``obj`` without its members that hold a non-finite float, which go to ``found``
    (marked, by their dotted path)."""
    clean: dict[str, Any] = {}
    for key, value in obj.items():
        cls = type(value)
        if cls is float:
            if math.isfinite(value):
                clean[key] = value
            else:
                found[f"{prefix}{key}"] = _nonfinite_name(value)
        elif cls in _NO_FLOAT or isinstance(value, str):  # enum members too
            clean[key] = value
        elif cls is not tuple and cls is not list and (cls is dict or isinstance(value, Mapping)):
            clean[key] = _sanitize(value, f"{prefix}{key}.", found)
        elif _has_nonfinite(value):
            found[f"{prefix}{key}"] = _marked(value)
        else:
            clean[key] = value
    return clean


_DUMPS = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode
# orjson (a main dependency for this): the log's JSON records, ~100 numbers per control step
# at 200 Hz, were a fifth of a lockstep flight's time with the standard encoder; orjson
# writes the same compact JSON (shortest round-trip floats, insertion order) ~10x faster.
# It writes a non-finite float as null rather than failing, so a record whose text has a
# null is checked for one; what orjson refuses (ints beyond 64 bits, unusual types) goes
# through the standard encoder, which is the reference. Keys other than str take a second
# try, with the option orjson needs for them: it costs every record ~15 % of its encoding.
_ORJSON_OPTS = orjson.OPT_NON_STR_KEYS


def _dumps(obj: Mapping[str, Any]) -> bytes:
    try:
        return orjson.dumps(obj)
    except TypeError:  # orjson.JSONEncodeError
        pass
    try:
        return orjson.dumps(obj, option=_ORJSON_OPTS)
    except TypeError:
        return _DUMPS(obj).encode()


def encode_json(obj: Mapping[str, Any]) -> bytes:
    """Compact standard JSON of ``obj``; non-finite floats are moved to the "nonfinite" map."""
    data: bytes | None = None
    try:
        data = _dumps(obj)
        if b"null" not in data:
            return data
    except ValueError:  # the standard encoder (orjson refused a value) met a non-finite float
        pass
    found: dict[str, Any] = {}
    clean = _sanitize(obj, "", found)
    if data is not None and not found:
        return data  # its nulls are Nones
    clean[NONFINITE_KEY] = found
    return _dumps(clean)


_NONFINITE_VALUES = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _unmarked(value: Any) -> Any:
    if isinstance(value, str):
        return _NONFINITE_VALUES.get(value, value)
    if isinstance(value, list):
        return [_unmarked(v) for v in value]
    if isinstance(value, dict):
        return {k: _unmarked(v) for k, v in value.items()}
    return value


def restore_nonfinite(obj: dict[str, Any]) -> dict[str, Any]:
    """Put the fields listed in ``obj["nonfinite"]`` back, as floats (in place)."""
    found = obj.pop(NONFINITE_KEY, None)
    if not isinstance(found, dict):
        return obj
    for path, value in found.items():
        *parents, key = path.split(".")
        target: Any = obj
        for part in parents:
            target = target.setdefault(part, {}) if isinstance(target, dict) else None
        if isinstance(target, dict):
            target[key] = _unmarked(value)
    return obj


def decode_json(data: bytes) -> Any:
    """Decode a JSON message written by ``encode_json`` (non-finite floats restored)."""
    obj = json.loads(data)
    if isinstance(obj, dict) and NONFINITE_KEY in obj:
        restore_nonfinite(obj)
    return obj


def decode_json_fields(data: bytes, keys: Sequence[str]) -> dict[str, Any]:
    """The top-level ``keys`` of a JSON object written by ``encode_json`` (those it has),
    decoding only the members before the first nested object where that is exact, else the
    whole object.

    A state record holds ~100 numbers, half of them in the nested controller record, and the
    report needs ~20 of the top-level ones: JSON parsing is most of the cost of reading a log.
    The shortcut parses the text up to the last ``,`` before the first ``{`` after the
    object's own, closed with ``}``. When that ``{`` opens a nested object, the cut falls
    between two members and the text parsed is exactly the members before it. When the ``{``
    is inside a string, the cut falls inside that string too (a ``,`` outside the string
    would come before the string's opening quote), and what is parsed is an unterminated
    string: a JSON error, and the record goes through ``decode_json`` whole. A key found only
    in the top-level ``nonfinite`` map (its non-finite value was moved there) is put back as
    ``decode_json`` does. Anything else (a key after a nested object or absent, a moved value
    nested in a wanted key, a number orjson does not take) decodes the whole record.
    """
    found = None
    if data[:1] == b"{":
        try:
            found = _top_level_fields(data, keys)
        except (orjson.JSONDecodeError, StopIteration):
            found = None
    if found is not None:
        return found
    obj = decode_json(data)
    return {k: obj[k] for k in keys if k in obj} if isinstance(obj, dict) else {}


_NONFINITE_MARKER = f'"{NONFINITE_KEY}":'.encode()
_SCAN_VALUE = json.JSONDecoder().scan_once  # json's C scanner: (text, index) -> (value, end)


def _top_level_fields(data: bytes, keys: Sequence[str]) -> dict[str, Any] | None:
    nested = data.find(b"{", 1)
    if nested < 0:
        head = orjson.loads(data)
    else:
        cut = data.rfind(b",", 0, nested)
        if cut < 0:
            return None
        head = orjson.loads(data[:cut] + b"}")
    nonfinite: dict[str, Any] | None = None
    at = data.rfind(_NONFINITE_MARKER)
    if at >= 0:
        text = data.decode()
        at = text.rfind(_NONFINITE_MARKER.decode())
        value, end = _SCAN_VALUE(text, at + len(_NONFINITE_MARKER))
        if end != len(text) - 1 or not isinstance(value, dict):
            return None  # not the top-level map, the last member encode_json writes
        nonfinite = value
    out: dict[str, Any] = {}
    for key in keys:
        if key in head:
            out[key] = head[key]
        elif nonfinite is not None and key in nonfinite:
            out[key] = _unmarked(nonfinite[key])
        else:
            return None
        if nonfinite is not None and any(p.startswith(key + ".") for p in nonfinite):
            return None  # a nested value of the key was moved: decode the whole object
    return out


def _value_schema(value: Any) -> dict[str, Any] | None:
    """Schema of a value, or None when Foxglove's parser has no type for it."""
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int | float):
        return {"type": "number"}
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, Mapping):
        props = {}
        for k, v in value.items():
            sub = _value_schema(v)
            if sub is not None:
                props[str(k)] = sub
        return {"type": "object", "properties": props}
    if isinstance(value, list | tuple) and value:
        item = _value_schema(value[0])
        if item is None or item["type"] == "array":
            return None  # arrays of arrays have no Foxglove type
        if all(_value_schema(v) == item for v in value[1:]):
            return {"type": "array", "items": item}
    return None


def state_json_schema(first: Mapping[str, Any], title: str = "ude.State") -> dict[str, Any]:
    """JSON Schema of a state mapping, derived from its first record (types only)."""
    schema = _value_schema(first) or {"type": "object", "properties": {}}
    schema["properties"][NONFINITE_KEY] = _NONFINITE_SCHEMA
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": "controller internals per control step (keys defined by the runner); "
        "numbers are absent when non-finite (see nonfinite)",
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
