"""Shared code for the log tests: real MAVLink frames and a small JSON Schema checker."""

from __future__ import annotations

import math
import os
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ude_offboard.log import FlightLogWriter

T0_NS = 1_765_000_000_000_000_000  # a UNIX time in 2025, ns


def running(pid: int) -> bool:
    """The process exists and is not a zombie (a zombie is reaped by its parent soon)."""
    if not os.path.isdir("/proc/self"):  # no procfs: zombies count as running
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except FileNotFoundError:
        return False


class _Capture:
    """File-like sink for MAVLink.send(), so the sender's sequence numbers advance."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.frames.append(bytes(data))


class Sender:
    """A pymavlink endpoint whose send() returns (exact frame bytes, decoded message)."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.sink = _Capture()
        self.mav = mavlink.MAVLink(self.sink, srcSystem=sysid, srcComponent=compid)

    def send(self, msg: Any) -> tuple[bytes, Any]:
        self.mav.send(msg)
        return self.sink.frames[-1], msg


def vehicle_tick(vehicle: Sender, k: int) -> list[tuple[bytes, Any]]:
    """The telemetry of one 200 Hz tick, as sim_vehicle sends it (ATTITUDE_QUATERNION last)."""
    t_ms, t_us = 5 * k, 5000 * k
    s = math.sin(0.01 * k)
    m = vehicle.mav
    return [
        vehicle.send(
            m.highres_imu_encode(t_us, s, 0.0, -9.8, 0.0, 0.1, 0.0, 0, 0, 0, 1013.0, 0, 0, 20.0, 7)
        ),
        vehicle.send(m.local_position_ned_encode(t_ms, s, 0.5 * s, -1.0, 0.0, 0.0, 0.0)),
        vehicle.send(
            m.attitude_quaternion_encode(t_ms, 1.0, 0.0, 0.0, 0.0, 0.01, 0.0, s, [0.0] * 4)
        ),
    ]


def companion_setpoint(companion: Sender, k: int) -> tuple[bytes, Any]:
    # PX4 semantics: NaN body rates are "unset"; the log must keep them
    m = companion.mav
    return companion.send(
        m.set_attitude_target_encode(
            5 * k, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], math.nan, math.inf, -math.inf, 0.5
        )
    )


def write_flight(path: str, ticks: int, flush_interval_s: float = 0.5) -> None:
    """A synthetic 200 Hz flight log: 3 rx + 1 tx frames, state and 2 poses per tick."""
    vehicle, companion = Sender(1, 1), Sender(1, 191)
    with FlightLogWriter(
        path,
        {"run": {"argv": "ude-offboard demo"}},
        json_metadata={"config": {"controller": "ude", "gains": [1.0, 2.0]}},
        flush_interval_s=flush_interval_s,
        clock_ns=lambda: 0,  # flush on log time only: deterministic chunking
    ) as log:
        for k in range(ticks):
            t = T0_NS + k * 5_000_000
            for frame, msg in vehicle_tick(vehicle, k):
                log.write_frame("rx", t, frame, msg)
            log.write_state(t + 1000, {"k": k, "pos_err_ned_m": [0.0, 0.1, math.nan]})
            frame, msg = companion_setpoint(companion, k)
            log.write_frame("tx", t + 2000, frame, msg)
            log.write_pose(t, "actual", (0.0, 0.1, -1.0), (1.0, 0.0, 0.0, 0.0))
            log.write_pose(t, "reference", (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
            if k % 100 == 50:
                log.write_event(t, "stage", f"stage {k // 100}", stage=k // 100)


# -- a small JSON Schema checker (the subset the log's schemas use) ---------------------------
_KEYWORDS = {
    "$schema", "$comment", "title", "description", "type", "properties", "required",
    "additionalProperties", "items", "minItems", "maxItems", "minimum", "maximum",
    "maxLength", "enum",
}  # fmt: skip


_FOXGLOVE_TYPES = {"boolean", "string", "number", "integer", "object", "array"}


def check_schema(schema: Any, path: str = "#") -> None:
    """Raise AssertionError unless ``schema`` is a well-formed schema of the subset, and one
    Foxglove's JSON Schema parser accepts (mcap typescript/support parseJsonSchema.ts): one
    plain type per property, objects with properties, arrays with items of a scalar or object
    type."""
    assert isinstance(schema, dict), f"{path}: schema must be an object"
    unknown = set(schema) - _KEYWORDS
    assert not unknown, f"{path}: unknown keywords {unknown}"
    t = schema.get("type")
    assert isinstance(t, str) and t in _FOXGLOVE_TYPES, f"{path}: type {t!r} (Foxglove)"
    if t == "object":
        assert isinstance(schema.get("properties"), dict), f"{path}: object without properties"
        for name, sub in schema["properties"].items():
            check_schema(sub, f"{path}/properties/{name}")
    if t == "array":
        assert "items" in schema, f"{path}: array without items"
        check_schema(schema["items"], f"{path}/items")
        assert schema["items"]["type"] != "array", f"{path}: arrays of arrays (Foxglove)"
    if "required" in schema:
        assert isinstance(schema["required"], list)
        assert all(isinstance(r, str) for r in schema["required"])
        assert set(schema["required"]) <= set(schema.get("properties", {})), path
    if isinstance(schema.get("additionalProperties"), dict):
        check_schema(schema["additionalProperties"], f"{path}/additionalProperties")
    for key in ("minItems", "maxItems", "maxLength"):
        if key in schema:
            assert isinstance(schema[key], int) and schema[key] >= 0


def _is_type(value: Any, t: str) -> bool:
    if t == "null":
        return value is None
    if t == "boolean":
        return isinstance(value, bool)
    if t == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if t == "number":
        return isinstance(value, int | float) and not isinstance(value, bool)
    if t == "string":
        return isinstance(value, str)
    if t == "array":
        return isinstance(value, list)
    return isinstance(value, dict)


def validate(value: Any, schema: dict[str, Any], path: str = "$") -> None:
    """Raise AssertionError unless ``value`` conforms to ``schema`` (the subset above)."""
    if "type" in schema:
        types = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        assert any(_is_type(value, t) for t in types), f"{path}: {value!r} is not {types}"
    if "enum" in schema:
        assert value in schema["enum"], f"{path}: {value!r} not in {schema['enum']}"
    if isinstance(value, int | float) and not isinstance(value, bool):
        if "minimum" in schema:
            assert value >= schema["minimum"], f"{path}: {value} < {schema['minimum']}"
        if "maximum" in schema:
            assert value <= schema["maximum"], f"{path}: {value} > {schema['maximum']}"
    if isinstance(value, str) and "maxLength" in schema:
        assert len(value) <= schema["maxLength"], f"{path}: longer than {schema['maxLength']}"
    if isinstance(value, list):
        assert len(value) >= schema.get("minItems", 0), f"{path}: too few items"
        assert len(value) <= schema.get("maxItems", len(value)), f"{path}: too many items"
        if "items" in schema:
            for i, item in enumerate(value):
                validate(item, schema["items"], f"{path}[{i}]")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for name in schema.get("required", []):
            assert name in value, f"{path}: missing required {name!r}"
        extra = schema.get("additionalProperties", True)
        for name, item in value.items():
            if name in props:
                validate(item, props[name], f"{path}.{name}")
            elif extra is False:
                raise AssertionError(f"{path}: unexpected property {name!r}")
            elif isinstance(extra, dict):
                validate(item, extra, f"{path}.{name}")
