"""The flight stack the simulated vehicle plays (sim_vehicle/flight_stack.py): the Mambo
(PX4 v1.13 rules, the default) or PX4 v1.14+, as measured on v1.16 SITL
(docs/px4-compat.md §4-§6): the version reported, SET_ACTUATOR_CONTROL_TARGET ignored from
1.14 on, the achievable telemetry rate, attitude-setpoint rates as a competing rate
setpoint, and OFFBOARD in the air after one setpoint (MAVSDK's set-then-start)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import autopilot as ap
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.flight_stack import flight_stack, parse_version
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import InitialState, Scenario
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm

V = bundled_params().vehicle
HOVER = V.hover_thrust_n / V.thrust_max_n
DT = 0.005
AIR = Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -1.0), motors_at_hover=True))
AIR_TOML = "configs/scenarios/hover_air.toml"
ACCEPTED, TEMP_REJECTED = 0, 1


def test_stacks_and_versions():
    m = flight_stack()
    assert m.name == "mambo" and m.version == (1, 13, 3) and m.accepts_actuator_target
    assert m.flight_sw_version == (1 << 24) | (13 << 16) | (3 << 8) | 255
    p = flight_stack("px4")
    assert p.version == (1, 16, 0) and not p.accepts_actuator_target
    assert p.telemetry == "px4" and p.tlm_max_hz == 125.0
    assert not flight_stack("px4", "1.14").accepts_actuator_target
    assert flight_stack("px4", "v1.13.3").accepts_actuator_target
    assert parse_version("1.16") == (1, 16, 0)
    for bad in ("", "1", "2.0", "1.x", "1.2.3.4", "1.256", "-1.2"):
        with pytest.raises(ValueError):
            parse_version(bad)
    with pytest.raises(ValueError):
        flight_stack("betaflight")
    with pytest.raises(ValueError):
        flight_stack("mambo", "1.16")
    with pytest.raises(ValueError):
        flight_stack("ardupilot", "1.16")


@pytest.mark.parametrize("stack,version,expected", [
    ("mambo", None, (1, 13, 3)), ("px4", None, (1, 16, 0)), ("px4", "1.14.2", (1, 14, 2))])
def test_autopilot_version_reports_the_stack(lockstep_pair, stack, version, expected):
    _sim, c = lockstep_pair(stack=stack, px4_version=version)
    c.last.pop("AUTOPILOT_VERSION", None)
    assert c.command_and_ack(512, 148.0).result == ACCEPTED
    av = c.last.get("AUTOPILOT_VERSION") or c.wait_type("AUTOPILOT_VERSION")
    v = av.flight_sw_version
    assert (v >> 24, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF) == (*expected, 255)


def _actuator(c, thrust: float = 0.0) -> None:
    c.send(mavlink2.MAVLink_set_actuator_control_target_message(
        0, 0, 1, 1, [0.0, 0.0, 0.0, thrust, 0.0, 0.0, 0.0, 0.0]))


def test_px4_from_1_14_ignores_actuator_targets_entirely(lockstep_pair):
    """Measured on v1.16: no reply, not an offboard signal: OFFBOARD is accepted on the
    ground, every arm TEMPORARILY_REJECTED."""
    sim, c = lockstep_pair(stack="px4", lockstep_timeout_s=0.05)
    assert c.command_and_ack(176, 1.0, 6.0, 0.0, stream=False).result == ACCEPTED
    c.messages.clear()
    for _ in range(20):
        c.next_tick()
        _actuator(c)
    c.next_tick()
    assert c.command_and_ack(400, 1.0, stream=False).result == TEMP_REJECTED
    k = sim.counters()
    assert k["setpoints_accepted"] == k["setpoints_rejected"] == 0
    assert k["rx_ignored"] >= 20 and not sim.snapshot().armed
    # Nothing answered them: the only STATUSTEXTs are about the mode and the arm request.
    texts = [m.text for m in c.messages if m.get_type() == "STATUSTEXT"]
    assert not any("setpoint" in t for t in texts)


@pytest.mark.parametrize("stack,version", [("mambo", None), ("px4", "1.13")])
def test_actuator_targets_accepted_below_1_14(lockstep_pair, stack, version):
    sim, c = lockstep_pair(stack=stack, px4_version=version)
    assert c.command_and_ack(176, 1.0, 6.0, 0.0, stream=False).result == ACCEPTED
    c.next_tick()
    _actuator(c)
    c.next_tick()
    assert c.command_and_ack(400, 1.0, stream=False).result == ACCEPTED
    assert sim.counters()["setpoints_accepted"] == 1


def _stamps(c, name: str, ticks: int) -> int:
    """How many `name` messages the vehicle stamped within `ticks` consecutive ticks (5 ms)."""
    c.messages.clear()
    got = c.fly(ticks + 20)
    t0 = got[5].time_boot_ms
    t1 = t0 + ticks * 5
    return sum(1 for m in c.messages if m.get_type() == name and t0 <= m.time_boot_ms < t1)


@pytest.mark.parametrize("stack,hz", [("mambo", 200), ("px4", 125)])
def test_achievable_telemetry_rate_is_the_stacks(lockstep_pair, stack, hz):
    """A client asking 200 Hz gets ~125 Hz on PX4 SITL's onboard link; the Mambo 200 Hz."""
    _sim, c = lockstep_pair(stack=stack)
    for mid in (105, 32, 31):
        assert c.command_and_ack(511, float(mid), 5000.0).result == ACCEPTED
    assert _stamps(c, "ATTITUDE_QUATERNION", 400) == 2 * hz
    assert _stamps(c, "LOCAL_POSITION_NED", 400) == 2 * hz
    c.messages.clear()
    assert c.command_and_ack(510, 31.0).result == ACCEPTED
    mi = next(m for m in c.messages if m.get_type() == "MESSAGE_INTERVAL")
    assert mi.interval_us == round(1e6 / hz)


def test_telemetry_cap_is_a_parameter(lockstep_pair):
    sim, c = lockstep_pair(params={"SIM_TLM_MAX_HZ": 50.0})  # Mambo, every tick asked
    assert _stamps(c, "ATTITUDE_QUATERNION", 400) == 100
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"SIM_TLM_MAX_HZ", 0.0, 9))
    c.fly(5)
    assert sim.get_param("SIM_TLM_MAX_HZ") == 0.0
    assert _stamps(c, "ATTITUDE_QUATERNION", 400) == 400


class Rig:
    def __init__(self, stack: str, **params: float) -> None:
        self.plant = Plant(V, AIR)
        self.ap = Autopilot(V, params, stack=flight_stack(stack))
        self.ap.start_in_air()
        self.k = 0

    def step(self, mask: int, q=qm.IDENTITY, rates=(0.0, 0.0, 0.0)) -> None:
        t = self.k * DT
        assert self.ap.on_attitude_target(t, mask, q, rates, HOVER).accepted
        out = self.ap.update(t, DT, self.plant.sensors(), self.plant.landed, self.plant.held)
        self.plant.step(DT, out.thrust_n, out.torque_frd_nm)
        self.k += 1


def _sine_rms_deg(stack: str, with_rates: bool) -> tuple[float, int]:
    """RMS attitude error tracking a 10 deg, 1 Hz roll sine, its rates sent or not."""
    r = Rig(stack)
    for _ in range(10):
        r.step(7)
    assert r.ap.set_mode(r.k * DT, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
    amp, w = math.radians(10.0), 2 * math.pi
    e2 = []
    for _ in range(400):
        t = r.k * DT
        q = qm.from_euler_zyx(amp * math.sin(w * t), 0.0, 0.0)
        r.step(0 if with_rates else 7, q, (amp * w * math.cos(w * t), 0.0, 0.0))
        e2.append(qm.angle_between(r.plant.truth.q_wxyz, q) ** 2)
    return math.degrees(math.sqrt(sum(e2[100:]) / len(e2[100:]))), r.ap.rate_race.wins


def test_px4_attitude_setpoint_rates_compete_instead_of_feeding_forward():
    """docs/px4-compat.md §5: with the body-rate bits clear, PX4 v1.16 publishes the rates as
    a rate setpoint of their own; 13 % of the rate-loop cycles fly them raw. They are no
    feed-forward: sending the sine's own rates barely helps (the Mambo's error drops 10x)."""
    px4_rates, wins = _sine_rms_deg("px4", True)
    px4_none, no_wins = _sine_rms_deg("px4", False)
    mambo_rates, mambo_wins = _sine_rms_deg("mambo", True)
    mambo_none, _ = _sine_rms_deg("mambo", False)
    assert wins == round(0.13 * 400) and no_wins == mambo_wins == 0  # type_mask 7: none
    assert mambo_rates < 0.2 * mambo_none
    assert px4_rates > 0.8 * px4_none


def test_competing_rate_cycles_fly_the_raw_rates():
    """A won cycle flies the setpoint's rates even against the attitude: a level attitude
    with a 2 rad/s roll rate turns the vehicle only on those cycles (and on the Mambo,
    where they are feed-forward, on every cycle)."""
    for stack, share, min_rate in (("px4", 1.0, 1.5), ("px4", 0.0, None), ("mambo", 0.13, 1.0)):
        r = Rig(stack, SIM_OF_RATE_SHR=share)
        r.step(7)
        assert r.ap.set_mode(r.k * DT, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
        peak = 0.0
        for _ in range(40):
            r.step(0, rates=(2.0, 0.0, 0.0))
            peak = max(peak, r.plant.truth.omega_frd_rad_s[0])
        if min_rate is None:
            assert peak < 0.05, (stack, share, peak)
        else:
            assert peak > min_rate, (stack, share, peak)


def test_offboard_in_air_one_setpoint_then_mode_on_the_wire(lockstep_pair):
    """MAVSDK's offboard.set_attitude() followed at once by offboard.start(): ACCEPTED."""
    sim, c = lockstep_pair(scenario=AIR_TOML)
    c.next_tick()
    c.setpoint(thrust=HOVER)
    assert c.command_and_ack(176, 1.0, 6.0, 0.0).result == ACCEPTED
    c.fly(20)
    assert sim.snapshot().mode == "OFFBOARD"
