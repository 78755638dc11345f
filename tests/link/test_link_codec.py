"""Codec: wire round trips through pymavlink, normalization and clipping, frames, NaN refusal,
and the telemetry assembler (ticks, staleness, flags)."""

from __future__ import annotations

import math
import struct

import pytest
from linkfakes import Wire

from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as quat
from ude_offboard.control.types import Command
from ude_offboard.link import codec
from ude_offboard.link.codec import TelemetryAssembler
from ude_offboard.link.connection import mavlink
from ude_offboard.link.profiles import ARDUPILOT, PX4

VEHICLE = bundled_params().vehicle
F32 = 1e-6


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def over_wire(msg):
    return Wire(1, 191)(msg)


def cmd(**kw) -> Command:
    base = dict(thrust_n=0.7, torque_frd_nm=(0.001, -0.002, 0.0005),
                q_m_wxyz=quat.from_euler_zyx(0.1, -0.2, 0.3),
                omega_m_frd_rad_s=(0.4, -0.5, 0.6), valid=True)
    base.update(kw)
    return Command(**base)


# ---- setpoint encoders -----------------------------------------------------------------

@pytest.mark.parametrize("profile", [PX4, ARDUPILOT])
def test_attitude_target_round_trip(profile):
    c = cmd()
    msg = codec.attitude_target(c, VEHICLE, profile, 123456, target_system=7,
                                target_component=3)
    back = over_wire(msg)
    assert back.get_type() == "SET_ATTITUDE_TARGET"
    assert (back.time_boot_ms, back.target_system, back.target_component) == (123456, 7, 3)
    # PX4 v1.16 treats the rates as a competing setpoint: attitude + thrust only there;
    # ArduPilot uses them as feed-forward: attitude + body rates + thrust.
    assert back.type_mask == (0x07 if profile is PX4 else 0)
    d = codec.decode_setpoint(back, VEHICLE)
    assert d.valid
    assert d.thrust_n == pytest.approx(c.thrust_n, rel=F32)
    assert d.q_m_wxyz == pytest.approx(c.q_m_wxyz, abs=F32)
    assert d.omega_m_frd_rad_s == pytest.approx(c.omega_m_frd_rad_s, rel=F32)
    assert back.thrust == f32(c.thrust_n / VEHICLE.thrust_max_n)


def test_actuator_target_round_trip():
    c = cmd()
    msg = codec.actuator_target(c, VEHICLE, PX4, 9_876_543_210, target_system=1,
                                target_component=1)
    back = over_wire(msg)
    assert back.get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    assert back.time_usec == 9_876_543_210 and back.group_mlx == 0
    assert list(back.controls[4:]) == [0.0] * 4
    for i in range(3):
        assert back.controls[i] == f32(c.torque_frd_nm[i] / VEHICLE.torque_max_nm[i])
    d = codec.decode_setpoint(back, VEHICLE)
    assert d.torque_frd_nm == pytest.approx(c.torque_frd_nm, rel=F32)
    assert d.thrust_n == pytest.approx(c.thrust_n, rel=F32)


def test_normalization_clips_to_wire_ranges():
    big = cmd(thrust_n=10 * VEHICLE.thrust_max_n, torque_frd_nm=(1.0, -1.0, 1.0))
    a = over_wire(codec.actuator_target(big, VEHICLE, PX4, 0))
    assert list(a.controls[:4]) == [1.0, -1.0, 1.0, 1.0]
    neg = cmd(thrust_n=-3.0)
    assert over_wire(codec.attitude_target(neg, VEHICLE, PX4, 0)).thrust == 0.0
    assert over_wire(codec.actuator_target(neg, VEHICLE, PX4, 0)).controls[3] == 0.0
    # decoding a clipped value gives the clipped magnitude
    assert codec.decode_setpoint(a, VEHICLE).thrust_n == pytest.approx(VEHICLE.thrust_max_n)
    hover = VEHICLE.hover_thrust_n
    assert codec.normalized_thrust(hover, VEHICLE, PX4) == pytest.approx(
        hover / VEHICLE.thrust_max_n)


def test_quaternion_is_sent_unit_and_unchanged_in_frame():
    # 90 deg yaw (nose east): body x maps to NED east. A non-unit input is normalized.
    q = quat.from_axis_angle((0.0, 0.0, 1.0), math.pi / 2)
    msg = over_wire(codec.attitude_target(cmd(q_m_wxyz=tuple(2.0 * x for x in q)),
                                          VEHICLE, PX4, 0))
    assert tuple(msg.q) == pytest.approx(q, abs=F32)
    assert quat.rotate(tuple(msg.q), (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0),
                                                                       abs=1e-6)


@pytest.mark.parametrize("bad", [
    dict(valid=False),
    dict(thrust_n=math.nan),
    dict(q_m_wxyz=(math.nan, 0.0, 0.0, 0.0)),
    dict(q_m_wxyz=(0.0, 0.0, 0.0, 0.0)),
    dict(omega_m_frd_rad_s=(0.0, math.inf, 0.0)),
])
def test_attitude_encoder_refuses_invalid(bad):
    assert codec.attitude_target(cmd(**bad), VEHICLE, PX4, 0) is None


@pytest.mark.parametrize("bad", [
    dict(valid=False),
    dict(thrust_n=math.inf),
    dict(torque_frd_nm=(0.0, 0.0, math.nan)),
])
def test_actuator_encoder_refuses_invalid(bad):
    assert codec.actuator_target(cmd(**bad), VEHICLE, PX4, 0) is None


def test_decode_setpoint_ignores_other_messages():
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    assert codec.decode_setpoint(hb, VEHICLE) is None


# ---- telemetry assembler -----------------------------------------------------------------

def imu(ms, acc=(0.1, -0.2, -9.7)):
    return over_wire(mavlink.MAVLink_highres_imu_message(
        ms * 1000, *acc, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1013.0, 0.0, 0.0, 20.0, 0x3F))


def lpn(ms, pos=(1.0, 2.0, -3.0), vel=(0.1, 0.2, 0.3)):
    return over_wire(mavlink.MAVLink_local_position_ned_message(ms, *pos, *vel))


def aq(ms, q=(1.0, 0.0, 0.0, 0.0), rates=(0.01, 0.02, 0.03)):
    return over_wire(mavlink.MAVLink_attitude_quaternion_message(ms, *q, *rates, [0.0] * 4))


def test_tick_completes_on_attitude_with_si_fields():
    a = TelemetryAssembler()
    q = quat.from_euler_zyx(0.2, -0.1, 1.0)
    assert a.feed(imu(1000)) is None
    assert a.feed(lpn(1000)) is None
    s = a.feed(aq(1000, q=q))
    assert s is not None and s.seq == 0 and s.usable and s.flags == frozenset()
    assert s.t_s == 1.0 and s.time_boot_ms == 1000 and s.dt_s == 0.0
    assert s.position_time_boot_ms == 1000 and s.imu_time_usec == 1_000_000
    assert s.position_age_s == 0.0 and s.imu_age_s == 0.0
    m = s.meas
    assert m.pos_ned_m == pytest.approx((1.0, 2.0, -3.0))
    assert m.vel_ned_m_s == pytest.approx((0.1, 0.2, 0.3), rel=F32)
    assert m.q_wxyz == pytest.approx(q, abs=F32)
    assert m.omega_frd_rad_s == pytest.approx((0.01, 0.02, 0.03), rel=F32)
    assert m.accel_frd_m_s2 == pytest.approx((0.1, -0.2, -9.7), rel=F32)
    for msg in (imu(1005), lpn(1005)):
        a.feed(msg)
    s2 = a.feed(aq(1005))
    assert s2.seq == 1 and s2.dt_s == pytest.approx(0.005)


def test_known_rotation_survives_telemetry():
    # 30 deg roll right: body y (right) points 30 deg below the horizon, toward +z (down).
    q = quat.from_axis_angle((1.0, 0.0, 0.0), math.radians(30))
    a = TelemetryAssembler()
    a.feed(lpn(0))
    s = a.feed(aq(0, q=q))
    y_ned = quat.rotate(s.meas.q_wxyz, (0.0, 1.0, 0.0))
    assert y_ned == pytest.approx((0.0, math.cos(math.radians(30)), math.sin(math.radians(30))),
                                  abs=1e-6)


def test_slow_position_uses_latest_and_reports_age():
    a = TelemetryAssembler(position_max_age_s=0.05)
    a.feed(lpn(1000, pos=(5.0, 0.0, 0.0)))
    samples = [a.feed(aq(ms)) for ms in range(1000, 1100, 5)]
    assert all(s.meas.pos_ned_m[0] == 5.0 for s in samples)
    ages = [s.position_age_s for s in samples]
    assert ages == pytest.approx([i * 0.005 for i in range(20)])
    assert [codec.POSITION_STALE in s.flags for s in samples] == [age > 0.05 for age in ages]
    assert not samples[-1].usable and samples[0].usable
    a.feed(lpn(1100))
    assert a.feed(aq(1100)).usable


def test_flags_for_missing_parts_nonfinite_reset_and_repeat():
    a = TelemetryAssembler()
    s = a.feed(aq(1000))
    assert {codec.NO_POSITION, codec.NO_IMU} <= s.flags and not s.usable
    assert math.isinf(s.position_age_s) and math.isinf(s.imu_age_s)
    assert s.meas.accel_frd_m_s2 == (0.0, 0.0, -9.81)
    a.feed(lpn(1000))
    s = a.feed(aq(1000))
    assert codec.REPEAT in s.flags and s.dt_s == 0.0 and s.usable  # no IMU is not fatal
    assert not s.new_tick  # but a repeat is not worth a control step
    s = a.feed(aq(1005, q=(math.nan, 0.0, 0.0, 0.0)))
    assert codec.NONFINITE in s.flags and not s.usable
    s = a.feed(aq(1010, q=(0.5, 0.0, 0.0, 0.0)))  # |q| = 0.5: a corrupt source
    assert codec.NONUNIT in s.flags and not s.usable and not s.new_tick
    s = a.feed(aq(1015, q=(0.0, 0.0, 0.0, 1.05)))  # within tolerance: normalized later
    assert codec.NONUNIT not in s.flags and s.usable and s.new_tick
    s = a.feed(aq(4_000_000))  # a leap of an hour: a bad stamp or a long dropout
    assert codec.TIME_JUMP in s.flags and not s.usable
    s = a.feed(aq(500))
    assert codec.TIME_RESET in s.flags and s.dt_s == 0.0 and not s.usable


def test_attitude_fallback_from_euler_message():
    a = TelemetryAssembler(attitude_source="ATTITUDE")
    a.feed(lpn(10))
    assert a.feed(aq(10)) is None  # only the configured source completes a tick
    msg = over_wire(mavlink.MAVLink_attitude_message(10, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03))
    s = a.feed(msg)
    assert s.meas.q_wxyz == pytest.approx(quat.from_euler_zyx(f32(0.1), f32(-0.2), f32(0.3)))
    with pytest.raises(ValueError, match="attitude_source"):
        TelemetryAssembler(attitude_source="GPS")


def test_stray_stamps_and_bad_parts_spoil_at_most_their_own_tick():
    a = TelemetryAssembler()
    for ms in (1000, 1005):
        a.feed(lpn(ms))
        a.feed(imu(ms))
        assert a.feed(aq(ms)).new_tick
    # One attitude stamped an hour ahead: that tick is skipped, the clock stays...
    s = a.feed(aq(3_601_005))
    assert codec.TIME_JUMP in s.flags and not s.usable
    a.feed(lpn(1010))
    s = a.feed(aq(1010))
    assert s.new_tick and s.dt_s == pytest.approx(0.005)
    # ...while a real dropout (the vehicle goes on from the new time) is believed once the
    # next tick continues from it; control resumes on the tick after.
    usable = []
    for ms in (5000, 5005, 5010, 5015):
        a.feed(lpn(ms))
        a.feed(imu(ms))
        usable.append(a.feed(aq(ms)).new_tick)
    assert usable == [False, False, True, True]
    rejected = a.rejected  # positions stamped ahead of the attitude clock in the meantime
    # A NaN or far-future position is dropped and counted: the last good one stays.
    nan = float("nan")
    a.feed(lpn(5020, pos=(nan, nan, nan)))
    a.feed(lpn(9_999_999, pos=(9.0, 9.0, 9.0)))
    assert a.rejected == rejected + 2
    s = a.feed(aq(5020))
    assert s.new_tick and s.meas.pos_ned_m == (1.0, 2.0, -3.0) and s.position_age_s == 0.005
