"""A real lockstep flight's log, as Foxglove reads it (docs/design.md §6, docs/foxglove/).

Every message of every foxglove.* channel is checked against Foxglove's own definitions
(foxglove_official.py); then what the 3D and Log panels need: a body transform per telemetry
sample, the reference's frame, the planned path (the reference the flight then flew), the
events as foxglove.Log; each schema once in the file; and the layout in docs/foxglove/
refers only to topics, fields and frames that every flight's log has.
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest
from foxglove_official import json_schema
from jsonschema import Draft202012Validator
from mcap.reader import make_reader
from mcap.records import DataEnd, Schema
from mcap.stream_reader import StreamReader

from ude_offboard.config import resolve_params
from ude_offboard.control import Measurement
from ude_offboard.flight.event_levels import event_level
from ude_offboard.flight.planned_path import PATH_STEP_S, planned_path
from ude_offboard.flight.simulated import fly_simulated
from ude_offboard.flight.spec import FlightSpec, build_mission, start_mission
from ude_offboard.log import read_log
from ude_offboard.log.foxglove import BODY_FRAME, NED_FRAME, REFERENCE_FRAME, LogLevel
from ude_offboard.log.reader import FlightLogContents

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "ude-offboard.json"
# Two flights unlike each other: the demo's (Lissajous, actuator output, UDE) and a short
# hover of the comparison controller through the attitude output.
FLIGHTS = {
    "demo": {"mission": "lissajous", "duration_s": 6.0, "output": "actuator"},
    "hover": {"mission": "hover", "duration_s": 1.0, "output": "attitude",
              "controller": "hybrid"},
}


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Any]]:
    out = {}
    for name, args in FLIGHTS.items():
        log = tmp_path_factory.mktemp("fox") / f"{name}.mcap"
        res = fly_simulated({**args, "log_path": str(log)}, "case2_wind", seed=1,
                            lockstep=True)
        assert res.passed, (name, res.reason)
        out[name] = (log, res)
    return out


def _log(flights: dict[str, tuple[Path, Any]], name: str = "demo") -> FlightLogContents:
    return read_log(flights[name][0])


def test_every_foxglove_message_matches_foxglove_s_schema(flights) -> None:
    for name in FLIGHTS:
        c = _log(flights, name)
        fox = {t: ch for t, ch in c.channels.items() if ch.schema_name.startswith("foxglove.")}
        assert set(fox) == {"/pose/actual", "/pose/reference", "/reference/path", "/tf",
                            "/log"}, name
        for topic, ch in fox.items():
            assert ch.message_encoding == "json" and ch.schema_encoding == "jsonschema"
            official = json_schema(ch.schema_name)
            Draft202012Validator.check_schema(official)
            validator = Draft202012Validator(official)
            # the schema the log carries names the same fields Foxglove's does
            assert set(ch.schema["properties"]) == set(official["properties"]), topic
            assert set(ch.schema["required"]) == set(official["required"]), topic
            messages = c.messages(topic)
            assert messages, topic
            for m in messages:
                errors = sorted(validator.iter_errors(m.value), key=str)
                assert not errors, f"{name} {topic} at {m.log_time_ns}: {errors[0].message}"
                stamp = m.value["timestamp"]  # the stamp is the message's log time
                assert stamp["sec"] * 10**9 + stamp["nsec"] == m.log_time_ns, topic


def test_a_body_transform_per_telemetry_sample_and_the_reference_frame(flights) -> None:
    c = _log(flights)
    states = c.messages("/ude/state")
    by_child: dict[str, list] = {}
    for m in c.messages("/tf"):
        by_child.setdefault(m.value["child_frame_id"], []).append(m)
    body, ref = by_child[BODY_FRAME], by_child[REFERENCE_FRAME]
    assert [m.log_time_ns for m in body] == [m.log_time_ns for m in states]
    for tf, st in zip(body, states, strict=True):
        t, p = tf.value["translation"], st.value["pos_ned_m"]
        assert tf.value["parent_frame_id"] == NED_FRAME and [t["x"], t["y"], t["z"]] == p
    active = [m for m in states if m.value["active"]]
    assert [m.log_time_ns for m in ref] == [m.log_time_ns for m in active]
    last = ref[-1].value["translation"]
    assert [last["x"], last["y"], last["z"]] == active[-1].value["pos_ref_ned_m"]
    # lockstep: log time is simulated time, one control period apart
    steps = {b.log_time_ns - a.log_time_ns for a, b in pairwise(active)}
    assert steps == {5_000_000}


def test_the_planned_path_is_the_reference_that_was_flown(flights) -> None:
    c = _log(flights)
    (path,) = c.messages("/reference/path")
    poses = path.value["poses"]
    records = [r for r in c.state_records() if r["active"]]
    assert path.log_time_ns == c.messages("/pose/reference")[0].log_time_ns  # at the start
    plan_s = records[-1]["t_mission_s"]
    assert len(poses) >= plan_s / PATH_STEP_S
    compared = 0
    for r in records:
        k = round(r["t_mission_s"] / PATH_STEP_S)
        if abs(r["t_mission_s"] - k * PATH_STEP_S) < 1e-6 and k < len(poses):
            p = poses[k]["position"]
            assert math.dist((p["x"], p["y"], p["z"]), r["pos_ref_ned_m"]) < 1e-6, k
            compared += 1
    assert compared >= 0.9 * plan_s / PATH_STEP_S
    # the hover's plan is a take-off and a hold; a path it is all the same
    assert len(_log(flights, "hover").messages("/reference/path")[0].value["poses"]) > 1


def test_events_are_foxglove_log_messages_with_levels(flights) -> None:
    for name in FLIGHTS:
        c = _log(flights, name)
        events, logs = c.messages("/ude/events"), c.messages("/log")
        assert [(e.log_time_ns, e.value["kind"], e.value["text"]) for e in events] == [
            (m.log_time_ns, m.value["name"], m.value["message"]) for m in logs]
        levels = {(m.value["name"], m.value["message"]): m.value["level"] for m in logs}
        assert levels[("verdict", "verdict: passed")] == LogLevel.INFO
        statustext = [(text, lv) for (kind, text), lv in levels.items() if kind == "statustext"]
        assert statustext, name
        for text, lv in statustext:  # the simulated vehicle's are MAV_SEVERITY_INFO (6)
            assert text.startswith("[6] ") and lv == LogLevel.INFO, (text, lv)
        assert not [k for k, lv in levels.items() if lv >= LogLevel.ERROR]  # a clean flight


@pytest.mark.parametrize(("kind", "text", "level"), [
    ("failstop", "telemetry stale", LogLevel.ERROR),
    ("mode_drop", "vehicle left OFFBOARD", LogLevel.ERROR),
    ("verdict", "verdict: failed (position error 1.2 m)", LogLevel.ERROR),
    ("verdict", "verdict: passed", LogLevel.INFO),
    ("ground_contact", "touchdown at 3 m/s", LogLevel.WARNING),
    ("statustext", "[0] Emergency landing", LogLevel.FATAL),
    ("statustext", "[3] Failsafe enabled", LogLevel.ERROR),
    ("statustext", "[4] Low battery", LogLevel.WARNING),
    ("statustext", "[7] debug", LogLevel.DEBUG),
    ("statustext", "no severity", LogLevel.UNKNOWN),
    ("state", "ARMING -> ACTIVE", LogLevel.INFO),
])
def test_event_levels(kind: str, text: str, level: LogLevel) -> None:
    assert event_level(kind, text) == level


def test_the_official_schemas_refuse_what_foxglove_could_not_read() -> None:
    v = Draft202012Validator(json_schema("foxglove.FrameTransform"))
    good = {"timestamp": {"sec": 1, "nsec": 2}, "parent_frame_id": "ned",
            "child_frame_id": "base_link", "translation": {"x": 0.0, "y": 0.0, "z": -1.0},
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    assert not list(v.iter_errors(good))
    misspelt = {**good, "child_frame": good["child_frame_id"]}
    del misspelt["child_frame_id"]
    for bad in (misspelt, {**good, "rotation": {"x": 0.0, "y": 0.0, "z": 0.0}},
                {**good, "timestamp": {"sec": 1, "nsec": 10**9}},
                {**good, "translation": [0.0, 0.0, -1.0]}):
        assert list(v.iter_errors(bad)), bad
    log = Draft202012Validator(json_schema("foxglove.Log"))
    entry = {"timestamp": {"sec": 1, "nsec": 0}, "level": 2, "message": "m", "name": "n",
             "file": "", "line": 0}
    assert not list(log.iter_errors(entry))
    assert list(log.iter_errors({**entry, "level": 9}))
    assert list(log.iter_errors({**entry, "level": "INFO"}))


def test_each_schema_is_written_once(flights) -> None:
    for name in FLIGHTS:
        path = flights[name][0]
        with open(path, "rb") as f:
            ids = Counter()
            for record in StreamReader(f).records:
                if isinstance(record, DataEnd):
                    break
                if isinstance(record, Schema):
                    ids[(record.name, record.data)] += 1
        assert ids and set(ids.values()) == {1}, [k[0] for k, n in ids.items() if n > 1]
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        names = [s.name for s in summary.schemas.values()]
        assert len(names) == len(set(names)), Counter(names).most_common(3)
        topics = Counter(ch.schema_id for ch in summary.channels.values())
        assert topics[next(i for i, s in summary.schemas.items()
                           if s.name == "foxglove.PoseInFrame")] == 2  # actual and reference


def _layout_references(layout: dict[str, Any]) -> tuple[set[str], set[str], set[str]]:
    """(topics, message paths, frames) the layout's panels refer to."""
    topics, paths, frames = set(), set(), set()
    for panel_id, cfg in layout["configById"].items():
        kind = panel_id.split("!")[0]
        if kind == "Plot":
            for s in cfg["paths"]:
                paths.add(s["value"])
                topics.add(s["value"].split(".")[0])
        elif kind == "3D":
            topics.update(cfg["topics"])
            frames.add(cfg["followTf"])
            frames.update(k.removeprefix("frame:") for k in cfg["transforms"])
        elif kind == "RosOut":
            topics.add(cfg["topicToRender"])
        else:
            raise AssertionError(f"unexpected panel {panel_id}")
    return topics, paths, frames


def _resolve(value: Any, path: str) -> Any:
    """A Foxglove message path's field (".a.b[2]") in a decoded message."""
    for name, index in re.findall(r"\.(\w+)(?:\[(\d+)\])?", path):
        value = value[name]
        if index:
            value = value[int(index)]
    return value


def test_the_layout_refers_only_to_what_every_log_has(flights) -> None:
    layout = json.loads(LAYOUT.read_text())
    # every panel of the mosaic has a config and every config is placed
    placed = set(re.findall(r'"([A-Za-z0-9]+![A-Za-z0-9_]+)"', json.dumps(layout["layout"])))
    assert placed == set(layout["configById"])
    topics, paths, frames = _layout_references(layout)
    assert {"/ude/state", "/log", "/reference/path", "/pose/reference"} <= topics
    assert not [t for t in topics if t.startswith("/mavlink")]  # not in every flight stack's
    for name in FLIGHTS:
        c = _log(flights, name)
        assert topics <= set(c.topics), (name, topics - set(c.topics))
        have = {m.value["child_frame_id"] for m in c.messages("/tf")}
        have |= {m.value["parent_frame_id"] for m in c.messages("/tf")}
        assert frames <= have, (name, frames - have)
        last = {t: c.messages(t)[-1].value for t in topics}
        for p in paths:
            topic = p.split(".")[0]
            v = _resolve(last[topic], p[len(topic):])
            assert isinstance(v, int | float) and not isinstance(v, bool), (name, p, v)


def test_sampling_the_plan_leaves_the_flown_plan_alone() -> None:
    params = resolve_params(None, "default", None)
    spec = FlightSpec(connect="udpin:127.0.0.1:1", mission="lissajous", duration_s=4.0)
    mission, plan_s = build_mission(spec, params)
    meas = Measurement(pos_ned_m=(0.3, -0.2, -0.05))
    start_mission(spec, mission, meas, airborne=False)
    path = planned_path(mission, meas, plan_s)
    assert len(path) == round(plan_s / PATH_STEP_S) + 1
    assert math.dist(path[0][0], (0.3, -0.2, -0.05)) < 1e-12  # the take-off starts here
    # the plan itself was not consumed: it still starts where the vehicle is, at t = 0
    k = 37
    assert mission.stage_name == "takeoff"
    flown = [mission.reference(i * PATH_STEP_S, meas).pos_ned_m for i in range(k + 1)]
    assert [p for p, _ in path[: k + 1]] == flown
    toss = FlightSpec(connect="udpin:127.0.0.1:1", mission="toss", duration_s=4.0)
    toss_mission, toss_s = build_mission(toss, params)
    assert planned_path(toss_mission, meas, toss_s) == []  # its reference follows the flight
