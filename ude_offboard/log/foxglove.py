"""Foxglove messages (JSON encoding) so Foxglove's 3D, Plot and Log panels show the flight.

The project works in NED with body FRD attitude (docs/design.md §1); Foxglove's 3D panel, like
ROS, expects an ENU world. Poses are therefore logged unconverted as ``foxglove.PoseInFrame`` in
frame ``"ned"`` (position NED in m, orientation = the body FRD -> NED quaternion, paper eq 1-4
convention), and a ``foxglove.FrameTransform`` on ``/tf`` places frame ``"ned"`` in the ENU
world frame ``"world"``. ``ned_in_enu_xyzw`` is the one place where NED becomes ENU. The same
pose is also the transform ``ned -> base_link`` (the body) or ``ned -> reference`` (the
reference pose (xi_r, q_m)), so a 3D panel can follow the vehicle.

The planned path is a ``foxglove.PosesInFrame`` in ``"ned"``; events are ``foxglove.Log``
messages (levels ``LogLevel``) for the Log panel.

Foxglove quaternions are ordered x, y, z, w; the project's are w, x, y, z (scalar first).
Timestamps are the message's log time (UNIX ns), the same clock for poses and transforms, so
Foxglove finds the transform at every pose time. The schemas are Foxglove's own (field names,
types, required fields; checked against Foxglove's published definitions in
tests/log/test_foxglove_schemas.py).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from typing import Any

WORLD_FRAME = "world"  # ENU: x east, y north, z up
NED_FRAME = "ned"  # x north, y east, z down
BODY_FRAME = "base_link"  # the vehicle's body, FRD (the ROS name Foxglove users expect)
REFERENCE_FRAME = "reference"  # the reference pose: position xi_r, attitude q_m (eq 14)


class LogLevel(enum.IntEnum):
    """foxglove.Log levels (the JSON encoding carries the number)."""

    UNKNOWN = 0
    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5

_TIME_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_VECTOR3_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Vector3",
    "type": "object",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
    "required": ["x", "y", "z"],
}
_QUATERNION_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Quaternion",
    "type": "object",
    "properties": {
        "x": {"type": "number"},
        "y": {"type": "number"},
        "z": {"type": "number"},
        "w": {"type": "number"},
    },
    "required": ["x", "y", "z", "w"],
}

_POSE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Pose",
    "type": "object",
    "properties": {"position": _VECTOR3_SCHEMA, "orientation": _QUATERNION_SCHEMA},
    "required": ["position", "orientation"],
}

POSE_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "pose": _POSE_SCHEMA,
    },
    "required": ["timestamp", "frame_id", "pose"],
}

POSES_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PosesInFrame",
    "description": "An array of timestamped poses for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "poses": {"type": "array", "items": _POSE_SCHEMA},
    },
    "required": ["timestamp", "frame_id", "poses"],
}

LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "level": {
            "type": "integer",
            "minimum": 0,
            "maximum": 5,
            "description": "foxglove.LogLevel: "
            + ", ".join(f"{lv.value} {lv.name}" for lv in LogLevel),
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

FRAME_TRANSFORM_SCHEMA: dict[str, Any] = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VECTOR3_SCHEMA,
        "rotation": _QUATERNION_SCHEMA,
    },
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
}


def ned_in_enu_xyzw() -> tuple[float, float, float, float]:
    """Orientation of the NED frame in the ENU frame, Foxglove order (x, y, z, w).

    It is the rotation R with R @ v_ned = v_enu: (n, e, d) -> (e, n, -d), a half turn about
    the axis (1, 1, 0)/sqrt(2). The only NED -> ENU conversion in the project's logging.
    """
    s = math.sqrt(0.5)
    return (s, s, 0.0, 0.0)


def _time(ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": max(sec, 0), "nsec": nsec if sec >= 0 else 0}


def _vector3(v: Sequence[float]) -> dict[str, float]:
    return {"x": v[0], "y": v[1], "z": v[2]}


def _quaternion(q_wxyz: Sequence[float]) -> dict[str, float]:
    return {"x": q_wxyz[1], "y": q_wxyz[2], "z": q_wxyz[3], "w": q_wxyz[0]}


def pose(pos_ned_m: Sequence[float], q_wxyz: Sequence[float]) -> dict[str, Any]:
    """A foxglove.Pose from NED position and the FRD -> NED quaternion (w, x, y, z)."""
    return {"position": _vector3(pos_ned_m), "orientation": _quaternion(q_wxyz)}


def pose_in_frame(
    stamp_ns: int, pos_ned_m: Sequence[float], q_wxyz: Sequence[float]
) -> dict[str, Any]:
    """A foxglove.PoseInFrame (JSON object) in the NED frame from NED position and FRD->NED q."""
    return {"timestamp": _time(stamp_ns), "frame_id": NED_FRAME, "pose": pose(pos_ned_m, q_wxyz)}


def poses_in_frame(
    stamp_ns: int, poses: Sequence[tuple[Sequence[float], Sequence[float]]]
) -> dict[str, Any]:
    """A foxglove.PosesInFrame in the NED frame from (NED position, FRD->NED q) pairs."""
    return {"timestamp": _time(stamp_ns), "frame_id": NED_FRAME,
            "poses": [pose(p, q) for p, q in poses]}


def ned_to_frame_transform(
    stamp_ns: int, child_frame: str, pos_ned_m: Sequence[float], q_wxyz: Sequence[float]
) -> dict[str, Any]:
    """The foxglove.FrameTransform placing ``child_frame`` (the body or the reference) in the
    NED frame: the same numbers as its pose."""
    return {
        "timestamp": _time(stamp_ns),
        "parent_frame_id": NED_FRAME,
        "child_frame_id": child_frame,
        "translation": _vector3(pos_ned_m),
        "rotation": _quaternion(q_wxyz),
    }


def log_message(stamp_ns: int, level: LogLevel, message: str, name: str) -> dict[str, Any]:
    """A foxglove.Log; ``name`` is what the Log panel groups and filters by (the event kind).
    The project's events have no source location: file "" and line 0."""
    return {"timestamp": _time(stamp_ns), "level": int(level), "message": message,
            "name": name, "file": "", "line": 0}


def world_to_ned_transform(stamp_ns: int) -> dict[str, Any]:
    """The foxglove.FrameTransform placing the NED frame in the ENU world frame."""
    x, y, z, w = ned_in_enu_xyzw()
    return {
        "timestamp": _time(stamp_ns),
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": NED_FRAME,
        "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
        "rotation": {"x": x, "y": y, "z": z, "w": w},
    }
