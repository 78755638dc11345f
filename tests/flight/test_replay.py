"""replay --rerun reproduces every logged command; a cut log still reports and replays."""

from __future__ import annotations

import random

import pytest

from ude_offboard.analysis.report import report_from_log
from ude_offboard.cli import main
from ude_offboard.flight.replay import rerun
from ude_offboard.log import read_log


@pytest.mark.parametrize("fixture", ["case2_actuator", "case2_attitude"])
def test_rerun_reproduces_every_command(fixture: str, request) -> None:
    log, res, _ = request.getfixturevalue(fixture)
    out = rerun(str(log))
    assert out.ok, out.mismatches
    assert out.compared == res.active_steps
    assert out.frames_compared == out.compared  # every active step sent a setpoint


def test_rerun_detects_a_changed_controller(case2_actuator, tmp_path) -> None:
    """Rewrite the log's config with another gain: the rerun must disagree (exit 1)."""
    from ude_offboard.log import FlightLogWriter

    log, _, _ = case2_actuator
    contents = read_log(str(log))
    config = contents.metadata_json("config")
    config["attitude"]["c2"] = [x * 1.01 for x in config["attitude"]["c2"]]
    forged = tmp_path / "forged.mcap"
    with FlightLogWriter(str(forged), json_metadata={
        "config": config, "flight": contents.metadata_json("flight")}) as w:
        for m in contents.messages("/mavlink/raw/rx"):
            w.write_frame("rx", m.log_time_ns, m.data)
        for m in contents.messages("/mavlink/raw/tx"):
            w.write_frame("tx", m.log_time_ns, m.data)
        for m in contents.messages("/ude/state"):
            w.write_state(m.log_time_ns, m.value)
    out = rerun(str(forged))
    assert not out.ok and out.mismatch_count > 0
    assert main(["replay", str(forged), "--rerun"]) == 1


def test_cut_log_still_reports_and_replays(case2_actuator, tmp_path, capsys) -> None:
    log, _, _ = case2_actuator
    data = log.read_bytes()
    rng = random.Random(7)
    # Past the metadata, so the controller can be rebuilt; then any byte at all.
    for cut in sorted(rng.randrange(len(data) // 4, len(data) - 1) for _ in range(3)):
        part = tmp_path / f"cut_{cut}.mcap"
        part.write_bytes(data[:cut])
        rep = report_from_log(str(part))
        assert "recovered" in rep.recovered_note
        assert rep.samples > 0
        out = rerun(str(part))
        assert out.truncated and out.recovered_messages > 0
        assert out.ok, out.mismatches
        assert main(["replay", str(part), "--rerun"]) == 0
        printed = capsys.readouterr().out
        assert "log truncated: recovered" in printed
        assert main(["report", str(part)]) == 0
        assert "recovered" in capsys.readouterr().out


def test_resend_to_a_ground_station_gives_the_exact_frames(case2_actuator) -> None:
    """`replay --to`: the vehicle's frames, byte for byte, in order, at the recorded pace."""
    import socket
    import threading
    import time

    from ude_offboard.flight.replay import resend

    log, _, _ = case2_actuator
    frames = [m.data for m in read_log(str(log)).frames("rx")]
    span_s = 1e-9 * (read_log(str(log)).frames("rx")[-1].log_time_ns
                     - read_log(str(log)).frames("rx")[0].log_time_ns)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
    rx.settimeout(2.0)
    got: list[bytes] = []

    def receive() -> None:
        try:
            while len(got) < len(frames):
                got.append(rx.recv(65536))
        except TimeoutError:
            pass

    t = threading.Thread(target=receive)
    t.start()
    speed = 40.0
    t0 = time.monotonic()
    sent = resend(str(log), f"udpout:127.0.0.1:{rx.getsockname()[1]}", speed=speed)
    elapsed = time.monotonic() - t0
    t.join(10)
    rx.close()
    assert sent == len(frames)
    assert b"".join(got) == b"".join(frames)
    assert elapsed >= 0.9 * span_s / speed  # paced, not dumped


def test_export_to_tlog_and_back(case2_attitude, tmp_path) -> None:
    """`export --tlog` is read by pymavlink as a tlog; `import` gives back the same frames."""
    from pymavlink import mavutil

    log, _, _ = case2_attitude
    tlog = tmp_path / "flight.tlog"
    assert main(["export", str(log), "--tlog", str(tlog)]) == 0
    contents = read_log(str(log))
    n_frames = len(contents.frames("rx")) + len(contents.frames("tx"))
    reader = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    n_read = 0
    types = set()
    while (m := reader.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            n_read += 1
            types.add(m.get_type())
    reader.close()
    assert n_read == n_frames
    assert {"ATTITUDE_QUATERNION", "SET_ATTITUDE_TARGET", "HEARTBEAT"} <= types
    back = tmp_path / "back.mcap"
    assert main(["import", str(tlog), "--mcap", str(back)]) == 0
    again = read_log(str(back))
    assert [m.data for m in again.frames("rx")] == [m.data for m in contents.frames("rx")]
    assert [m.data for m in again.frames("tx")] == [m.data for m in contents.frames("tx")]
