"""Foxglove poses and the ENU world -> NED transform (docs/design.md §1, §6)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from log_testkit import T0_NS, check_schema, validate

from ude_offboard.control import quaternion as quat
from ude_offboard.log import FlightLogWriter, read_log
from ude_offboard.log.foxglove import (
    FRAME_TRANSFORM_SCHEMA,
    NED_FRAME,
    POSE_IN_FRAME_SCHEMA,
    WORLD_FRAME,
    ned_in_enu_xyzw,
    pose_in_frame,
    world_to_ned_transform,
)


def _to_wxyz(xyzw: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    x, y, z, w = xyzw
    return (w, x, y, z)


def _approx(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return all(math.isclose(x, y, abs_tol=1e-12) for x, y in zip(a, b, strict=True))


def test_ned_in_enu_maps_north_east_down_to_enu_axes() -> None:
    q = _to_wxyz(ned_in_enu_xyzw())
    assert math.isclose(quat.qnorm(q), 1.0)
    assert _approx(quat.rotate(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0))  # north -> +y (north)
    assert _approx(quat.rotate(q, (0.0, 1.0, 0.0)), (1.0, 0.0, 0.0))  # east -> +x (east)
    assert _approx(quat.rotate(q, (0.0, 0.0, 1.0)), (0.0, 0.0, -1.0))  # down -> -z (down)
    # a point 1 m up and 2 m north of the origin, in NED (2, 0, -1)
    assert _approx(quat.rotate(q, (2.0, 0.0, -1.0)), (0.0, 2.0, 1.0))


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, -45.0, 180.0])
def test_a_logged_pose_points_the_nose_where_the_vehicle_heads(yaw_deg: float) -> None:
    # a vehicle yawed psi from north (NED) has its nose at bearing psi: ENU (sin psi, cos psi, 0)
    yaw = math.radians(yaw_deg)
    q_frd_ned = quat.from_euler_zyx(0.0, 0.0, yaw)
    pose = pose_in_frame(T0_NS, (1.0, 2.0, -3.0), q_frd_ned)
    o = pose["pose"]["orientation"]
    q_pose = (o["w"], o["x"], o["y"], o["z"])
    tf = world_to_ned_transform(T0_NS)
    r = tf["rotation"]
    q_tf = (r["w"], r["x"], r["y"], r["z"])
    # Foxglove composes: world <- ned (tf) <- body (pose)
    q_world = quat.multiply(q_tf, q_pose)
    nose = quat.rotate(q_world, (1.0, 0.0, 0.0))
    assert _approx(nose, (math.sin(yaw), math.cos(yaw), 0.0))
    belly = quat.rotate(q_world, (0.0, 0.0, 1.0))  # body down stays world down
    assert _approx(belly, (0.0, 0.0, -1.0))
    p = pose["pose"]["position"]
    assert _approx(quat.rotate(q_tf, (p["x"], p["y"], p["z"])), (2.0, 1.0, 3.0))


def test_foxglove_messages_match_their_schemas_and_timestamps() -> None:
    check_schema(POSE_IN_FRAME_SCHEMA)
    check_schema(FRAME_TRANSFORM_SCHEMA)
    pose = pose_in_frame(T0_NS + 123, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    validate(pose, POSE_IN_FRAME_SCHEMA)
    tf = world_to_ned_transform(T0_NS + 123)
    validate(tf, FRAME_TRANSFORM_SCHEMA)
    assert pose["timestamp"] == {"sec": T0_NS // 10**9, "nsec": 123}
    assert pose["frame_id"] == NED_FRAME
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == (WORLD_FRAME, NED_FRAME)


def test_pose_topics_and_periodic_transform_in_the_log(tmp_path: Path) -> None:
    path = tmp_path / "poses.mcap"
    with FlightLogWriter(path, tf_interval_s=1.0) as log:
        for k in range(600):  # 3 s at 200 Hz
            t = T0_NS + k * 5_000_000
            log.write_pose(t, "actual", (0.01 * k, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
            log.write_pose(t, "reference", (0.01 * k, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
    c = read_log(path)
    assert len(c.messages("/pose/actual")) == len(c.messages("/pose/reference")) == 600
    tfs = c.messages("/tf")
    assert [m.log_time_ns - T0_NS for m in tfs] == [0, 1_000_000_000, 2_000_000_000]
    assert c.channels["/tf"].schema_name == "foxglove.FrameTransform"
    assert c.channels["/pose/actual"].schema_name == "foxglove.PoseInFrame"
    last = c.messages("/pose/actual")[-1].value
    assert math.isclose(last["pose"]["position"]["x"], 5.99)
