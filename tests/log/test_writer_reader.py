"""Write/read round trips of the MCAP flight log through real files (docs/design.md §6)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from log_testkit import (
    T0_NS,
    Sender,
    check_schema,
    companion_setpoint,
    validate,
    vehicle_tick,
    write_flight,
)
from mcap.reader import make_reader
from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ude_offboard.errors import LogError
from ude_offboard.log import FlightLogWriter, read_log
from ude_offboard.log.schemas import decode_json, encode_json, mavlink_json_schema


def _strict_json(data: bytes) -> object:
    def no_constant(name: str) -> object:
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(data, parse_constant=no_constant)


@pytest.fixture()
def flight(tmp_path: Path) -> Path:
    path = tmp_path / "flight.mcap"
    write_flight(str(path), ticks=300)
    return path


def test_every_topic_is_written_and_read_back(flight: Path) -> None:
    c = read_log(flight)
    assert not c.truncated and c.error is None
    assert c.expected_messages == c.recovered_messages
    assert c.summary == {
        "/mavlink/raw/rx": 900,
        "/mavlink/raw/tx": 300,
        "/mavlink/rx/ATTITUDE_QUATERNION": 300,
        "/mavlink/rx/HIGHRES_IMU": 300,
        "/mavlink/rx/LOCAL_POSITION_NED": 300,
        "/mavlink/tx/SET_ATTITUDE_TARGET": 300,
        "/pose/actual": 300,
        "/pose/reference": 300,
        # world -> ned with the first pose, then 1 Hz (300 ticks = 1.5 s: 2), and
        # ned -> base_link, ned -> reference with every pose
        "/tf": 2 + 300 + 300,
        "/ude/events": 3,
        "/log": 3,  # the events again, as foxglove.Log
        "/ude/state": 300,
    }
    assert c.metadata["run"] == {"argv": "ude-offboard demo"}
    assert c.metadata_json("config") == {"controller": "ude", "gains": [1.0, 2.0]}
    tool = c.metadata["ude_offboard"]
    assert tool["package_version"] and tool["mavlink_dialect"] == "ardupilotmega"
    assert [e["stage"] for e in c.events()] == [0, 1, 2]
    assert c.events()[0] == {"kind": "stage", "text": "stage 0", "stage": 0}
    state = c.state()
    assert [m.value["k"] for m in state] == list(range(300))
    assert math.isnan(state[0].value["pos_err_ned_m"][2])


def test_the_log_is_valid_mcap_for_the_mcap_seeking_reader(flight: Path) -> None:
    with open(flight, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert (
            summary is not None
            and summary.statistics.message_count == read_log(flight).recovered_messages
        )
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert topics["/mavlink/raw/rx"].message_encoding == "mavlink"
        assert topics["/mavlink/raw/rx"].schema_id == 0
        for topic, ch in topics.items():
            if topic.startswith("/mavlink/raw"):
                continue
            assert ch.message_encoding == "json"
            assert summary.schemas[ch.schema_id].encoding == "jsonschema"
        names = {summary.schemas[ch.schema_id].name for ch in topics.values() if ch.schema_id}
        expected = {"foxglove.PoseInFrame", "foxglove.FrameTransform", "ude.State", "ude.Event"}
        assert expected <= names
        assert "mavlink.SET_ATTITUDE_TARGET" in names


def test_raw_frames_are_exact_and_decoded_fields_match(tmp_path: Path) -> None:
    vehicle, companion = Sender(7, 1), Sender(7, 191)
    sent: list[tuple[str, int, bytes, object]] = []
    path = tmp_path / "exact.mcap"
    with FlightLogWriter(path) as log:
        for k in range(20):
            t = T0_NS + k * 5_000_000
            for frame, msg in vehicle_tick(vehicle, k):
                log.write_frame("rx", t, frame, msg)
                sent.append(("rx", t, frame, msg))
            frame, msg = companion_setpoint(companion, k)
            log.write_frame("tx", t + 10, frame)  # no msg: the writer decodes the frame
            sent.append(("tx", t + 10, frame, msg))
    c = read_log(path)
    for direction in ("rx", "tx"):
        expected = [(t, f) for d, t, f, _ in sent if d == direction]
        assert [(m.log_time_ns, m.data) for m in c.frames(direction)] == expected
    replayed = list(c.mavlink())
    assert [(m.direction, m.data) for m, _ in replayed] == [(d, f) for d, _, f, _ in sent]
    assert [msg.get_type() for _, msg in replayed] == [m.get_type() for *_, m in sent]
    assert [m.data for m, _ in c.mavlink("tx")] == [f for d, _, f, _ in sent if d == "tx"]
    assert c.decoded("tx", "SET_ATTITUDE_TARGET")[0].direction == "tx"
    assert c.state() == [] and c.messages("/nope") == []
    imu = c.decoded("rx", "HIGHRES_IMU")
    for logged, (_, _, _, msg) in zip(
        imu, [s for s in sent if s[3].get_type() == "HIGHRES_IMU"], strict=True
    ):
        v = logged.value
        assert v["header"] == {
            "msgid": msg.get_msgId(),
            "sysid": 7,
            "compid": 1,
            "seq": msg.get_seq(),
        }
        for name in msg.fieldnames:
            assert v[name] == getattr(msg, name)
    assert len({m.value["header"]["seq"] for m in c.decoded("rx", "LOCAL_POSITION_NED")}) == 20


def test_nonfinite_floats_are_standard_json_and_restored(tmp_path: Path) -> None:
    companion = Sender(1, 191)
    frame, msg = companion_setpoint(companion, 3)  # body rates NaN, +inf, -inf
    path = tmp_path / "nan.mcap"
    with FlightLogWriter(path) as log:
        log.write_frame("tx", T0_NS, frame, msg)
        log.write_state(T0_NS, {"a": math.nan, "v": [1.0, -math.inf], "n": {"x": math.inf}})
    c = read_log(path)
    for topic in ("/mavlink/tx/SET_ATTITUDE_TARGET", "/ude/state"):
        check_schema(c.channels[topic].schema)
        validate(_strict_json(c.messages(topic)[0].data), c.channels[topic].schema)
    (sp,) = c.decoded("tx", "SET_ATTITUDE_TARGET")
    raw = _strict_json(sp.data)
    assert "body_roll_rate" not in raw  # left out (Foxglove shows a gap), listed in nonfinite
    assert raw["nonfinite"] == {
        "body_roll_rate": "NaN",
        "body_pitch_rate": "Infinity",
        "body_yaw_rate": "-Infinity",
    }
    assert math.isnan(sp.value["body_roll_rate"])
    assert sp.value["body_pitch_rate"] == math.inf
    assert sp.value["body_yaw_rate"] == -math.inf
    assert "nonfinite" not in sp.value
    assert c.frames("tx")[0].data == frame  # the exact frame, NaN bit patterns included
    (st,) = c.state()
    _strict_json(st.data)
    assert math.isnan(st.value["a"]) and st.value["v"] == [1.0, -math.inf]
    assert st.value["n"] == {"x": math.inf}


@pytest.mark.parametrize(
    "obj",
    [
        {"a": 1.5, "b": [1, 2, 3], "c": "text", "d": True, "e": None},
        {"q": [math.nan, 0.0, math.inf], "deep": {"x": [{"y": -math.inf}], "z": math.nan}},
        {"m": [[1.0, math.nan], [0.0, 1.0]], "k": 3, "ok": [1.0, 2.0]},
        {"s": "NaN", "t": "Infinity"},  # strings that look like the markers stay strings
    ],
)
def test_json_encoding_round_trips(obj: dict) -> None:
    data = encode_json(obj)
    _strict_json(data)
    back = decode_json(data)
    assert json.dumps(back, sort_keys=True) == json.dumps(obj, sort_keys=True)


def test_schemas_are_valid_and_validate_every_logged_message(flight: Path) -> None:
    c = read_log(flight)
    for topic, messages in c.by_topic.items():
        info = c.channels[topic]
        if topic.startswith("/mavlink/raw/"):
            assert info.schema is None
            continue
        check_schema(info.schema)
        for m in messages:
            validate(_strict_json(m.data), info.schema, topic)


def test_generated_schema_covers_field_kinds() -> None:
    # arrays, char arrays (strings), integer ranges, floats (number|null)
    s = mavlink_json_schema(mavlink.MAVLink_attitude_quaternion_message)
    check_schema(s)
    props = s["properties"]
    assert props["repr_offset_q"]["type"] == "array"
    assert props["repr_offset_q"]["minItems"] == props["repr_offset_q"]["maxItems"] == 4
    assert props["q1"]["type"] == "number"
    assert "q1" not in s["required"] and "time_boot_ms" in s["required"]
    assert props["time_boot_ms"] == {
        "type": "integer",
        "minimum": 0,
        "maximum": 2**32 - 1,
        "description": "uint32_t, unit ms",
    }
    text = mavlink_json_schema(mavlink.MAVLink_statustext_message)["properties"]["text"]
    assert text["type"] == "string" and text["maxLength"] == 50
    assert (
        "enum MAV_SEVERITY"
        in mavlink_json_schema(mavlink.MAVLink_statustext_message)["properties"]["severity"][
            "description"
        ]
    )
    # every message of the dialect gets a well-formed schema
    for cls in mavlink.mavlink_map.values():
        check_schema(mavlink_json_schema(cls))


def test_statustext_v1_and_signed_frames(tmp_path: Path) -> None:
    v2 = Sender(1, 1)
    text_frame, text_msg = v2.send(v2.mav.statustext_encode(6, b"offboard lost"))
    v1 = mavlink1.MAVLink(None, srcSystem=3, srcComponent=1)
    v1_frame = v1.heartbeat_encode(2, 12, 0, 0, 4).pack(v1)
    signer = mavlink.MAVLink(None, srcSystem=4, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.link_id = 1
    signer.signing.timestamp = 1234
    signer.signing.sign_outgoing = True
    signed_frame = bytes(signer.heartbeat_encode(2, 12, 0, 0, 4).pack(signer))
    assert len(signed_frame) == 12 + 9 + 13
    path = tmp_path / "kinds.mcap"
    with FlightLogWriter(path) as log:
        log.write_frame("rx", T0_NS, text_frame, text_msg)
        log.write_frame("rx", T0_NS + 1, v1_frame)
        log.write_frame("rx", T0_NS + 2, signed_frame)
    c = read_log(path)
    assert [m.data for m in c.frames("rx")] == [text_frame, v1_frame, signed_frame]
    assert c.decoded("rx", "STATUSTEXT")[0].value["text"] == "offboard lost"
    beats = c.decoded("rx", "HEARTBEAT")
    assert [b.value["header"]["sysid"] for b in beats] == [3, 4]


def test_undecodable_frames_are_kept_raw_only(tmp_path: Path) -> None:
    s = Sender(1, 1)
    frame, _ = s.send(s.mav.heartbeat_encode(2, 12, 0, 0, 4))
    corrupt = frame[:-1] + bytes([frame[-1] ^ 0xFF])  # bad CRC
    path = tmp_path / "bad.mcap"
    with FlightLogWriter(path) as log:
        log.write_frame("rx", T0_NS, b"\x00\x01garbage")
        log.write_frame("rx", T0_NS + 1, corrupt)
    c = read_log(path)
    assert [m.data for m in c.frames("rx")] == [b"\x00\x01garbage", corrupt]
    assert c.decoded("rx", "HEARTBEAT") == []
    assert list(c.mavlink()) == []


def test_publish_time_is_vehicle_time_where_the_message_has_one(tmp_path: Path) -> None:
    s = Sender(1, 1)
    imu = s.send(s.mav.highres_imu_encode(123_456, *([0.0] * 9), 0, 0, 0, 0, 0))
    att = s.send(s.mav.attitude_quaternion_encode(777, 1.0, 0, 0, 0, 0, 0, 0, [0.0] * 4))
    beat = s.send(s.mav.heartbeat_encode(2, 12, 0, 0, 4))
    path = tmp_path / "times.mcap"
    with FlightLogWriter(path) as log:
        log.write_frame("rx", T0_NS, *imu)
        log.write_frame("rx", T0_NS + 1, *att)
        log.write_frame("rx", T0_NS + 2, *beat)
        log.write_frame("rx", T0_NS + 3, *beat, publish_time_ns=42)
        log.write_state(T0_NS + 4, {"k": 1})
    c = read_log(path)
    assert [m.publish_time_ns for m in c.frames("rx")] == [
        123_456_000,
        777_000_000,
        T0_NS + 2,
        42,
    ]
    assert c.decoded("rx", "HIGHRES_IMU")[0].publish_time_ns == 123_456_000
    assert c.state()[0].publish_time_ns == T0_NS + 4


def test_writer_rejects_bad_input_with_log_errors(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="metadata 'run'"):
        FlightLogWriter(tmp_path / "a.mcap", {"run": {"argv": 3}})  # type: ignore[dict-item]
    with pytest.raises(LogError, match="compression"):
        FlightLogWriter(tmp_path / "b.mcap", compression="bz2")
    with pytest.raises(LogError, match="cannot create"):
        FlightLogWriter(tmp_path / "missing-dir" / "c.mcap")
    log = FlightLogWriter(tmp_path / "d.mcap")
    with pytest.raises(LogError, match="direction"):
        log.write_frame("up", T0_NS, b"")  # type: ignore[arg-type]
    with pytest.raises(LogError, match="JSON-able"):
        log.write_state(T0_NS, {"x": object()})
    with pytest.raises(LogError, match="int nanoseconds"):
        log.write_state(1.5, {"x": 1})  # type: ignore[arg-type]
    with pytest.raises(LogError, match="int nanoseconds"):
        log.write_frame("rx", -1, b"")
    log.close()
    log.close()  # idempotent
    assert log.closed
    with pytest.raises(LogError, match="closed"):
        log.write_state(T0_NS, {"x": 1})
    assert not read_log(tmp_path / "d.mcap").truncated


def test_reader_rejects_what_is_not_mcap(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="cannot open"):
        read_log(tmp_path / "nope.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="expected an MCAP file"):
        read_log(empty)
    tlog = tmp_path / "x.tlog"
    tlog.write_bytes(b"\x00" * 8 + b"\xfd\x09" + bytes(20))
    with pytest.raises(LogError, match="expected an MCAP file"):
        read_log(tlog)
    ok = tmp_path / "ok.mcap"
    with FlightLogWriter(ok, {"plain": {"a": "b"}}):
        pass
    assert read_log(ok).metadata_json("nope") is None
    with pytest.raises(LogError, match="metadata 'plain'"):
        read_log(ok).metadata_json("plain")


def test_writer_is_usable_as_a_context_manager_after_an_exception(tmp_path: Path) -> None:
    path = tmp_path / "exc.mcap"
    with pytest.raises(RuntimeError), FlightLogWriter(path) as log:
        log.write_event(T0_NS, "failsafe", "stale telemetry")
        raise RuntimeError("loop crashed")
    c = read_log(path)
    assert not c.truncated
    assert c.events() == [{"kind": "failsafe", "text": "stale telemetry"}]


def test_flush_policy_with_a_controlled_clock(tmp_path: Path) -> None:
    now = [0]
    path = tmp_path / "live.mcap"
    s = Sender(1, 1)
    beat = s.send(s.mav.heartbeat_encode(2, 12, 0, 0, 4))
    log = FlightLogWriter(path, flush_interval_s=0.5, clock_ns=lambda: now[0])
    try:
        log.write_frame("rx", T0_NS, *beat)
        assert read_log(path).recovered_messages == 0  # queued, not yet on disk
        now[0] = 600_000_000  # past the state/pose deadline, not the frame-only one
        log.write_frame("rx", T0_NS + 1, *beat)
        assert read_log(path).recovered_messages == 0
        log.write_state(T0_NS + 2, {"k": 0})  # end of tick: encode + flush
        live = read_log(path)
        assert live.truncated and live.recovered_messages == 5
        now[0] = 1_300_000_000  # 0.7 s later: a frame-only log flushes after 0.75 s
        log.write_frame("rx", T0_NS + 3, *beat)
        assert read_log(path).recovered_messages == 5
        now[0] = 1_400_000_000
        log.write_frame("rx", T0_NS + 4, *beat)
        assert read_log(path).recovered_messages == 9
        log.write_event(T0_NS + 5, "mode", "offboard lost")  # events go to disk at once
        assert read_log(path).events() == [{"kind": "mode", "text": "offboard lost"}]
    finally:
        log.close()
    c = read_log(path)
    assert not c.truncated and c.recovered_messages == 11  # 4 x 2 frames, state, event, /log
    assert [m.log_time_ns - T0_NS for m in c.frames("rx")] == [0, 1, 3, 4]


def test_concurrent_writers_lose_nothing(tmp_path: Path) -> None:
    import threading

    path = tmp_path / "threads.mcap"
    vehicle, companion = Sender(1, 1), Sender(1, 191)
    rx = [vehicle_tick(vehicle, k) for k in range(300)]
    tx = [companion_setpoint(companion, k) for k in range(300)]
    with FlightLogWriter(path) as log:

        def receive() -> None:
            for k, frames in enumerate(rx):
                for frame, msg in frames:
                    log.write_frame("rx", T0_NS + k, frame, msg)

        def control() -> None:
            for k, (frame, msg) in enumerate(tx):
                log.write_frame("tx", T0_NS + k, frame, msg)
                log.write_state(T0_NS + k, {"k": k})

        threads = [threading.Thread(target=receive), threading.Thread(target=control)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    c = read_log(path)
    assert not c.truncated
    assert [m.data for m in c.frames("rx")] == [f for frames in rx for f, _ in frames]
    assert [m.data for m in c.frames("tx")] == [f for f, _ in tx]
    assert [m.value["k"] for m in c.state()] == list(range(300))
