"""Foxglove poses, transforms, path and Log messages as the writer logs them (docs/design.md
§1, §6); tests/log/test_foxglove_flight.py checks a real flight's against Foxglove's schemas."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from log_testkit import T0_NS, Sender, check_schema, validate
from mcap.records import DataEnd, Schema
from mcap.stream_reader import StreamReader

from ude_offboard.control import quaternion as quat
from ude_offboard.log import FlightLogWriter, read_log
from ude_offboard.log.foxglove import (
    BODY_FRAME,
    FRAME_TRANSFORM_SCHEMA,
    LOG_SCHEMA,
    NED_FRAME,
    POSE_IN_FRAME_SCHEMA,
    POSES_IN_FRAME_SCHEMA,
    REFERENCE_FRAME,
    WORLD_FRAME,
    LogLevel,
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
    check_schema(LOG_SCHEMA)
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
    by_child: dict[str, list] = {}
    for m in c.messages("/tf"):
        by_child.setdefault(m.value["child_frame_id"], []).append(m)
    world = by_child.pop(NED_FRAME)
    assert [m.log_time_ns - T0_NS for m in world] == [0, 1_000_000_000, 2_000_000_000]
    assert {m.value["parent_frame_id"] for m in world} == {WORLD_FRAME}
    assert set(by_child) == {BODY_FRAME, REFERENCE_FRAME}
    for child, which in ((BODY_FRAME, "actual"), (REFERENCE_FRAME, "reference")):
        tfs, poses = by_child[child], c.messages(f"/pose/{which}")
        # one transform per pose, at its time, with its numbers
        assert [m.log_time_ns for m in tfs] == [m.log_time_ns for m in poses]
        last_tf, last_pose = tfs[-1].value, poses[-1].value["pose"]
        assert last_tf["parent_frame_id"] == NED_FRAME
        assert last_tf["translation"] == last_pose["position"]
        assert last_tf["rotation"] == last_pose["orientation"]
    assert c.channels["/tf"].schema_name == "foxglove.FrameTransform"
    assert c.channels["/pose/actual"].schema_name == "foxglove.PoseInFrame"
    last = c.messages("/pose/actual")[-1].value
    assert math.isclose(last["pose"]["position"]["x"], 5.99)


def _schema_records(path: Path) -> list[Schema]:
    """Every Schema record of the file's data section (the summary repeats them)."""
    out: list[Schema] = []
    with open(path, "rb") as f:
        for record in StreamReader(f).records:
            if isinstance(record, DataEnd):
                break
            if isinstance(record, Schema):
                out.append(record)
    return out


def test_each_schema_is_written_once_per_file(tmp_path: Path) -> None:
    # Two pose topics share foxglove.PoseInFrame; rx and tx HEARTBEATs share mavlink.HEARTBEAT.
    path = tmp_path / "shared.mcap"
    vehicle, companion = Sender(1, 1), Sender(255, 190)
    with FlightLogWriter(path) as log:
        for k in range(3):
            t = T0_NS + k * 5_000_000
            log.write_frame("rx", t, *vehicle.send(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 4,
                                                                                  3)))
            log.write_frame("tx", t, *companion.send(companion.mav.heartbeat_encode(6, 8, 0, 0,
                                                                                    0, 3)))
            log.write_pose(t, "actual", (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
            log.write_pose(t, "reference", (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
            log.write_event(t, "state", "A -> B")
    names = [s.name for s in _schema_records(path)]
    assert sorted(names) == sorted(set(names))
    assert {"foxglove.PoseInFrame", "mavlink.HEARTBEAT", "foxglove.Log"} <= set(names)
    c = read_log(path)
    assert c.channels["/pose/actual"].schema == c.channels["/pose/reference"].schema
    assert len(c.messages("/mavlink/rx/HEARTBEAT")) == len(c.messages("/mavlink/tx/HEARTBEAT"))


def test_events_are_also_foxglove_log_messages(tmp_path: Path) -> None:
    path = tmp_path / "events.mcap"
    with FlightLogWriter(path) as log:
        log.write_event(T0_NS, "state", "ARMING -> ACTIVE", t_s=3.0)
        log.write_event(T0_NS + 7, "failstop", "stale telemetry", level=LogLevel.ERROR, t_s=4.0)
    c = read_log(path)
    assert [e["kind"] for e in c.events()] == ["state", "failstop"]
    logs = c.messages("/log")
    assert c.channels["/log"].schema_name == "foxglove.Log"
    assert [m.log_time_ns for m in logs] == [m.log_time_ns for m in c.messages("/ude/events")]
    assert [(m.value["name"], m.value["message"], m.value["level"]) for m in logs] == [
        ("state", "ARMING -> ACTIVE", LogLevel.INFO),
        ("failstop", "stale telemetry", LogLevel.ERROR),
    ]
    assert logs[1].value["timestamp"] == {"sec": T0_NS // 10**9, "nsec": 7}
    for m in logs:
        validate(m.value, LOG_SCHEMA)


def test_the_planned_path_is_one_poses_in_frame(tmp_path: Path) -> None:
    path = tmp_path / "path.mcap"
    poses = [((0.1 * k, 0.0, -1.0), quat.from_euler_zyx(0.0, 0.0, 0.1 * k)) for k in range(50)]
    with FlightLogWriter(path) as log:
        log.write_path(T0_NS, poses)
    (m,) = read_log(path).messages("/reference/path")
    check_schema(POSES_IN_FRAME_SCHEMA)
    validate(m.value, POSES_IN_FRAME_SCHEMA)
    assert m.value["frame_id"] == NED_FRAME and len(m.value["poses"]) == 50
    o = m.value["poses"][7]["orientation"]
    assert _approx((o["w"], o["x"], o["y"], o["z"]), poses[7][1])
    assert m.value["poses"][7]["position"] == {"x": 0.1 * 7, "y": 0.0, "z": -1.0}
