"""`ude-offboard import FLIGHT.ulg --into LOG.mcap`: PX4's onboard topics beside the
companion's log, aligned by the vehicle's boot clock (ude_offboard/log/ulog_import.py).

No ULog can be downloaded, so `ULogBuilder` writes real ULog files from the format's spec
(PX4 docs, "ULog File Format": a 16-byte header, then messages of uint16 size + uint8 type:
B flag bits, I info, P parameter, F format, A add_logged_msg, D data, L logging). pyulog,
the reader under test's dependency, reads them back."""

from __future__ import annotations

import json
import math
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from log_testkit import Sender, check_schema

pytest.importorskip("pyulog")

from mcap.reader import make_reader
from mcap.records import Channel, Schema
from mcap.stream_reader import StreamReader

from ude_offboard.cli import main
from ude_offboard.errors import ConfigError, LogError
from ude_offboard.log import FlightLogWriter, read_log
from ude_offboard.log.ulog_import import (
    PX4_POSE_TOPIC,
    import_ulog,
    read_ulog,
)

T0_NS = 1_765_000_000_000_000_000  # the companion's clock at the vehicle's boot (UNIX ns)
LATENCY_NS = 2_000_000  # the link's typical latency

_PACK = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i",
         "uint32_t": "I", "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d",
         "bool": "?", "char": "c"}


class ULogBuilder:
    """Writes a ULog file (version 1) message by message."""

    def __init__(self, t0_us: int = 0) -> None:
        self.out = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", t0_us))
        self._msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))  # no flags, nothing appended
        self.formats: dict[str, list[tuple[str, str]]] = {}
        self.ids: dict[tuple[str, int], int] = {}

    def _msg(self, kind: str, payload: bytes) -> None:
        self.out += struct.pack("<HB", len(payload), ord(kind)) + payload

    def info(self, key: str, value: str) -> None:
        k = f"char[{len(value)}] {key}".encode()
        self._msg("I", bytes([len(k)]) + k + value.encode())

    def param(self, name: str, value: float) -> None:
        k = f"float {name}".encode()
        self._msg("P", bytes([len(k)]) + k + struct.pack("<f", value))

    def format(self, name: str, fields: list[tuple[str, str]]) -> None:
        self.formats[name] = fields
        self._msg("F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode())

    def add(self, name: str, multi_id: int = 0) -> None:
        self.ids[(name, multi_id)] = msg_id = len(self.ids)
        self._msg("A", struct.pack("<BH", multi_id, msg_id) + name.encode())

    def data(self, name: str, values: dict, multi_id: int = 0) -> None:
        fields = list(self.formats[name])
        while fields and fields[-1][1].startswith("_padding"):
            fields.pop()  # PX4's logger does not write the trailing padding
        fmt, flat = "<", []
        for t, n in fields:
            base, _, count = t.partition("[")
            k = int(count[:-1]) if count else 1
            fmt += _PACK[base] * k
            v = values.get(n, [0] * k if k > 1 else 0)
            flat += list(v) if k > 1 else [v]
        self._msg("D", struct.pack("<H", self.ids[(name, multi_id)]) + struct.pack(fmt, *flat))

    def log(self, t_us: int, text: str) -> None:
        self._msg("L", struct.pack("<BQ", ord("6"), t_us) + text.encode())

    def bytes(self) -> bytes:
        return bytes(self.out)


# PX4 v1.16's field layouts (msg/*.msg as the logger writes them), the parts used here.
FORMATS = {
    "vehicle_attitude": [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                         ("float[4]", "q"), ("float[4]", "delta_q_reset"),
                         ("uint8_t", "quat_reset_counter"), ("uint8_t[7]", "_padding0")],
    "vehicle_local_position": [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                               ("float", "x"), ("float", "y"), ("float", "z"),
                               ("float", "vx"), ("float", "vy"), ("float", "vz"),
                               ("bool", "xy_valid"), ("bool", "z_valid"),
                               ("uint8_t[6]", "_padding0")],
    "vehicle_rates_setpoint": [("uint64_t", "timestamp"), ("float", "roll"), ("float", "pitch"),
                               ("float", "yaw"), ("float[3]", "thrust_body"),
                               ("bool", "reset_integral"), ("uint8_t[7]", "_padding0")],
    "actuator_outputs": [("uint64_t", "timestamp"), ("uint32_t", "noutputs"),
                         ("float[16]", "output")],
    "sensor_combined": [("uint64_t", "timestamp"), ("float[3]", "gyro_rad")],
}


def att_q(t_s: float) -> list[float]:
    a = 0.2 * math.sin(t_s)
    return [math.cos(a / 2), math.sin(a / 2), 0.0, 0.0]


def write_ulog(path: Path, t_start_us: int, t_end_us: int) -> dict[str, list[int]]:
    """A PX4-like onboard log: attitude at 250 Hz, local position at 100 Hz, rate setpoint
    (yaw unset: NaN) at 250 Hz, two actuator_outputs instances at 50 Hz, sensor_combined.
    Returns the timestamps written per topic."""
    b = ULogBuilder(t_start_us)
    b.info("sys_name", "PX4")
    b.info("ver_sw_release_str", "v1.16.0")
    b.param("MPC_XY_P", 0.95)
    for name, fields in FORMATS.items():
        b.format(name, fields)
    for name in FORMATS:
        b.add(name)
    b.add("actuator_outputs", multi_id=1)
    b.log(t_start_us, "[commander] Takeoff detected")
    stamps: dict[str, list[int]] = {k: [] for k in ("att", "pos", "rates", "out")}
    for t_us in range(t_start_us, t_end_us, 4000):
        t = t_us * 1e-6
        b.data("vehicle_attitude", {"timestamp": t_us, "timestamp_sample": t_us - 300,
                                    "q": att_q(t)})
        b.data("vehicle_rates_setpoint", {"timestamp": t_us, "roll": 0.1, "pitch": -0.2,
                                          "yaw": math.nan, "thrust_body": [0.0, 0.0, -0.4],
                                          "reset_integral": True})
        stamps["att"].append(t_us)
        stamps["rates"].append(t_us)
        if t_us % 10_000 < 4000:
            b.data("vehicle_local_position", {"timestamp": t_us, "x": math.sin(t),
                                              "y": 0.5 * t, "z": -1.0, "xy_valid": True})
            stamps["pos"].append(t_us)
        if t_us % 20_000 < 4000:
            for inst in (0, 1):
                b.data("actuator_outputs", {"timestamp": t_us, "noutputs": 4,
                                            "output": [1500.0 + inst] * 4 + [0.0] * 12},
                       multi_id=inst)
            stamps["out"].append(t_us)
            b.data("sensor_combined", {"timestamp": t_us, "gyro_rad": [0.0, 0.0, 0.0]})
    path.write_bytes(b.bytes())
    return stamps


def write_companion_log(path: Path, t_end_ms: int) -> list[tuple[int, int]]:
    """A companion log of 200 Hz telemetry received over a link of 2 ms latency with 0.3 ms
    jitter and, every 0.5 s, a 20 ms stall (the frames queue behind it and arrive in a burst).
    Returns (time_boot_ms, log time ns)."""
    vehicle = Sender(1, 1)
    rng = np.random.default_rng(3)
    out = []
    t_ns = 0
    with FlightLogWriter(path, {"run": {"argv": "ude-offboard fly"}},
                         json_metadata={"config": {"controller": "ude"}},
                         clock_ns=lambda: 0) as log:
        for t_ms in range(0, t_end_ms, 5):
            late = LATENCY_NS + int(rng.normal(0.0, 3e5)) + (20_000_000 if t_ms % 500 == 0 else 0)
            t_ns = max(t_ns + 20_000, T0_NS + t_ms * 1_000_000 + late)
            q = att_q(t_ms * 1e-3)
            frame, msg = vehicle.send(vehicle.mav.attitude_quaternion_encode(
                t_ms, *q, 0.0, 0.0, 0.0, [0.0] * 4))
            log.write_frame("rx", t_ns, frame, msg)
            frame, msg = vehicle.send(vehicle.mav.highres_imu_encode(
                t_ms * 1000, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0, 0, 0, 0, 1013.0, 0, 0, 20.0, 7))
            log.write_frame("rx", t_ns, frame, msg)
            log.write_state(t_ns, {"t_s": t_ms * 1e-3, "pos_ned_m": [0.0, 0.0, -1.0]})
            out.append((t_ms, t_ns))
    return out


@pytest.fixture
def flight(tmp_path: Path) -> tuple[Path, Path, dict[str, list[int]], list[tuple[int, int]]]:
    ulg, mcap = tmp_path / "flight.ulg", tmp_path / "flight.mcap"
    frames = write_companion_log(mcap, 10_000)
    stamps = write_ulog(ulg, 2_000_000, 9_000_000)  # PX4 logs 2-9 s of the 10 s
    return ulg, mcap, stamps, frames


def _messages(path: Path) -> dict[str, list[tuple[int, int, int, bytes]]]:
    c = read_log(path)
    return {t: [(m.log_time_ns, m.publish_time_ns, m.sequence, m.data) for m in c.messages(t)]
            for t in c.topics}


def test_import_adds_px4_topics_aligned_with_the_companion_log(flight) -> None:
    ulg, mcap, stamps, frames = flight
    before = _messages(mcap)
    meta_before = read_log(mcap).metadata
    res = import_ulog(ulg, mcap)
    assert res.note == ""
    c = read_log(mcap)
    assert not c.truncated
    # The companion's records are carried over unchanged, metadata too.
    after = _messages(mcap)
    assert {t: v for t, v in after.items() if not t.startswith("/px4/")} == before
    assert {k: v for k, v in c.metadata.items() if k in meta_before} == meta_before
    assert c.metadata["px4_ulog_info"]["sys_name"] == "PX4"
    # The topics asked that the file has, each instance on its own topic; not the others.
    assert set(res.messages) == {"/px4/vehicle_attitude", "/px4/vehicle_local_position",
                                 "/px4/vehicle_rates_setpoint", "/px4/actuator_outputs",
                                 "/px4/actuator_outputs/1", PX4_POSE_TOPIC}
    assert "/px4/sensor_combined" not in c.topics
    att = c.messages("/px4/vehicle_attitude")
    assert [m.value["timestamp"] for m in att] == stamps["att"]
    # Alignment: the offset is the clocks' plus the typical latency, not the stalls'.
    assert abs(res.offset_ns - (T0_NS + LATENCY_NS)) < 200_000
    assert res.alignment_samples == len(frames)
    for m in att:
        assert m.publish_time_ns == m.value["timestamp"] * 1000  # vehicle time, as the frames'
        assert m.log_time_ns == m.publish_time_ns + res.offset_ns
    # PX4's attitude lies under the companion's frame of the same vehicle time, within the
    # link's jitter (but for the frames queued behind a stall).
    by_boot_ms = {m.value["timestamp"] // 1000: m for m in att}
    aq = c.decoded("rx", "ATTITUDE_QUATERNION")
    matched = [(f, by_boot_ms[f.value["time_boot_ms"]]) for f in aq
               if f.value["time_boot_ms"] in by_boot_ms]
    assert len(matched) >= 350  # every 20 ms of the 7 s PX4 logged
    near = [abs(f.log_time_ns - px4.log_time_ns) < 1_500_000 for f, px4 in matched]
    assert sum(near) > 0.9 * len(matched)
    for frame, px4 in matched:
        assert -1_500_000 < frame.log_time_ns - px4.log_time_ns < 21_000_000
        assert px4.value["q"] == pytest.approx([frame.value[k] for k in "q1 q2 q3 q4".split()],
                                               abs=1e-6)
    # Values: lists for arrays, booleans, NaN kept, padding gone; a Foxglove-parsable schema.
    rates = c.messages("/px4/vehicle_rates_setpoint")[0].value
    assert rates["thrust_body"] == pytest.approx([0.0, 0.0, -0.4])
    assert rates["reset_integral"] is True and math.isnan(rates["yaw"])
    assert not any(k.startswith("_padding") for k in c.messages("/px4/vehicle_attitude")[0].value)
    for topic in res.messages:
        check_schema(c.channels[topic].schema)
    assert c.channels["/px4/vehicle_attitude"].schema["properties"]["q"]["maxItems"] == 4
    assert c.messages("/px4/actuator_outputs/1")[0].value["output"][:4] == [1501.0] * 4
    # One pose per local position sample, with the attitude of the same instant.
    poses = c.messages(PX4_POSE_TOPIC)
    assert len(poses) == len(stamps["pos"])
    p = poses[100].value["pose"]
    t = stamps["pos"][100] * 1e-6
    assert p["position"]["x"] == pytest.approx(math.sin(t), abs=1e-6)
    w, x, _, _ = att_q(t)
    assert (p["orientation"]["w"], p["orientation"]["x"]) == pytest.approx((w, x), abs=1e-6)
    # mcap's own reader agrees (summary, message index, log-time order).
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        stats = reader.get_summary().statistics
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=False)]
    assert stats.message_count == c.recovered_messages == len(times)
    assert times == sorted(times)


def test_importing_again_replaces_the_earlier_import_and_out_keeps_the_original(
        flight, tmp_path: Path) -> None:
    ulg, mcap, _, _ = flight
    original = mcap.read_bytes()
    merged = tmp_path / "merged.mcap"
    first = import_ulog(ulg, mcap, out_path=merged)
    assert mcap.read_bytes() == original
    again = import_ulog(ulg, merged)
    assert again.messages == first.messages
    assert read_log(merged).summary == {**read_log(mcap).summary, **first.messages}
    assert not list(tmp_path.glob("*.tmp"))


def test_the_cli_imports_and_reports_in_one_line(flight, capsys) -> None:
    ulg, mcap, _, _ = flight
    assert main(["import", str(ulg), "--into", str(mcap),
                 "--topics", "vehicle_attitude,vehicle_local_position"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "added" in out[0] and "vehicle time +" in out[0]
    assert {t for t in read_log(mcap).topics if t.startswith("/px4/")} == {
        "/px4/vehicle_attitude", "/px4/vehicle_local_position", PX4_POSE_TOPIC}
    # a .ulg needs --into; a .tlog needs --mcap: usage errors, one line each
    assert main(["import", str(ulg)]) == 2
    assert main(["import", str(mcap.with_suffix(".tlog"))]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--into" in err[0] and "--mcap" in err[1]


def test_a_truncated_ulog_is_imported_up_to_its_cut(flight, tmp_path: Path) -> None:
    ulg, mcap, stamps, _ = flight
    data = ulg.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) * 2 // 3 + 5])
    res = import_ulog(cut, mcap)
    assert res.note.startswith("ULog truncated: the message at byte ")
    n = res.messages["/px4/vehicle_attitude"]
    assert len(stamps["att"]) // 2 < n < len(stamps["att"])
    got = [m.value["timestamp"] for m in read_log(mcap).messages("/px4/vehicle_attitude")]
    assert got == stamps["att"][:n]


@pytest.mark.parametrize("make, expected", [
    (lambda d: d[:10], "cut inside its 16-byte header"),
    (lambda d: b"\x89MCAP0\r\n" + d[8:], "expected a ULog file (magic"),
    (lambda d: d[:16 + 43 + 60], "no samples of the topics asked"),  # cut in the definitions
    (lambda d: b"", "found 0 bytes"),
])
def test_bad_or_cut_ulogs_are_one_line_errors(flight, tmp_path: Path, capsys, make,
                                              expected: str) -> None:
    ulg, mcap, _, _ = flight
    original = mcap.read_bytes()
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(make(ulg.read_bytes()))
    with pytest.raises(LogError, match=expected.replace("(", r"\(")):
        import_ulog(bad, mcap)
    assert main(["import", str(bad), "--into", str(mcap)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0] and str(bad) in err[0]
    assert mcap.read_bytes() == original  # the companion's log is untouched


def test_a_ulog_of_another_boot_is_refused(tmp_path: Path) -> None:
    ulg, mcap = tmp_path / "other.ulg", tmp_path / "flight.mcap"
    write_companion_log(mcap, 2000)
    write_ulog(ulg, 50_000_000, 52_000_000)
    with pytest.raises(LogError, match="not the same boot of the vehicle"):
        import_ulog(ulg, mcap)


def test_a_log_without_vehicle_time_cannot_be_aligned(flight, tmp_path: Path) -> None:
    ulg = flight[0]
    empty = tmp_path / "empty.mcap"
    with FlightLogWriter(empty) as log:
        log.write_event(T0_NS, "stage", "nothing received")
    with pytest.raises(LogError, match="no received telemetry with time_boot_ms"):
        import_ulog(ulg, empty)


def test_without_pyulog_the_error_says_what_to_install(flight, monkeypatch, capsys) -> None:
    ulg, mcap, _, _ = flight
    monkeypatch.setitem(sys.modules, "pyulog", None)  # import pyulog now raises ImportError
    with pytest.raises(ConfigError, match=r"pip install 'ude-offboard\[ulog\]'"):
        read_ulog(ulg)
    assert main(["import", str(ulg), "--into", str(mcap)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pyulog" in err[0]


def test_read_ulog_keeps_every_instance_and_the_info(flight) -> None:
    u = read_ulog(flight[0], None)
    names = {(t.name, t.multi_id): len(t) for t in u.topics}
    assert names[("actuator_outputs", 1)] == names[("actuator_outputs", 0)] > 0
    assert ("sensor_combined", 0) in names
    assert u.info["ver_sw_release_str"] == "v1.16.0"
    assert json.dumps(u.info)


@pytest.fixture(scope="module")
def real_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short lockstep Lissajous against the bundled vehicle, logged by the companion."""
    from ude_offboard.flight.simulated import fly_simulated

    log = tmp_path_factory.mktemp("ulog_report") / "flight.mcap"
    res = fly_simulated({"mission": "lissajous", "duration_s": 7.0, "log_path": str(log)},
                        "hover", seed=0, lockstep=True)
    assert res.passed, res.reason
    return log


def _estimate_ulog(path: Path, records: list[dict], pos_key: str, q_key: str) -> None:
    """A ULog whose estimate is a given field of the companion's records, at their times."""
    b = ULogBuilder()
    names = ("vehicle_attitude", "vehicle_local_position")
    for name in names:
        b.format(name, FORMATS[name])  # the definitions section: every format first
    for name in names:
        b.add(name)
    for r in records:
        t_us = round(r["t_s"] * 1e6)
        b.data("vehicle_attitude", {"timestamp": t_us, "q": r[q_key]})
        x, y, z = r[pos_key]
        b.data("vehicle_local_position", {"timestamp": t_us, "x": x, "y": y, "z": z})
    path.write_bytes(b.bytes())


def test_report_scores_px4s_estimate_after_an_import(real_flight: Path, tmp_path: Path,
                                                     capsys) -> None:
    from ude_offboard.analysis.report import report_from_log

    records = read_log(real_flight).state_records()
    companion = report_from_log(str(real_flight))
    assert companion.samples > 300 and companion.rmse_pos_m[0] > 1e-4
    # PX4's estimate = the companion's telemetry: the same report (float32 rounding aside).
    same, same_ulg = tmp_path / "same.mcap", tmp_path / "same.ulg"
    _estimate_ulog(same_ulg, records, "pos_ned_m", "q_wxyz")
    import_ulog(same_ulg, real_flight, out_path=same)
    rep = report_from_log(str(same), estimate="ulog")
    assert rep.window_s == companion.window_s and rep.samples == companion.samples
    assert rep.rmse_pos_m == pytest.approx(companion.rmse_pos_m, abs=1e-6)
    assert rep.rmse_att_vs_qm_deg == pytest.approx(companion.rmse_att_vs_qm_deg, abs=1e-4)
    # PX4's estimate = the reference at each record's vehicle time: no error at all, which
    # holds only if every record met the ULog sample of its own vehicle time.
    ideal, ideal_ulg = tmp_path / "ideal.mcap", tmp_path / "ideal.ulg"
    _estimate_ulog(ideal_ulg, records, "pos_ref_ned_m", "q_m_wxyz")
    import_ulog(ideal_ulg, real_flight, out_path=ideal)
    rep = report_from_log(str(ideal), estimate="ulog")
    assert rep.samples == companion.samples
    assert max(rep.rmse_pos_m) < 1e-6 and max(rep.rmse_att_vs_qm_deg) < 1e-4
    # The command line: the table, and a one-line error for a log without PX4's estimate.
    assert main(["report", str(ideal), "--estimate", "ulog"]) == 0
    assert "position RMSE (m)" in capsys.readouterr().out
    assert main(["report", str(real_flight), "--estimate", "ulog"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no PX4 estimate in the log" in err[0]


def _schema_of_channels(path: Path) -> tuple[list[Schema], dict[str, int]]:
    """Every schema record of the file's data section (the summary repeats them by design),
    and each topic's schema id, read with mcap's own stream reader."""
    data_schemas, topics = [], {}
    with open(path, "rb") as f:
        for r in StreamReader(f).records:
            if isinstance(r, Schema) and r.id not in {s.id for s in data_schemas}:
                data_schemas.append(r)
            elif isinstance(r, Channel):
                topics[r.topic] = r.schema_id
    return data_schemas, topics


def test_the_merged_log_writes_each_schema_once(real_flight: Path, flight, tmp_path: Path
                                                ) -> None:
    ulg, _, _, _ = flight
    merged = tmp_path / "merged.mcap"
    import_ulog(ulg, real_flight, out_path=merged)
    import_ulog(ulg, merged)  # a second import replaces the first's channels, schemas too
    found, topics = _schema_of_channels(merged)
    kinds = [(s.name, s.encoding, s.data) for s in found]
    assert len(kinds) == len(set(kinds)), sorted(s.name for s in found)
    # Channels of one type share one: the companion's (rx and tx HEARTBEAT, both poses),
    # PX4's pose with the companion's, and two instances of one uORB topic.
    assert topics["/mavlink/rx/HEARTBEAT"] == topics["/mavlink/tx/HEARTBEAT"]
    assert topics["/pose/actual"] == topics["/pose/reference"] == topics[PX4_POSE_TOPIC]
    assert topics["/px4/actuator_outputs"] == topics["/px4/actuator_outputs/1"]
    # ... and every schema is in use (none left from the replaced import).
    assert {s.id for s in found} == set(topics.values()) - {0}
