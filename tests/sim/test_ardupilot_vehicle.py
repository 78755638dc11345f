"""The ArduPilot personality (`--stack ardupilot`, sim_vehicle/ardupilot.py,
docs/px4-compat.md §14): ArduCopter 4.6.3's identity, modes, parameters, arming delay,
GUID_OPTIONS thrust or climb rate, angle boost, GUID_TIMEOUT hold, LAND and the telemetry it
never sends, over real loopback UDP with pymavlink and, for the control rules, with the pure
autopilot flying the plant."""

from __future__ import annotations

import itertools
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.ardupilot import GUIDED, GUIDED_NOGPS, LAND, STABILIZE, CopterAutopilot
from sim_vehicle.copter_attitude import angle_boost, sqrt_controller
from sim_vehicle.copter_params import climb_rate_m_s
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import InitialState, Scenario
from sim_vehicle.vehicle import vehicle_from_config
from ude_offboard.control import quaternion as qm

V = vehicle_from_config("ardupilot_sitl_quad")
HOVER = V.hover_thrust_n / V.thrust_max_n
DT = 0.005
AIR = Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -2.0), motors_at_hover=True))
ACCEPTED, DENIED, UNSUPPORTED, FAILED = 0, 2, 3, 4
THRUST = {"GUID_OPTIONS": 8, "ATC_ANGLE_BOOST": 0}  # what the companion needs


def roll_q(deg: float) -> tuple[float, float, float, float]:
    return qm.from_euler_zyx(math.radians(deg), 0.0, 0.0)


class Flight:
    """The pure CopterAutopilot flying the plant at 200 Hz (no sockets)."""

    def __init__(self, params=None, scenario: Scenario | None = None, in_air=False) -> None:
        self.ap = CopterAutopilot(V, params)
        self.plant = Plant(V, scenario or Scenario(), seed=0)
        self.t = 0.0
        self.outs: list = []
        if in_air:
            self.ap.start_in_air()

    def run(self, seconds: float, setpoint=None) -> None:
        """`setpoint(t)` -> (type_mask, q, rates, thrust) or None (nothing sent)."""
        for _ in range(round(seconds / DT)):
            if setpoint is not None and (sp := setpoint(self.t)) is not None:
                self.ap.on_attitude_target(self.t, *sp)
            out = self.ap.update(self.t, DT, self.plant.sensors(), self.plant.landed,
                                 self.plant.held)
            self.plant.step(DT, out.thrust_n, out.torque_frd_nm)
            self.outs.append((self.t, out))
            self.t += DT

    @property
    def z(self) -> float:
        return self.plant.truth.pos_ned_m[2]

    @property
    def roll_deg(self) -> float:
        return math.degrees(qm.to_euler_zyx(self.plant.truth.q_wxyz)[0])


# ---- the pure rules ----

def test_climb_rate_mapping_is_copters():
    assert climb_rate_m_s(0.5, 250.0, 150.0) == 0.0
    assert climb_rate_m_s(1.0, 250.0, 150.0) == pytest.approx(2.5)
    assert climb_rate_m_s(0.0, 250.0, 150.0) == pytest.approx(-1.5)
    assert climb_rate_m_s(0.75, 250.0, 150.0) == pytest.approx(1.25)
    assert climb_rate_m_s(7.0, 250.0, 150.0) == pytest.approx(2.5)  # clamped to 0..1


def test_sqrt_controller_is_linear_then_square_root_and_never_overshoots():
    p, a, dt = 4.5, 9.6, DT
    linear = a / p**2
    # dt 0: no last-step limit.
    assert sqrt_controller(0.5 * linear, p, a, 0.0) == pytest.approx(0.5 * linear * p)
    e = 4.0 * linear
    assert sqrt_controller(e, p, a, 0.0) == pytest.approx(math.sqrt(2 * a * (e - linear / 2)))
    assert sqrt_controller(-e, p, a, 0.0) == -sqrt_controller(e, p, a, 0.0)
    assert sqrt_controller(1e-4, p, a, dt) <= 1e-4 / dt + 1e-12


def test_angle_boost_divides_by_cos_tilt_clamped():
    assert angle_boost(0.4, roll_q(0.0)) == pytest.approx(0.4)
    assert angle_boost(0.4, roll_q(30.0)) == pytest.approx(0.4 / math.cos(math.radians(30)))
    # Beyond 84 deg the boost is faded out (10 cos(tilt) < 1) and the divisor clamped at 0.1.
    c = math.cos(math.radians(88.0))
    assert angle_boost(0.4, roll_q(88.0)) == pytest.approx(0.4 * 10.0 * c / 0.1)
    assert angle_boost(0.4, roll_q(90.0)) == pytest.approx(0.0, abs=1e-9)


def test_boot_mode_modes_and_arming_rules():
    ap = CopterAutopilot(V)
    assert (ap.custom_mode, ap.mode_name, ap.armed, ap.landed) == (STABILIZE, "STABILIZE",
                                                                   False, True)
    assert ap.set_mode(0.0, 5) == FAILED  # LOITER: a Copter mode, not modelled
    assert ap.set_mode(0.0, 8) == DENIED  # no such mode number
    assert ap.set_mode(0.0, LAND) == ACCEPTED and ap.arm(0.0, True) == FAILED  # not armable
    assert ap.set_mode(0.0, GUIDED) == ACCEPTED and ap.mode_name == "GUIDED"
    assert ap.set_mode(0.0, GUIDED_NOGPS) == ACCEPTED and ap.custom_mode == 20
    assert ap.arm(0.0, True) == ACCEPTED and ap.armed  # no setpoint stream needed
    assert ap.land(0.1) == ACCEPTED and ap.mode_name == "LAND"


def test_setpoint_rules():
    ap = CopterAutopilot(V, THRUST)
    # Outside a guided mode: valid, counted (it ends a lockstep tick), not flown.
    assert ap.on_attitude_target(0.0, 0, roll_q(10.0), (0.0, 0.0, 0.0), 0.6).accepted
    assert ap.setpoints_outside_guided == 1 and ap.sp_value == 0.5
    ap.set_mode(0.0, GUIDED_NOGPS)
    assert ap.on_attitude_target(0.1, 0, roll_q(10.0), (0.1, 0.2, 0.3), 0.6).accepted
    assert ap.sp_rates == (0.1, 0.2, 0.3) and ap.sp_use_thrust and ap.sp_value == 0.6
    # Some rates ignored but not all, the throttle ignored, a non-unit quaternion: refused,
    # and Copter re-initializes guided: level, climb rate 0.
    for mask, q in ((1, roll_q(10.0)), (64, roll_q(10.0)), (0, (0.9, 0.0, 0.0, 0.0))):
        assert not ap.on_attitude_target(0.2, mask, q, (0.0, 0.0, 0.0), 0.6).accepted
        assert ap.sp_q == pytest.approx((1.0, 0.0, 0.0, 0.0)) and not ap.sp_use_thrust
        ap.on_attitude_target(0.2, 0, roll_q(10.0), (0.0, 0.0, 0.0), 0.6)
    assert not ap.on_attitude_target(0.3, 7, roll_q(1.0), (0, 0, 0), math.nan).accepted
    assert ap.on_attitude_target(0.4, 128, roll_q(1.0), (0.0, 0.0, 0.5), 0.6).accepted
    assert ap.sp_q is None  # attitude ignored: the rates alone


def test_arming_delay_holds_the_motors_whatever_the_setpoint():
    f = Flight(THRUST)
    f.ap.set_mode(0.0, GUIDED_NOGPS)
    assert f.ap.arm(0.0, True) == ACCEPTED
    f.run(4.0, lambda t: (7, (1.0, 0.0, 0.0, 0.0), (0, 0, 0), 1.2 * HOVER))
    first_thrust = next(t for t, o in f.outs if o.thrust_n > 0.0)
    # 2 s shut down (ARMING_DELAY_SEC), then MOT_SPOOL_TIME (0.5 s) of spool-up.
    assert 2.5 - 2 * DT <= first_thrust <= 2.5 + 2 * DT
    assert all(o.torque_frd_nm == (0.0, 0.0, 0.0) for t, o in f.outs if t < 2.0)
    assert not f.ap.landed and f.z < -0.5  # then it flew


def test_zero_thrust_keeps_it_landed_after_the_delay():
    f = Flight(THRUST)
    f.ap.set_mode(0.0, GUIDED_NOGPS)
    f.ap.arm(0.0, True)
    f.run(5.0, lambda t: (7, (1.0, 0.0, 0.0, 0.0), (0, 0, 0), 0.0))
    assert f.ap.landed and f.ap.armed and max(o.thrust_n for _, o in f.outs) == 0.0


def test_thrust_as_thrust_is_throttle_times_thrust_max():
    f = Flight(THRUST, AIR, in_air=True)
    f.run(0.1, lambda t: (7, (1.0, 0.0, 0.0, 0.0), (0, 0, 0), 0.3))
    assert f.outs[-1][1].thrust_n == pytest.approx(0.3 * V.thrust_max_n)
    f.run(0.2, lambda t: (7, (1.0, 0.0, 0.0, 0.0), (0, 0, 0), HOVER))
    vz0 = f.plant.truth.vel_ned_m_s[2]
    f.run(1.0, lambda t: (7, (1.0, 0.0, 0.0, 0.0), (0, 0, 0), HOVER))
    # m g / thrust_max: no vertical acceleration, no altitude controller pulling it back.
    assert f.plant.truth.vel_ned_m_s[2] == pytest.approx(vz0, abs=0.02) and vz0 > 0.1


def test_without_bit_3_thrust_is_a_climb_rate_and_half_holds_altitude():
    f = Flight({"ATC_ANGLE_BOOST": 0}, AIR, in_air=True)
    level = (7, (1.0, 0.0, 0.0, 0.0), (0, 0, 0))
    f.run(3.0, lambda t: (*level, 0.5))
    z0 = f.z
    f.run(3.0, lambda t: (*level, 0.5))
    assert abs(f.z - z0) < 0.05 and abs(z0 + 2.0) < 0.1  # held, near where it started
    f.run(3.0, lambda t: (*level, 0.7))  # 0.7: (0.7 - 0.5) x 2 x 2.5 m/s = 1 m/s up
    assert -f.plant.truth.vel_ned_m_s[2] == pytest.approx(1.0, abs=0.1)
    # The same 0.7 with bit 3 is 0.7 x 79.7 N: a 1.9x-hover climb, far faster.
    g = Flight(THRUST, AIR, in_air=True)
    g.run(1.0, lambda t: (*level, 0.7))
    assert -g.plant.truth.vel_ned_m_s[2] > 5.0


def test_angle_boost_divides_the_thrust_by_cos_tilt_in_flight():
    outs = {}
    for boost in (0, 1):
        f = Flight({"GUID_OPTIONS": 8, "ATC_ANGLE_BOOST": boost}, AIR, in_air=True)
        f.run(1.5, lambda t: (7, roll_q(20.0), (0, 0, 0), 0.4))
        outs[boost] = (f.outs[-1][1].thrust_n, f.roll_deg)
    assert outs[0][0] == pytest.approx(0.4 * V.thrust_max_n)
    assert outs[1][1] == pytest.approx(20.0, abs=0.5)
    assert outs[1][0] == pytest.approx(outs[0][0] / math.cos(math.radians(outs[1][1])),
                                       rel=2e-3)


def test_guid_timeout_levels_and_holds_altitude_armed_and_never_lands():
    f = Flight(THRUST, AIR, in_air=True)
    f.run(2.0, lambda t: (7, roll_q(8.0), (0, 0, 0), HOVER))
    assert f.roll_deg == pytest.approx(8.0, abs=0.5)
    f.run(3.0 - 2 * DT)  # nothing sent: still within GUID_TIMEOUT, the tilt kept
    assert f.roll_deg == pytest.approx(8.0, abs=0.5) and not f.ap.flies_itself
    f.run(2.0)
    z_hold = f.z
    f.run(20.0)
    assert abs(f.roll_deg) < 0.5 and f.ap.armed and f.ap.mode_name == "GUIDED_NOGPS"
    assert abs(f.z - z_hold) < 0.1 and not f.ap.landed and f.ap.flies_itself
    assert math.hypot(*f.plant.truth.vel_ned_m_s[:2]) > 0.1  # it drifts on, not braked


def test_land_descends_detects_touchdown_and_disarms():
    f = Flight(THRUST, AIR, in_air=True)
    f.run(1.0, lambda t: (7, (1.0, 0.0, 0.0, 0.0), (0, 0, 0), HOVER))
    assert f.ap.land(f.t) == ACCEPTED
    f.run(2.0)
    assert -f.plant.truth.vel_ned_m_s[2] == pytest.approx(-0.5, abs=0.05)  # LAND_SPEED
    f.run(6.0)
    td = f.plant.touchdown
    assert td is not None and td.speed_m_s < 0.7
    assert f.ap.landed and not f.ap.armed and f.ap.mode_name == "LAND"


# ---- over loopback UDP ----

def _copter(lockstep_pair, **kw):
    kw.setdefault("vehicle", V)
    return lockstep_pair(stack="ardupilot", **kw)


def _param(c, name: str):
    return c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
                  stream=HOVER)


def test_heartbeat_and_autopilot_version_identity(lockstep_pair):
    _sim, c = _copter(lockstep_pair)
    hb = c.wait(lambda m: m.get_type() == "HEARTBEAT", stream=HOVER)
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.type == mavlink2.MAV_TYPE_QUADROTOR and hb.custom_mode == STABILIZE
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    c.last.pop("AUTOPILOT_VERSION", None)
    assert c.command_and_ack(512, 148.0, thrust=HOVER).result == ACCEPTED
    av = c.last.get("AUTOPILOT_VERSION") or c.wait_type("AUTOPILOT_VERSION", stream=HOVER)
    v = av.flight_sw_version
    assert (v >> 24, (v >> 16) & 0xFF, (v >> 8) & 0xFF) == (4, 6, 3)
    caps = av.capabilities
    assert caps & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not caps & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert caps & mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET


def test_modes_by_command_and_heartbeat(lockstep_pair):
    sim, c = _copter(lockstep_pair)
    flag = float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert c.command_and_ack(176, flag, 20.0, thrust=HOVER).result == ACCEPTED
    hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 20, stream=HOVER)
    assert hb is not None and sim.snapshot().mode == "GUIDED_NOGPS"
    assert c.command_and_ack(176, flag, 5.0, thrust=HOVER).result == FAILED  # LOITER
    assert c.command_and_ack(176, flag, 99.0, thrust=HOVER).result == DENIED
    assert c.command_and_ack(400, 1.0, thrust=0.0).result == ACCEPTED
    hb = c.wait(lambda m: m.get_type() == "HEARTBEAT"
                and m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, stream=0.0)
    assert hb is not None and hb.custom_mode == 20
    assert c.command_and_ack(21, thrust=0.0).result == ACCEPTED  # NAV_LAND
    assert c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == LAND,
                  stream=0.0) is not None
    c.send(mavlink2.MAVLink_set_mode_message(1, 1, 4))  # the deprecated SET_MODE: GUIDED
    assert c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == GUIDED,
                  stream=0.0) is not None


def test_params_read_set_and_list_with_ardupilot_names(lockstep_pair):
    sim, c = _copter(lockstep_pair)
    c.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"GUID_OPTIONS", -1))
    v = _param(c, "GUID_OPTIONS")
    assert v.param_value == 0.0 and v.param_type == mavlink2.MAV_PARAM_TYPE_INT32
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"GUID_OPTIONS", 8.0,
                                              mavlink2.MAV_PARAM_TYPE_INT32))
    assert _param(c, "GUID_OPTIONS").param_value == 8.0  # C-cast: the value itself
    assert sim.get_param("GUID_OPTIONS") == 8.0
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"ATC_ANGLE_BOOST", 0.0,
                                              mavlink2.MAV_PARAM_TYPE_INT32))
    assert _param(c, "ATC_ANGLE_BOOST").param_value == 0.0
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 99.0,
                                              mavlink2.MAV_PARAM_TYPE_REAL32))
    assert _param(c, "GUID_TIMEOUT").param_value == 3.0  # out of range: unchanged
    c.messages.clear()
    c.send(mavlink2.MAVLink_param_request_list_message(1, 1))
    c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == m.param_count - 1,
           stream=HOVER)
    names = {m.param_id for m in c.messages if m.get_type() == "PARAM_VALUE"}
    for n in ("GUID_OPTIONS", "GUID_TIMEOUT", "ATC_ANGLE_BOOST", "MOT_SPIN_MIN",
              "MOT_SPIN_MAX", "MOT_THST_HOVER", "PILOT_SPEED_UP", "PILOT_SPEED_DN",
              "WPNAV_SPEED_UP", "LAND_SPEED", "ATC_ANG_RLL_P", "ATC_RAT_RLL_P",
              "ATC_RAT_YAW_I", "ATC_INPUT_TC", "SIM_ARM_DELAY_S"):
        assert n in names
    assert not any(n.startswith(("COM_", "MPC_", "MC_")) for n in names)  # no PX4 names


def test_no_extended_sys_state_and_message_intervals_honoured(lockstep_pair):
    _sim, c = _copter(lockstep_pair)
    ack = c.command_and_ack(511, 245.0, 200000.0, thrust=HOVER)
    assert ack.result == UNSUPPORTED
    assert c.command_and_ack(512, 245.0, thrust=HOVER).result == UNSUPPORTED
    assert c.command_and_ack(511, 31.0, 5000.0, thrust=HOVER).result == ACCEPTED
    iv = c.last.get("MESSAGE_INTERVAL") or c.wait_type("MESSAGE_INTERVAL", stream=HOVER)
    assert iv.message_id == 31 and iv.interval_us == 5000  # 200 Hz delivered
    c.messages.clear()
    ticks = c.fly(400, thrust=HOVER)  # 2 s
    assert ticks[-1].time_boot_ms - ticks[0].time_boot_ms == 399 * 5
    assert not any(m.get_type() == "EXTENDED_SYS_STATE" for m in c.messages)
    assert sum(m.get_type() == "HEARTBEAT" for m in c.messages) >= 1


def test_lockstep_flight_land_and_disarm_over_loopback(lockstep_pair, poll):
    """Mode, arm, the arming delay, a climb, LAND: touchdown and disarm by itself; the
    sequence numbers have no gap."""
    sim, c = _copter(lockstep_pair, params=THRUST)
    flag = float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert c.command_and_ack(176, flag, 20.0, thrust=0.0).result == ACCEPTED
    assert c.command_and_ack(400, 1.0, thrust=0.0).result == ACCEPTED
    t_armed = sim.snapshot().t_s
    c.fly(300, thrust=lambda tick: 1.3 * HOVER)  # 1.5 s: the motors held
    s = sim.snapshot()
    assert s.t_s - t_armed < 2.0 and s.landed and s.pos_ned_m[2] == pytest.approx(0.0, abs=1e-6)
    c.fly(500, thrust=lambda tick: 1.3 * HOVER if tick.time_boot_ms < 3500 + t_armed * 1e3
          else HOVER)
    s = sim.snapshot()
    assert not s.landed and s.pos_ned_m[2] < -0.3 and s.armed
    c.messages.clear()
    assert c.command_and_ack(21, thrust=HOVER).result == ACCEPTED
    assert poll(lambda: not sim.snapshot().armed, 30.0), sim.status_line()
    s = sim.snapshot()
    assert s.mode == "LAND" and s.landed and sim.plant.touchdown.speed_m_s < 0.7
    seqs = [m.get_seq() for m in c.messages if m.get_srcSystem() == 1]
    assert sum((b - a - 1) % 256 for a, b in itertools.pairwise(seqs)) == 0
    k = sim.counters()
    assert k["rx_malformed"] == 0 and k["setpoints_rejected"] == 0


def test_signing_works_for_the_ardupilot_stack(lockstep_pair):
    key = bytes(range(32))
    sim, c = _copter(lockstep_pair, signing_key=key, lock_peer=True)
    raw = c.raw[-1]
    assert raw[2] & mavlink2.MAVLINK_IFLAG_SIGNED
    checker = mavlink2.MAVLink(None)
    checker.signing.secret_key = key
    checker.signing.allow_unsigned_callback = lambda _m, _i: False
    hb = next(m for m in checker.parse_buffer(raw) or [] if m is not None)
    assert hb is not None
    base = sim.counters()
    c.next_tick()
    c.setpoint(thrust=0.0)  # unsigned: refused
    c.next_tick()
    assert sim.counters()["rx_unsigned"] - base["rx_unsigned"] == 1
