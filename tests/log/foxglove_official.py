"""JSON Schemas of Foxglove's message types, made from Foxglove's published definitions.

Foxglove publishes its schemas (foxglove.FrameTransform, foxglove.Log, ...) in one source
from which it generates the protobuf, flatbuffer and JSON Schema forms. On PyPI only the
compiled forms are packaged: `foxglove-schemas-protobuf` carries every type's fields, their
types, nesting and enums as protobuf descriptors (`foxglove-sdk` carries only protobuf
schemas too). For JSON-encoded messages Foxglove's JSON Schemas map the definitions as
follows, and so does `json_schema` here:

- google.protobuf.Timestamp and Duration -> an object {"sec", "nsec"}: integers, nsec in
  [0, 1e9), sec >= 0 for a time;
- double and float -> number; the integer types -> integer within the type's range; bool ->
  boolean; string -> string; bytes -> string (base64); an enum -> one of its values;
- repeated -> array of the element's schema; a message -> object of its fields;
- every field is required (as in the published schemas: foxglove.Log requires timestamp,
  level, message, name, file and line).

Two checks are stricter than the published schemas: a time's sec and nsec are required,
and no other property is allowed (additionalProperties false), so a misspelt field fails
here instead of being silently ignored by Foxglove.
"""

from __future__ import annotations

import importlib
from typing import Any

from google.protobuf.descriptor import Descriptor, FieldDescriptor

_INT_RANGES = {
    FieldDescriptor.TYPE_INT32: (-(2**31), 2**31 - 1),
    FieldDescriptor.TYPE_SINT32: (-(2**31), 2**31 - 1),
    FieldDescriptor.TYPE_SFIXED32: (-(2**31), 2**31 - 1),
    FieldDescriptor.TYPE_INT64: (-(2**63), 2**63 - 1),
    FieldDescriptor.TYPE_SINT64: (-(2**63), 2**63 - 1),
    FieldDescriptor.TYPE_SFIXED64: (-(2**63), 2**63 - 1),
    FieldDescriptor.TYPE_UINT32: (0, 2**32 - 1),
    FieldDescriptor.TYPE_FIXED32: (0, 2**32 - 1),
    FieldDescriptor.TYPE_UINT64: (0, 2**64 - 1),
    FieldDescriptor.TYPE_FIXED64: (0, 2**64 - 1),
}
_TIME_TYPES = {"google.protobuf.Timestamp": 0, "google.protobuf.Duration": None}


def descriptor(schema_name: str) -> Descriptor:
    """The protobuf descriptor of a Foxglove type, e.g. "foxglove.Log"."""
    package, _, name = schema_name.partition(".")
    if package != "foxglove" or not name:
        raise KeyError(f"not a Foxglove schema name: {schema_name!r}")
    module = importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2")
    return getattr(module, name).DESCRIPTOR


def _time_schema(sec_minimum: int | None) -> dict[str, Any]:
    sec: dict[str, Any] = {"type": "integer"}
    if sec_minimum is not None:
        sec["minimum"] = sec_minimum
    return {
        "type": "object",
        "properties": {"sec": sec,
                       "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
        "required": ["sec", "nsec"],
        "additionalProperties": False,
    }


def _field_schema(field: FieldDescriptor) -> dict[str, Any]:
    t = field.type
    if t == FieldDescriptor.TYPE_MESSAGE:
        name = field.message_type.full_name
        item = _time_schema(_TIME_TYPES[name]) if name in _TIME_TYPES else \
            _message_schema(field.message_type)
    elif t == FieldDescriptor.TYPE_ENUM:
        item = {"enum": [v.number for v in field.enum_type.values]}
    elif t in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        item = {"type": "number"}
    elif t in _INT_RANGES:
        lo, hi = _INT_RANGES[t]
        item = {"type": "integer", "minimum": lo, "maximum": hi}
    elif t == FieldDescriptor.TYPE_BOOL:
        item = {"type": "boolean"}
    elif t in (FieldDescriptor.TYPE_STRING, FieldDescriptor.TYPE_BYTES):
        item = {"type": "string"}
    else:
        raise ValueError(f"{field.full_name}: protobuf type {t} has no Foxglove JSON form")
    return {"type": "array", "items": item} if field.is_repeated else item


def _message_schema(d: Descriptor) -> dict[str, Any]:
    return {
        "title": d.full_name,
        "type": "object",
        "properties": {f.name: _field_schema(f) for f in d.fields},
        "required": [f.name for f in d.fields],
        "additionalProperties": False,
    }


def json_schema(schema_name: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a JSON-encoded Foxglove message type."""
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            **_message_schema(descriptor(schema_name))}
