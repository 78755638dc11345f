"""The companion and `sim-vehicle` as separate processes on the realtime clock.

A 10 s hover completes; then, with the companion SIGKILLed mid-hover, the vehicle's own
offboard-loss failsafe takes over and lands it (watched by listening on the port the
vehicle sends to, as a ground station would).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil

from ude_offboard.analysis.report import report_from_log

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Proc:
    """A child process whose output lines are collected by a reader thread."""

    def __init__(self, argv: list[str]) -> None:
        self.p = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.lines.append(line.rstrip())

    def wait_for(self, text: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(text in ln for ln in self.lines):
                return True
            if self.p.poll() is not None and not self._t.is_alive():
                return any(text in ln for ln in self.lines)
            time.sleep(0.05)
        return False

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(5)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        self._t.join(2)


@pytest.fixture
def vehicle_port() -> Iterator[tuple[int, Proc]]:
    port = _free_port()
    sim = Proc([sys.executable, "-m", "sim_vehicle", "--connect", f"udpout:127.0.0.1:{port}",
                "--scenario", "configs/scenarios/hover.toml"])
    try:
        yield port, sim
    finally:
        sim.stop()


def _companion(port: int, log: Path, duration_s: float) -> Proc:
    return Proc([sys.executable, "-m", "ude_offboard.cli", "fly", "--connect",
                 f"udpin:127.0.0.1:{port}", "--mission", "hover", "--output", "attitude",
                 "--duration", str(duration_s), "--log", str(log), "--verbose"])


def test_realtime_hover_between_processes(vehicle_port, tmp_path) -> None:
    port, _sim = vehicle_port
    log = tmp_path / "hover.mcap"
    comp = _companion(port, log, 10.0)
    try:
        assert comp.p.wait(90) == 0, "\n".join(comp.lines[-30:])
    finally:
        comp.stop()
    assert any("mission complete" in ln for ln in comp.lines)
    rep = report_from_log(str(log))
    assert rep.samples > 0.8 * 10 * 200  # ~10 s of hover at the vehicle's 200 Hz
    assert max(rep.rmse_pos_m) < 0.02
    assert rep.setpoint_rate_hz > 150
    assert rep.latency_p99_ms < 50  # a generous bound: this checks the field, not speed


def test_killed_companion_makes_the_vehicle_land(vehicle_port, tmp_path) -> None:
    port, _sim = vehicle_port
    comp = _companion(port, tmp_path / "killed.mcap", 60.0)
    try:
        assert comp.wait_for("stage hover", 60), "\n".join(comp.lines[-30:])
        time.sleep(2.0)
        os.kill(comp.p.pid, signal.SIGKILL)
        comp.p.wait(10)
    finally:
        comp.stop()
    killed_at = time.monotonic()
    # Listen where the vehicle sends to, as a ground station would.
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    modes, landed_state, armed, max_descent, first_failsafe = [], None, True, 0.0, None
    try:
        deadline = killed_at + 25.0
        while time.monotonic() < deadline:
            m = gcs.recv_match(blocking=True, timeout=0.5)
            if m is None:
                continue
            t = m.get_type()
            if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                main, sub = (m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF
                modes.append((main, sub))
                armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                if main != 6 and first_failsafe is None:
                    first_failsafe = time.monotonic() - killed_at
            elif t == "LOCAL_POSITION_NED":
                max_descent = max(max_descent, m.vz)
            elif t == "EXTENDED_SYS_STATE":
                landed_state = m.landed_state
            if landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND and not armed:
                break
    finally:
        gcs.close()
    assert first_failsafe is not None, f"still OFFBOARD: {modes[-3:]}"
    assert first_failsafe < 3.0  # COM_OF_LOSS_T = 1 s after the last setpoint
    assert (4, 6) in modes, f"never AUTO.LAND: {sorted(set(modes))}"
    assert landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND
    assert not armed
    assert max_descent < 1.0


def test_ctrl_c_stops_cleanly(vehicle_port, tmp_path) -> None:
    """SIGINT mid-hover: streaming stops, the vehicle is told to land, the log is whole."""
    from ude_offboard.log import read_log

    port, _ = vehicle_port
    log = tmp_path / "interrupted.mcap"
    comp = _companion(port, log, 60.0)
    try:
        assert comp.wait_for("stage hover", 60), "\n".join(comp.lines[-30:])
        comp.p.send_signal(signal.SIGINT)
        assert comp.p.wait(30) == 0, "\n".join(comp.lines[-30:])
    finally:
        comp.stop()
    assert any("flight finished: stopped" in ln for ln in comp.lines)
    contents = read_log(str(log))
    assert not contents.truncated
    kinds = [e.value["kind"] for e in contents.messages("/ude/events")]
    assert "stop" in kinds
    # The vehicle accepted the land command (MAV_CMD_NAV_LAND = 21)...
    acks = [m.value for m in contents.decoded("rx", "COMMAND_ACK")]
    assert any(a["command"] == 21 and a["result"] == 0 for a in acks)
    # ...and the companion saw it land and disarm before it exited 0 (an honest end).
    texts = [e.value["text"] for e in contents.messages("/ude/events")]
    assert any(t.startswith("touchdown") for t in texts) and "disarmed" in texts
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
    finally:
        gcs.close()
    assert hb is not None
    assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
