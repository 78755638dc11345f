"""PX4 v1.16's position controller onboard (sim_vehicle/px4_position.py): how
SET_POSITION_TARGET_LOCAL_NED's type_mask becomes a setpoint, the controller's limits and
hover thrust, position/velocity/acceleration targets flown, OFFBOARD kept alive by them over
MAVLink in lockstep, and the Mambo (its own loops) refusing them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import autopilot as ap
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.disturbances import WindParams
from sim_vehicle.flight_stack import flight_stack
from sim_vehicle.plant import Plant
from sim_vehicle.px4_position import (
    FRAME_BODY_NED,
    FRAME_LOCAL_NED,
    PositionTarget,
    Px4PositionControl,
    constrain_xy,
    position_target,
)
from sim_vehicle.scenario import InitialState, Scenario
from sim_vehicle.vehicle import vehicle_from_config
from ude_offboard.control import quaternion as qm

PX4_SIH = vehicle_from_config("px4_sih_quadx")
HOVER = PX4_SIH.hover_thrust_n / PX4_SIH.thrust_max_n
DT = 0.005
SIH_AIR = Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -2.0), motors_at_hover=True),
                   wind=WindParams(drag_linear_n_s_m=1.0, drag_quadratic_n_s2_m2=0.0),
                   angular_drag_n_m_s=0.025)
# MAVSDK 4.x's type_masks: set_position_ned ignores velocity, acceleration and yaw rate
# (2552); set_velocity_ned position, acceleration and yaw rate (2503);
# position+velocity+acceleration (PX4's own Lissajous measurement) only the yaw rate.
POSITION = 0b1001_1111_1000
VELOCITY = 0b1001_1100_0111
PVA = 0b1000_0000_0000
ZERO = (0.0, 0.0, 0.0)


def params() -> dict[str, float]:
    return dict(Autopilot(PX4_SIH).params)


def test_type_mask_becomes_px4_s_trajectory_setpoint():
    t = position_target(FRAME_LOCAL_NED, POSITION, (1.0, 2.0, -3.0), (9.0, 9.0, 9.0), ZERO,
                        0.5, 0.0, qm.IDENTITY)
    assert t == PositionTarget(pos=(1.0, 2.0, -3.0), yaw=0.5)
    t = position_target(FRAME_LOCAL_NED, VELOCITY, ZERO, (0.5, 0.0, -0.1), ZERO, 0.0, 0.0,
                        qm.IDENTITY)
    assert t == PositionTarget(vel=(0.5, 0.0, -0.1), yaw=0.0)
    # Altitude held by position, horizontal by velocity (x and y come in pairs).
    mixed = position_target(FRAME_LOCAL_NED, 0b1101_1110_0011, (0.0, 0.0, -2.0),
                            (0.3, 0.4, 0.0), ZERO, 0.0, 0.0, qm.IDENTITY)
    assert mixed == PositionTarget(pos=(None, None, -2.0), vel=(0.3, 0.4, None), yaw=None)
    # BODY_NED: velocity in the body axes, turned by the attitude (90 deg yaw: forward = east).
    body = position_target(FRAME_BODY_NED, VELOCITY, ZERO, (1.0, 0.0, 0.0), ZERO, 0.0, 0.0,
                           qm.from_euler_zyx(0.0, 0.0, math.pi / 2))
    assert isinstance(body, PositionTarget) and body.pos == (None, None, None)
    assert body.vel == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("frame, mask, pos, why", [
    (FRAME_LOCAL_NED, 0b1101_1111_1111, ZERO, "missing"),
    (FRAME_LOCAL_NED, 0b0010_0011_1111, ZERO, "force"),  # FORCE_SET with an acceleration
    (FRAME_LOCAL_NED, 0b1101_1111_1010, ZERO, "axis"),  # x without y
    (FRAME_LOCAL_NED, 0b1101_1111_1011, ZERO, "axis"),  # an axis with nothing
    (FRAME_LOCAL_NED, POSITION, (math.nan, 0.0, -1.0), "non-finite"),
    (6, POSITION, ZERO, "frame"),  # MAV_FRAME_GLOBAL_RELATIVE_ALT
])
def test_setpoints_px4_refuses_are_refused(frame, mask, pos, why):
    got = position_target(frame, mask, pos, ZERO, ZERO, 0.0, 0.0, qm.IDENTITY)
    assert isinstance(got, str) and why in got


def test_constrain_xy_keeps_the_position_part_first():
    assert constrain_xy((3.0, 0.0), (0.0, 4.0), 12.0) == (3.0, 4.0)
    assert constrain_xy((13.0, 0.0), (0.0, 4.0), 12.0) == pytest.approx((12.0, 0.0))
    v = constrain_xy((3.0, 0.0), (0.0, 20.0), 12.0)
    assert math.hypot(*v) == pytest.approx(12.0) and v[0] == pytest.approx(3.0)


def test_level_hover_is_hover_thrust_and_the_tilt_is_limited():
    pc = Px4PositionControl(PX4_SIH, params())
    q_sp, thrust_n, yaw_rate = pc.track(DT, (0.0, 0.0, -2.0), ZERO, qm.IDENTITY,
                                        PositionTarget(pos=(0.0, 0.0, -2.0), yaw=0.3), 3.0,
                                        1.5, True)
    assert thrust_n == pytest.approx(HOVER * PX4_SIH.thrust_max_n)
    assert qm.to_euler_zyx(q_sp) == pytest.approx((0.0, 0.0, 0.3), abs=1e-12)
    assert yaw_rate == 0.0
    # A huge acceleration ahead: tilt at MPC_TILTMAX_AIR (45 deg) and the vertical kept.
    q_sp, thrust_n, _ = pc.track(DT, (0.0, 0.0, -2.0), ZERO, qm.IDENTITY,
                                 PositionTarget(pos=(None, None, -2.0), vel=(None, None, None),
                                                acc=(50.0, 0.0, None)), 3.0, 1.5, True)
    assert math.degrees(qm.tilt_rad(q_sp)) == pytest.approx(45.0, abs=1e-6)
    assert thrust_n * math.cos(math.radians(45.0)) == pytest.approx(
        HOVER * PX4_SIH.thrust_max_n, rel=0.02)
    # No yaw given: the current heading is held.
    q_sp, _, _ = pc.track(DT, (0.0, 0.0, -2.0), ZERO, qm.from_euler_zyx(0.0, 0.0, 1.0),
                          PositionTarget(pos=(0.0, 0.0, -2.0)), 3.0, 1.5, True)
    assert qm.to_euler_zyx(q_sp)[2] == pytest.approx(1.0)


class Rig:
    def __init__(self, scenario: Scenario = SIH_AIR) -> None:
        self.plant = Plant(PX4_SIH, scenario)
        self.ap = Autopilot(PX4_SIH, stack=flight_stack("px4"))
        self.ap.start_in_air()
        self.k = 0

    def fly(self, seconds: float, target) -> list:
        out = []
        for _ in range(round(seconds / DT)):
            t = self.k * DT
            frame, mask, pos, vel, acc = target(t)
            assert self.ap.on_position_target(t, frame, mask, pos, vel, acc, 0.0, 0.0).accepted
            if self.ap.nav != ap.OFFBOARD:
                assert self.ap.set_mode(t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
            o = self.ap.update(t, DT, self.plant.sensors(), self.plant.landed)
            self.plant.step(DT, o.thrust_n, o.torque_frd_nm)
            self.k += 1
            out.append((self.plant.truth.pos_ned_m, self.plant.truth.vel_ned_m_s))
        return out


def test_position_step_settles_at_the_target():
    r = Rig()
    rec = r.fly(8.0, lambda t: (FRAME_LOCAL_NED, POSITION, (2.0, -1.0, -3.0), ZERO, ZERO))
    pos = np.array([p for p, _ in rec])
    assert np.linalg.norm(pos[-1] - (2.0, -1.0, -3.0)) < 0.15
    # Never faster than the limits: MPC_XY_VEL_MAX 12, MPC_Z_VEL_MAX_UP 3 m/s; no collapse.
    assert np.all(pos[:, 2] < -1.0)


def test_velocity_target_is_flown_against_the_drag():
    """1 N/(m/s) of drag on the 1 kg SIH: 0.8 m/s needs 0.8 m/s^2, which PX4's velocity
    integral takes up (MPC_XY_VEL_I_ACC)."""
    r = Rig()
    rec = r.fly(30.0, lambda t: (FRAME_LOCAL_NED, VELOCITY, ZERO, (0.8, 0.0, 0.0), ZERO))
    vel = np.array([v for _, v in rec])
    # PI on the velocity with the drag: s^2 + (P + 1) s + I, a slow mode of 1 / 0.15 s.
    assert vel[round(5.0 / DT), 0] < 0.75
    assert vel[-200:, 0].mean() == pytest.approx(0.8, abs=0.03)
    assert abs(vel[-200:, 2]).max() < 0.05


def test_position_velocity_acceleration_feed_forward_tracks_a_circle():
    """PX4's Lissajous measurement sends all three. The feed-forward does not know the drag
    (1 N/(m/s) on 1 kg): the velocity loop must make up c v with a velocity error, so the
    position lags by about c v / (MPC_XY_VEL_P_ACC MPC_XY_P) = 0.5 / 1.71 = 0.29 m (less what
    the integral takes up): PX4 SIH's own Lissajous error (240 / 325 mm) is of this kind."""
    w, rad = 0.5, 1.0

    def circle(ff: bool):
        def target(t: float):
            p = (rad * math.cos(w * t) - rad, rad * math.sin(w * t), -2.0)
            v = (-rad * w * math.sin(w * t), rad * w * math.cos(w * t), 0.0)
            a = (-rad * w * w * math.cos(w * t), -rad * w * w * math.sin(w * t), 0.0)
            return (FRAME_LOCAL_NED, PVA if ff else POSITION, p, v, a)
        return target

    errs = {}
    for ff in (True, False):
        r = Rig()
        rec = r.fly(20.0, circle(ff))
        e = [math.hypot(p[0] - (rad * math.cos(w * (k + 1) * DT) - rad),
                        p[1] - rad * math.sin(w * (k + 1) * DT))
             for k, (p, _) in enumerate(rec) if k * DT > 8.0]
        errs[ff] = float(np.sqrt(np.mean(np.square(e))))
    assert 0.15 < errs[True] < 0.29 and errs[True] < 0.8 * errs[False], errs


def test_position_targets_keep_offboard_alive_over_mavlink(lockstep_pair):
    sim, c = lockstep_pair(scenario=SIH_AIR, vehicle=PX4_SIH, stack="px4", telemetry="sim",
                           params={"SIM_TLM_MAX_HZ": 0.0}, lockstep_timeout_s=5.0)

    def target(x: float) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, POSITION, x, 0.0, -2.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0)

    for _ in range(50):
        assert c.next_tick() is not None
        c.send(target(0.0))
    c.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    for _ in range(1200):  # 6 s in lockstep: every tick answered by a position target
        assert c.next_tick() is not None
        c.send(target(1.0))
    s = sim.snapshot()
    assert s.mode == "OFFBOARD" and not s.failsafe
    assert s.pos_ned_m[0] == pytest.approx(1.0, abs=0.1)
    k = sim.counters()
    assert k["setpoints_rejected"] == 0 and k["lockstep_timeouts"] == 0
    at = c.last["ATTITUDE_TARGET"]
    assert at.thrust == pytest.approx(HOVER, abs=0.05)


def test_the_mambo_flies_its_own_loops_and_refuses_position_targets():
    a = Autopilot()
    r = a.on_position_target(0.0, FRAME_LOCAL_NED, POSITION, (0.0, 0.0, -1.0), ZERO, ZERO,
                             0.0, 0.0)
    assert not r.accepted and "PX4" in r.reason and a.last_sp_t is None
