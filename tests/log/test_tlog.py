"""MCAP <-> .tlog (8-byte big-endian UNIX microseconds + raw frame per record)."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import pytest
from log_testkit import T0_NS, Sender, companion_setpoint, vehicle_tick, write_flight
from pymavlink import mavutil

from ude_offboard.errors import LogError
from ude_offboard.log import FlightLogWriter, export_tlog, import_tlog, read_log


def _frames_in_time_order(path: Path) -> list[tuple[int, str, bytes]]:
    c = read_log(path)
    frames = [(m.log_time_ns, d, m.data) for d in ("rx", "tx") for m in c.frames(d)]
    return sorted(frames, key=lambda f: f[0])


def test_export_is_read_by_pymavlink_tlog_reader(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # mavutil switches its global dialect to MAVLink 2 when it meets a v2 frame: undo it after
    monkeypatch.setattr(mavutil, "mavlink", mavutil.mavlink)
    monkeypatch.setattr(mavutil, "current_dialect", mavutil.current_dialect)
    monkeypatch.setenv("MAVLINK20", os.environ.get("MAVLINK20", "1"))
    mcap_path, tlog_path = tmp_path / "f.mcap", tmp_path / "f.tlog"
    write_flight(str(mcap_path), ticks=50)
    n = export_tlog(mcap_path, tlog_path)
    expected = _frames_in_time_order(mcap_path)
    assert n == len(expected) == 50 * 4
    # the file layout itself: timestamp then the exact frame, record after record
    data = tlog_path.read_bytes()
    assert len(data) == sum(8 + len(f) for _, _, f in expected)
    (t_us,) = struct.unpack(">Q", data[:8])
    assert t_us == expected[0][0] // 1000
    assert data[8 : 8 + len(expected[0][2])] == expected[0][2]
    # pymavlink's own tlog reader (what MAVProxy and mavlogdump use) reads it back
    conn = mavutil.mavlink_connection(str(tlog_path))
    try:
        got = []
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            got.append((round(msg._timestamp * 1e6), bytes(msg.get_msgbuf())))
    finally:
        conn.close()
    assert got == [(t // 1000, f) for t, _, f in expected]


def test_import_round_trip_keeps_bytes_times_and_directions(tmp_path: Path) -> None:
    mcap_path, tlog_path, back = tmp_path / "f.mcap", tmp_path / "f.tlog", tmp_path / "b.mcap"
    write_flight(str(mcap_path), ticks=50)
    export_tlog(mcap_path, tlog_path)
    n = import_tlog(tlog_path, back)
    assert n == 200
    original = _frames_in_time_order(mcap_path)
    imported = _frames_in_time_order(back)
    # times keep microsecond resolution; the companion (component 191) is "tx"
    assert imported == [(t // 1000 * 1000, d, f) for t, d, f in original]
    c = read_log(back)
    assert not c.truncated
    assert len(c.decoded("tx", "SET_ATTITUDE_TARGET")) == 50
    assert len(c.decoded("rx", "ATTITUDE_QUATERNION")) == 50
    assert c.metadata["source"] == {"tlog": "f.tlog"}


def test_export_rx_only_and_explicit_tx_sources(tmp_path: Path) -> None:
    vehicle, gcs = Sender(1, 1), Sender(42, 7)
    mcap_path = tmp_path / "f.mcap"
    with FlightLogWriter(mcap_path) as log:
        for k in range(5):
            t = T0_NS + k * 5_000_000
            for frame, msg in vehicle_tick(vehicle, k):
                log.write_frame("rx", t, frame, msg)
            log.write_frame("tx", t + 1, *companion_setpoint(gcs, k))
    rx_tlog = tmp_path / "rx.tlog"
    assert export_tlog(mcap_path, rx_tlog, directions=("rx",)) == 15
    both = tmp_path / "both.tlog"
    export_tlog(mcap_path, both)
    back = tmp_path / "back.mcap"
    import_tlog(both, back, tx_sources=[(42, 7)])
    c = read_log(back)
    assert len(c.frames("tx")) == 5 and len(c.frames("rx")) == 15
    default = tmp_path / "default.mcap"
    import_tlog(both, default)  # 42/7 is neither component 191 nor system 255
    assert len(read_log(default).frames("rx")) == 20


def test_export_of_a_truncated_log_and_bad_paths(tmp_path: Path) -> None:
    mcap_path = tmp_path / "f.mcap"
    write_flight(str(mcap_path), ticks=400, flush_interval_s=0.1)
    data = mcap_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    n = export_tlog(cut, tmp_path / "cut.tlog")
    assert 0 < n < 1600
    with pytest.raises(LogError):
        import_tlog(tmp_path / "missing.tlog", tmp_path / "x.mcap")
    with pytest.raises(LogError):
        export_tlog(mcap_path, tmp_path / "no-dir" / "x.tlog")
