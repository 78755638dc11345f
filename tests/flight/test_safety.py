"""Honest verdicts and a supervised, authenticated link, flown against the simulated vehicle
over loopback UDP in lockstep.

- A flight pushed into the ground mid-mission is "failed" (exit 4), in the result, the log
  and the report.
- Spoofed telemetry and HEARTBEATs from another process (same sysid, another address) change
  nothing: the flight passes and they are counted.
- Telemetry decimated to 50 Hz mid-flight: the flight carries on (20 ms steps are stable
  now) or fail-stops cleanly; the vehicle never crashes.
- A lockstep log's time span is the simulated flight's, whatever the wall time it took.
"""

from __future__ import annotations

import dataclasses
import itertools
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.disturbances import Injection
from ude_offboard.analysis.report import report_from_log
from ude_offboard.cli import main
from ude_offboard.flight.simulated import fly_simulated, scenario
from ude_offboard.log import read_log

pytestmark = pytest.mark.slow


def test_a_flight_pushed_into_the_ground_fails(tmp_path) -> None:
    """1.2 N down from 12 s on (the Mambo's whole thrust range): it lands hard mid-mission."""
    push = Injection(kind="force", value=(0.0, 0.0, 1.2), start_s=12.0, end_s=14.0)
    sc = scenario("hover")
    sc = dataclasses.replace(sc, injections=(*sc.injections, push))
    log = tmp_path / "pushed.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 10.0, "output": "actuator",
                         "log_path": str(log)}, sc, lockstep=True)
    assert res.verdict is not None and not res.verdict.passed
    assert "unplanned ground contact" in res.verdict.reasons
    assert res.verdict.ground_contacts >= 1
    rep = report_from_log(str(log))
    assert rep.verdict["verdict"] == "failed"
    assert "unplanned ground contact" in rep.verdict["reasons"]
    contents = read_log(str(log))
    assert contents.metadata_json("verdict")["passed"] is False
    assert any(e["kind"] == "ground_contact" for e in contents.events())


def test_demo_exit_code_of_a_failed_flight_is_4(tmp_path) -> None:
    """The same push from the CLI: a scenario file with the injection, exit 4, "failed"."""
    src = scenario("hover").source
    text = open(src, encoding="utf-8").read() + (
        '\n[[injection]]\nkind = "force"\nvalue = [0.0, 0.0, 1.2]\nstart_s = 12.0\n'
        'end_s = 14.0\n')
    path = tmp_path / "pushed.toml"
    path.write_text(text, encoding="utf-8")
    code = main(["demo", "--mission", "hover", "--duration", "10", "--scenario", str(path),
                 "--log", str(tmp_path / "d.mcap")])
    assert code == 4


def test_the_verdict_passes_a_clean_flight(tmp_path) -> None:
    log = tmp_path / "clean.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 6.0, "output": "actuator",
                         "log_path": str(log)}, "hover", lockstep=True)
    assert res.passed, res.verdict
    assert report_from_log(str(log)).verdict["verdict"] == "passed"


class Spoofer:
    """A third process on the network: forged telemetry, a POSCTL HEARTBEAT and a request for
    setpoints, sent to the companion's port from its own address, with the vehicle's sysid."""

    def __init__(self, companion_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.dest = ("127.0.0.1", companion_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink2.MAVLink(None)
        self.sent = 0
        self.received = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _frames(self, k: int) -> list[bytes]:
        m = self.mav
        return [bytes(x.pack(m)) for x in (
            m.local_position_ned_encode(1000 + k, 11.7, 0.0, -1.0, 0.0, 0.0, 0.0),
            m.attitude_quaternion_encode(1000 + k, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            m.heartbeat_encode(2, 12, 1 | 128, 3 << 16, 4, 3),  # POSCTL, armed
        )]

    def _run(self) -> None:
        # Before the vehicle is up: HEARTBEATs of an autopilot with another sysid (42), which
        # `--vehicle-sysid` (default 1) keeps from capturing the session. Then, once the
        # vehicle has been found, forgeries with its own sysid from this other address.
        other = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end and not self._stop.is_set():
            self.sock.sendto(bytes(other.heartbeat_encode(2, 12, 1, 3 << 16, 3, 3).pack(other)),
                             self.dest)
            self.sent += 1
            time.sleep(0.01)
        k = 0
        while not self._stop.is_set():
            for f in self._frames(k):
                self.sock.sendto(f, self.dest)
                self.sent += 1
            k += 1
            try:
                while True:
                    data = self.sock.recv(4096)
                    for m in self.parser.parse_buffer(data) or []:
                        # A companion HEARTBEAT before the vehicle was found carries nothing;
                        # any setpoint or command reaching this address would.
                        if m.get_type() != "HEARTBEAT":
                            self.received += 1
            except (TimeoutError, BlockingIOError):
                pass

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.sock.close()


def test_spoofed_telemetry_and_heartbeats_from_another_address_change_nothing(tmp_path,
                                                                              monkeypatch
                                                                              ) -> None:
    import ude_offboard.flight.simulated as simulated

    spoofers: list[Spoofer] = []
    real_free_port = simulated._free_udp_port

    def port_and_spoofer() -> int:
        port = real_free_port()
        spoofers.append(Spoofer(port))
        return port

    monkeypatch.setattr(simulated, "_free_udp_port", port_and_spoofer)
    log = tmp_path / "spoofed.mcap"
    try:
        res = fly_simulated({"mission": "hover", "duration_s": 6.0, "output": "actuator",
                             "log_path": str(log)}, "hover", lockstep=True)
    finally:
        for s in spoofers:
            s.close()
    spoof = spoofers[0]
    assert spoof.sent > 100
    assert res.passed, res.verdict
    assert spoof.received == 0  # not one setpoint or command reached it
    summary = [e["text"] for e in res.events if e["text"].startswith("control loop:")]
    dropped = int(summary[0].split("dropped ")[1].split(" ")[0])
    assert dropped > 0
    rep = report_from_log(str(log))
    assert max(rep.rmse_pos_m) < 0.01  # 11.7 m of forged position never reached the loop


def test_telemetry_cut_to_50_hz_mid_flight(tmp_path, monkeypatch) -> None:
    """A ground station asks the vehicle for 50 Hz telemetry 6 s into the flight (its thread
    runs on the wall clock: checked from 14 s on, 8 simulated seconds of margin)."""
    from sim_vehicle.endpoint import SimVehicle

    sims: list[SimVehicle] = []
    real_start = SimVehicle.start

    def start(self):
        sims.append(self)
        return real_start(self)

    monkeypatch.setattr(SimVehicle, "start", start)
    done = threading.Event()

    def decimate() -> None:
        while not sims and not done.is_set():
            time.sleep(0.01)
        sim = sims[0]
        sim.wait_until(lambda s: s.t_s > 6.0, timeout_s=60.0)
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        host, port = sim.local_address
        for mid in (mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                    mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU):
            msg = mav.command_long_encode(1, 1, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                          mid, 20000, 0, 0, 0, 0, 0)
            gcs.sendto(bytes(msg.pack(mav)), (host, port))
        gcs.close()

    t = threading.Thread(target=decimate, daemon=True)
    t.start()
    log = tmp_path / "decimated.mcap"
    try:
        res = fly_simulated({"mission": "lissajous", "duration_s": 16.0, "output": "actuator",
                             "log_path": str(log)}, "case2_wind", lockstep=True)
    finally:
        done.set()
        t.join(5)
    snap = sims[0].snapshot()
    records = read_log(str(log)).state_records()
    late = [r["t_s"] for r in records if r["active"] and r["t_s"] > 14.0]
    gaps = [b - a for a, b in itertools.pairwise(late)]
    assert gaps and min(gaps) > 0.015  # the vehicle did slow down to 50 Hz
    # Completes (tracking at 50 Hz) or stops cleanly: never a crash.
    assert res.completed or res.reason.startswith("fail-stop")
    assert not (sims[0].plant.touchdown and sims[0].plant.touchdown.hard)
    assert snap.landed or snap.pos_ned_m[2] < -0.3
    if res.completed:
        assert res.passed, res.verdict


def test_a_lockstep_log_spans_the_simulated_flight(tmp_path) -> None:
    log = tmp_path / "span.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 6.0, "output": "actuator",
                         "log_path": str(log)}, "hover", lockstep=True)
    assert res.completed
    contents = read_log(str(log))
    times = [m.log_time_ns for m in contents.messages("/mavlink/raw/rx")]
    records = contents.state_records()
    span_s = (max(times) - min(times)) * 1e-9
    sim_span_s = records[-1]["t_s"] - records[0]["t_s"]
    assert span_s == pytest.approx(sim_span_s, abs=0.05)
