"""`fly --profile ardupilot` against the simulated vehicle in its ArduPilot personality
(`sim-vehicle --stack ardupilot`, docs/px4-compat.md §14) over loopback UDP, in lockstep:
the setpoint parameters (GUID_OPTIONS both ways, ATC_ANGLE_BOOST), the arming delay, a
fail-stop that lands, and what the vehicle does when the stream just stops (GUID_TIMEOUT)."""

from __future__ import annotations

import socket
import threading
import time

import pytest
from udprelay import UdpRelay

from sim_vehicle.endpoint import SimVehicle
from sim_vehicle.vehicle import vehicle_from_config
from ude_offboard.analysis.report import report_from_log
from ude_offboard.config import bundled_config, load_params, scenario_path
from ude_offboard.flight import FlightSpec, fly
from ude_offboard.flight.simulated import LOCKSTEP_STALE_S, fly_simulated
from ude_offboard.log import read_log

pytestmark = pytest.mark.slow
CONFIG = str(bundled_config("ardupilot_sitl_quad"))
GOOD = {"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 0.0}
MSG_ATTITUDE_QUATERNION, TELEMETRY_IDS = 31, {31, 32, 105}  # + LOCAL_POSITION_NED, HIGHRES_IMU


def _hover(tmp_path, name: str, vehicle_params: dict[str, float], **spec: object):
    log = tmp_path / f"{name}.mcap"
    args = {"output": "attitude", "mission": "hover", "duration_s": 6.0, "config_path": CONFIG,
            "preset": "hand", "profile": "ardupilot", "log_path": str(log), **spec}
    res = fly_simulated(args, "hover", stack="ardupilot", vehicle_params=vehicle_params)
    return res, log


def _texts(res, kind: str) -> list[str]:
    return [e["text"] for e in res.events if e["kind"] == kind]


def _overshoot_m(log) -> float:
    """Highest altitude above the 1 m hover while the mission flew."""
    recs = [r for r in read_log(str(log)).state_records() if r["active"]]
    return max(-r["pos_ned_m"][2] for r in recs) - 1.0


def test_flies_after_the_arming_delay_without_overshoot(tmp_path):
    res, log = _hover(tmp_path, "delay", GOOD)
    assert res.passed, (res.reason, res.verdict)
    assert any("arming delay: motors idle for 2 s" in t for t in _texts(res, "state"))
    assert any("GUID_OPTIONS = 8" in t for t in _texts(res, "vehicle"))
    rep = report_from_log(str(log))
    assert max(rep.rmse_pos_m) < 0.05
    # Flying at once (no wait for the idle motors) winds the integrators up on the ground.
    _, log0 = _hover(tmp_path, "no_delay", GOOD, arming_delay_s=0.0)
    assert _overshoot_m(log) < 0.05
    assert _overshoot_m(log0) > max(3.0 * _overshoot_m(log), 0.08), \
        (_overshoot_m(log0), _overshoot_m(log))


@pytest.mark.parametrize(("params", "named"), [
    ({"GUID_OPTIONS": 0.0, "ATC_ANGLE_BOOST": 0.0}, "GUID_OPTIONS = 0"),
    ({"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 1.0}, "ATC_ANGLE_BOOST = 1")])
def test_a_setpoint_parameter_that_changes_the_law_is_refused_before_arming(tmp_path, params,
                                                                             named):
    res, _ = _hover(tmp_path, "refused", params)
    assert not res.passed and res.active_steps == 0
    assert any(named in t and "--set-params" in t for t in _texts(res, "failstop"))
    assert "armed" not in _texts(res, "armed")


def test_set_params_makes_thrust_thrust_and_flies(tmp_path):
    res, log = _hover(tmp_path, "set", {"GUID_OPTIONS": 0.0, "ATC_ANGLE_BOOST": 1.0},
                      set_params=True)
    assert res.passed, (res.reason, res.verdict)
    assert any("GUID_OPTIONS 0 -> 8" in t and "ATC_ANGLE_BOOST 1 -> 0" in t
               for t in _texts(res, "vehicle"))
    assert max(report_from_log(str(log)).rmse_pos_m) < 0.05


def _frames(data: bytes) -> list[tuple[int, bytes]]:
    """The MAVLink 2 frames of a datagram (the vehicle sends a tick's burst in one) with
    their message ids: header 10 bytes, payload, CRC 2, signature 13 if flagged."""
    out, i = [], 0
    while i + 10 <= len(data) and data[i] == 0xFD:
        n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        out.append((data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16, data[i:i + n]))
        i += n
    return out


class Cut(UdpRelay):
    """A relay vehicle <-> companion that, once `armed` and `after` more ATTITUDE_QUATERNION
    frames have passed, drops the vehicle's telemetry (`uplink` False) or everything the
    companion sends (`uplink` True: setpoints and commands no longer arrive)."""

    def __init__(self, companion_port: int, after: int, uplink: bool) -> None:
        self.after, self.uplink = after, uplink
        self.armed = threading.Event()
        self.cut = False
        super().__init__(companion_port)

    def to_vehicle(self, data: bytes) -> list[bytes]:
        return [] if self.cut and self.uplink else [data]

    def to_companion(self, data: bytes) -> list[bytes]:
        kept = b""
        for msgid, frame in _frames(data):
            if self.armed.is_set() and msgid == MSG_ATTITUDE_QUATERNION and not self.cut:
                self.after -= 1
                self.cut = self.after <= 0
            if not (self.cut and not self.uplink and msgid in TELEMETRY_IDS):
                kept += frame
        return [kept] if kept else []


def _cut_flight(tmp_path, uplink: bool):
    """A hover with the link cut 5 s into the mission; with `uplink`, the vehicle's state
    5 s (its time) after the cut, then the flight is stopped; else the flight's own end."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    spec = FlightSpec(connect=f"udpin:127.0.0.1:{port}", mission="hover", duration_s=30.0,
                      output="attitude", config_path=CONFIG, preset="hand", profile="ardupilot",
                      log_path=str(tmp_path / "cut.mcap"), stale_s=LOCKSTEP_STALE_S)
    params = load_params(CONFIG, "hand")
    relay = Cut(port, after=1000, uplink=uplink)  # 5 s of the mission (200 Hz)
    sims: list[SimVehicle] = []
    stop = threading.Event()
    seen: list = []

    def watch() -> None:  # 5 s of vehicle time after the cut: what the vehicle does alone
        while not relay.cut and not stop.is_set():
            time.sleep(0.01)
        t_end = sims[0].snapshot().t_s + 5.0
        while sims[0].snapshot().t_s < t_end and not stop.is_set():
            time.sleep(0.01)
        seen.append(sims[0].snapshot())
        stop.set()

    def start(_link) -> None:
        sim = SimVehicle(f"udpout:127.0.0.1:{relay.port}", scenario=scenario_path("hover"),
                         vehicle=vehicle_from_config(CONFIG), lockstep=True,
                         # With the uplink cut every tick waits this long for a setpoint
                         # that never comes, until GUID_TIMEOUT (3 s) lets it fly itself.
                         lockstep_timeout_s=0.01 if uplink else 0.1, stack="ardupilot",
                         params=GOOD)
        sim.start()
        sims.append(sim)
        if uplink:
            threading.Thread(target=watch, daemon=True).start()

    def status(line: str) -> None:
        if "-> ACTIVE" in line:
            relay.armed.set()

    try:
        res = fly(spec, params, on_link_open=start, session_clock="vehicle", status=status,
                  stop_event=stop)
        snap = seen[0] if seen else sims[0].snapshot()
    finally:
        stop.set()
        for sim in sims:
            sim.stop()
        relay.close()
    return res, snap


def test_a_failstop_lands_the_vehicle(tmp_path):
    res, snap = _cut_flight(tmp_path, uplink=False)
    assert relay_reason(res) and "telemetry stale" in relay_reason(res)
    assert not res.passed
    assert any("hovers armed when the stream stops: landing" in t for t in _texts(res, "stop"))
    assert any(t == "disarmed" for t in _texts(res, "stop")), _texts(res, "stop")
    assert not snap.armed and snap.mode == "LAND" and -snap.pos_ned_m[2] < 0.05


def relay_reason(res) -> str:
    return next((t for t in _texts(res, "failstop")), "")


def test_a_lost_uplink_leaves_the_vehicle_hovering_armed_in_guided_nogps(tmp_path):
    """GUID_TIMEOUT (3 s): with no setpoint arriving ArduPilot levels and holds its altitude,
    armed; it never lands by itself (why the profile's fail-stop commands LAND). The
    companion, still hearing the vehicle, cannot land it either: the flight fails."""
    res, snap = _cut_flight(tmp_path, uplink=True)
    assert snap.armed and snap.mode == "GUIDED_NOGPS", snap
    assert abs(-snap.pos_ned_m[2] - 1.0) < 0.2  # still at the hover's altitude
    assert not res.passed
    assert any("landing not confirmed" in t for t in _texts(res, "stop")), _texts(res, "stop")
