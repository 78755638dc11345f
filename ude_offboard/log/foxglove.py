"""Foxglove messages (JSON encoding) so the Foxglove 3D panel shows the flight.

The project works in NED with body FRD attitude (docs/design.md §1); Foxglove's 3D panel, like ROS,
expects an ENU world. Poses are therefore logged unconverted as ``foxglove.PoseInFrame`` in
frame ``"ned"`` (position NED in m, orientation = the body FRD -> NED quaternion, paper eq 1-4
convention), and one ``foxglove.FrameTransform`` on ``/tf`` places frame ``"ned"`` in the ENU
world frame ``"world"``. ``ned_in_enu_xyzw`` is the one place where NED becomes ENU.

Foxglove quaternions are ordered x, y, z, w; the project's are w, x, y, z (scalar first).
Timestamps are the message's log time (UNIX ns), the same clock for poses and transforms, so
Foxglove finds the transform at every pose time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

WORLD_FRAME = "world"  # ENU: x east, y north, z up
NED_FRAME = "ned"  # x north, y east, z down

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

POSE_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "pose": {
            "title": "foxglove.Pose",
            "type": "object",
            "properties": {"position": _VECTOR3_SCHEMA, "orientation": _QUATERNION_SCHEMA},
            "required": ["position", "orientation"],
        },
    },
    "required": ["timestamp", "frame_id", "pose"],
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


def pose_in_frame(
    stamp_ns: int, pos_ned_m: Sequence[float], q_wxyz: Sequence[float]
) -> dict[str, Any]:
    """A foxglove.PoseInFrame (JSON object) in the NED frame from NED position and FRD->NED q."""
    return {
        "timestamp": _time(stamp_ns),
        "frame_id": NED_FRAME,
        "pose": {
            "position": {"x": pos_ned_m[0], "y": pos_ned_m[1], "z": pos_ned_m[2]},
            "orientation": {"x": q_wxyz[1], "y": q_wxyz[2], "z": q_wxyz[3], "w": q_wxyz[0]},
        },
    }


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
