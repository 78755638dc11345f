"""PX4 v1.16's attitude and rate loops onboard the simulated PX4 SIH quadrotor
(sim_vehicle/px4_attitude.py, px4_rate.py; docs/px4-compat.md §12): the parameter set, the
pieces against PX4's definitions, the step responses against the small-angle model derived
from PX4's structure and gains (and against the loop identified on real PX4 SITL), and
PARAM_SET of MC_ROLL_P over MAVLink changing the response."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import autopilot as ap
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.autopilot_params import LOOPS_MAMBO, LOOPS_PX4
from sim_vehicle.disturbances import WindParams
from sim_vehicle.flight_stack import flight_stack
from sim_vehicle.plant import Plant
from sim_vehicle.px4_attitude import Px4AttitudeControl, Px4AttitudeStack, shortest_rotation
from sim_vehicle.px4_rate import PX4_TORQUE_SCALE, LowPass2p, Px4RateControl
from sim_vehicle.scenario import InitialState, Scenario, load_scenario
from sim_vehicle.vehicle import vehicle_from_config
from ude_offboard.config import bundled_config, bundled_params, scenario_path
from ude_offboard.control import quaternion as qm

PX4_SIH = vehicle_from_config("px4_sih_quadx")
MAMBO = bundled_params().vehicle
HOVER = PX4_SIH.hover_thrust_n / PX4_SIH.thrust_max_n
DT = 0.005
# The SIH airframe in the air at 2 m, SIH's drag and angular damper, exact sensors.
SIH_AIR = Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -2.0), motors_at_hover=True),
                   wind=WindParams(drag_linear_n_s_m=1.0, drag_quadratic_n_s2_m2=0.0),
                   angular_drag_n_m_s=0.025)


class Rig:
    """The PX4 SIH vehicle: Autopilot (PX4 stack) + Plant stepped at the control rate."""

    def __init__(self, scenario: Scenario = SIH_AIR, **params: float) -> None:
        self.plant = Plant(PX4_SIH, scenario)
        self.ap = Autopilot(PX4_SIH, params, stack=flight_stack("px4"))
        if not self.plant.landed:
            self.ap.start_in_air()
        self.k = 0

    @property
    def t(self) -> float:
        return self.k * DT

    def step(self, n: int, q=qm.IDENTITY, record=None) -> None:
        for _ in range(n):
            assert self.ap.on_attitude_target(self.t, 7, q, (0.0, 0.0, 0.0), HOVER).accepted
            out = self.ap.update(self.t, DT, self.plant.sensors(), self.plant.landed)
            self.plant.step(DT, out.thrust_n, out.torque_frd_nm)
            self.k += 1
            if record is not None:
                record.append(qm.to_euler_zyx(self.plant.truth.q_wxyz))

    def offboard(self) -> None:
        self.step(100)
        assert self.ap.set_mode(self.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
        self.step(200)


def step_metrics(y: np.ndarray, final: float) -> tuple[float, float]:
    """(10-90 % rise time s, overshoot %) of a step response sampled every DT."""
    i10 = int(np.argmax(y >= 0.1 * final))
    i90 = int(np.argmax(y >= 0.9 * final))
    return (i90 - i10) * DT, (float(y.max()) - final) / final * 100.0


def flown_step(axis: int, deg: float, seconds: float = 1.5, **params: float) -> np.ndarray:
    r = Rig(**params)
    r.offboard()
    e = [0.0, 0.0, 0.0]
    e[axis] = math.radians(deg)
    rec: list = []
    r.step(round(seconds / DT), q=qm.from_euler_zyx(*e), record=rec)
    return np.array([x[axis] for x in rec])


def derived_step(axis: int, step_rad: float, seconds: float, p: dict[str, float]) -> np.ndarray:
    """The step response PX4's structure and gains give, small angles, one axis: written
    here as plain difference equations, apart from the implementation under test.

    Control at 200 Hz on the sample at the start of each period, held for it:
      rate setpoint   w_sp = K_att (angle_sp - angle), K_att = MC_ROLL_P (pure roll) or
                      MC_YAW_P (pure yaw: MC_YAW_WEIGHT scales the error, and the gain is
                      divided by it, AttitudeControl::setProportionalGain);
      rate the PID sees: the gyro through the 2nd-order Butterworth at IMU_GYRO_CUTOFF;
      D on the gyro's difference through a 1st-order low-pass at IMU_DGYRO_CUTOFF;
      u = P (w_sp - w_f) + I integral - D dw_f/dt, clipped to +-1; yaw: u low-passed at
      MC_YAW_TQ_CUTOFF;
      torque = u x unit, unit = sqrt(2) torque_max_nm roll/pitch, 2 torque_max_nm yaw (PX4's
      allocator scale for a quad X).
    Plant at 1 kHz: first-order motor lag SIH_T_TAU, J dw/dt = torque - SIH_KDW w."""
    name = ("ROLLRATE", "PITCHRATE", "YAWRATE")[axis]
    k_att = p[("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")[axis]]
    kp, ki, kd = (p[f"MC_{name}_{g}"] * p[f"MC_{name}_K"] for g in "PID")
    unit = PX4_SIH.torque_max_nm[axis] * (2.0 if axis == 2 else math.sqrt(2.0))
    j, kw, tau_m = PX4_SIH.inertia_kg_m2[axis], 0.025, PX4_SIH.motor_time_constant_s
    ohm = math.tan(math.pi * p["IMU_GYRO_CUTOFF"] * DT)
    c = 1.0 + math.sqrt(2.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a1, a2 = 2.0 * (ohm * ohm - 1.0) / c, (1.0 - math.sqrt(2.0) * ohm + ohm * ohm) / c
    ad = DT / (DT + 1.0 / (2.0 * math.pi * p["IMU_DGYRO_CUTOFF"]))
    ay = DT / (DT + 1.0 / (2.0 * math.pi * p["MC_YAW_TQ_CUTOFF"]))
    h = 0.001
    lag = 1.0 - math.exp(-h / tau_m)
    angle = w = torque = d1 = d2 = acc = integ = u_yaw = 0.0
    w_prev = 0.0
    out = []
    for _ in range(round(seconds / DT)):
        d0 = w - d1 * a1 - d2 * a2
        w_f = b0 * (d0 + 2.0 * d1 + d2)
        d2, d1 = d1, d0
        acc += ad * ((w - w_prev) / DT - acc)
        w_prev = w
        e = k_att * (step_rad - angle) - w_f
        u = kp * e + integ - kd * acc
        integ += ki * e * DT
        if axis == 2:
            u_yaw += ay * (u - u_yaw)
            u = u_yaw
        cmd = max(-1.0, min(1.0, u)) * unit
        for _ in range(round(DT / h)):
            torque += lag * (cmd - torque)
            w += (torque - kw * w) / j * h
            angle += w * h
        out.append(angle)
    return np.array(out)


def identified_step(wn: float, zeta: float, delay_s: float, seconds: float) -> np.ndarray:
    """The loop identified on real PX4 v1.16 SITL: wn^2 / (s^2 + 2 zeta wn s + wn^2) after a
    pure delay (px4_sih_quadx.toml [flight_stack]), sampled every DT."""
    t = np.arange(1, round(seconds / DT) + 1) * DT - delay_s
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    y = 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    return np.where(t > 0.0, y, 0.0)


def test_every_vehicle_but_the_mambo_flies_px4_loops_with_px4_defaults():
    px4 = Autopilot(PX4_SIH, stack=flight_stack("px4"))
    mambo = Autopilot(MAMBO)
    assert px4.loops == LOOPS_PX4 and isinstance(px4.att, Px4AttitudeStack)
    assert mambo.loops == LOOPS_MAMBO and "MC_ROLLRATE_P" not in mambo.params
    assert mambo.params["MC_ROLL_P"] == 18.0 and mambo.params["SIM_ATT_CTRL"] == 0
    p = px4.params
    expected = {"MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5, "MC_YAW_P": 2.8, "MC_YAW_WEIGHT": 0.4,
                "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0,
                "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003,
                "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_P": 0.15, "MC_YAWRATE_P": 0.2,
                "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_RR_INT_LIM": 0.3,
                "MPC_XY_P": 0.95, "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4,
                "MPC_XY_VEL_D_ACC": 0.2, "MPC_Z_P": 1.0, "MPC_Z_VEL_P_ACC": 4.0,
                "MPC_Z_VEL_I_ACC": 2.0, "MPC_TILTMAX_AIR": 45.0, "SIM_ATT_CTRL": 2}
    assert {k: p[k] for k in expected} == expected
    assert "SIM_RATE_K_RP" not in p
    assert p["MPC_THR_HOVER"] == pytest.approx(HOVER, abs=1e-4)
    # PX4's ranges: MC_ROLL_P 0..12, MC_ROLLRATE_P 0.01..0.5.
    assert not px4.set_param("MC_ROLL_P", 12.5) and not px4.set_param("MC_ROLLRATE_P", 0.0)
    assert px4.set_param("MC_ROLL_P", 4.0) and px4.att.attitude.gain[0] == 4.0


def test_vehicle_from_config_reads_the_vehicle_table_only():
    assert vehicle_from_config("mambo") == MAMBO
    assert vehicle_from_config(bundled_config("px4_sih_quadx")) == PX4_SIH
    assert PX4_SIH.mass_kg == 1.0 and PX4_SIH.inertia_kg_m2 == (0.025, 0.025, 0.03)
    assert PX4_SIH.rotor_thrust_max_n == 5.0 and PX4_SIH.motor_time_constant_s == 0.05


def test_px4_sih_scenario_is_sih_s_airframe_environment():
    sc = load_scenario(scenario_path("px4_sih_lissajous"))
    assert sc.wind.drag_linear_n_s_m == 1.0 and sc.wind.drag_quadratic_n_s2_m2 == 0.0
    assert sc.angular_drag_n_m_s == 0.025 and sc.sensors.estimator == "gps_ekf"
    # The damper is a torque -k w on the body: a free spin decays with time constant J / k.
    spin = dataclasses.replace(SIH_AIR, initial=InitialState(
        pos_ned_m=(0.0, 0.0, -50.0), omega_frd_rad_s=(0.0, 0.0, 1.0), motors_at_hover=True))
    plant = Plant(PX4_SIH, spin)
    for _ in range(200):
        plant.step(DT, PX4_SIH.hover_thrust_n, (0.0, 0.0, 0.0))
    assert plant.truth.omega_frd_rad_s[2] == pytest.approx(math.exp(-1.0 / 1.2), rel=0.02)


def test_rate_loop_output_is_normalized_torque_at_px4_s_allocator_scale():
    rc = Px4RateControl(PX4_SIH)
    p = dict(Autopilot(PX4_SIH).params, IMU_GYRO_CUTOFF=0.0, IMU_DGYRO_CUTOFF=0.0,
             MC_YAW_TQ_CUTOFF=0.0, MC_ROLLRATE_I=0.0, MC_PITCHRATE_I=0.0, MC_YAWRATE_I=0.0)
    rc.configure(p)
    # PX4's normalization: a unit roll torque is sqrt(2) torque_max_nm, yaw 2 torque_max_nm.
    assert rc.torque_unit_nm == pytest.approx((2.0 * math.sqrt(2.0), 2.0 * math.sqrt(2.0), 0.4))
    assert PX4_TORQUE_SCALE == (math.sqrt(2.0), math.sqrt(2.0), 2.0)
    tau = rc.update(DT, (0.0, 0.0, 0.0), (1.0, -2.0, 1.0), True, PX4_SIH.hover_thrust_n)
    assert rc.normalized == pytest.approx((0.15, -0.30, 0.2))
    assert tau == pytest.approx((0.15 * 2.0 * math.sqrt(2.0), -0.30 * 2.0 * math.sqrt(2.0),
                                 0.2 * 0.4))
    rc.update(DT, (0.0, 0.0, 0.0), (20.0, 0.0, 0.0), True, PX4_SIH.hover_thrust_n)
    assert rc.normalized[0] == 1.0  # clipped to [-1, 1]


def test_rate_integrator_follows_rate_control_cpp():
    rc = Px4RateControl(PX4_SIH)
    rc.configure(Autopilot(PX4_SIH).params)
    hover = PX4_SIH.hover_thrust_n
    rc.update(DT, (0.0, 0.0, 0.0), (0.1, 0.0, 0.0), True, hover)
    assert rc.integral[0] == pytest.approx(0.2 * 0.1 * DT * (1.0 - (0.1 / math.radians(400)) ** 2))
    rc.update(DT, (0.0, 0.0, 0.0), (0.1, 0.0, 0.0), False, hover)  # landed: no integration
    assert rc.integral[0] == pytest.approx(0.2 * 0.1 * DT, rel=1e-3)
    for _ in range(20000):
        rc.update(DT, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), True, hover)
    assert rc.integral[0] == pytest.approx(0.3)  # MC_RR_INT_LIM


def test_rate_integrator_stops_against_allocator_saturation():
    rc = Px4RateControl(PX4_SIH)
    rc.configure(Autopilot(PX4_SIH).params)
    hover = PX4_SIH.hover_thrust_n
    # 5 rad/s of error asks 0.75 x 2.83 N m of roll, more than the rotors give (2 N m): the
    # allocator reports it unallocated, and from the next step on (PX4 also reads the last
    # allocation's status) the integral stops growing towards it.
    rc.update(DT, (0.0, 0.0, 0.0), (5.0, 0.0, 0.0), True, hover)
    first = rc.integral[0]
    assert first > 0.0
    for _ in range(50):
        rc.update(DT, (0.0, 0.0, 0.0), (5.0, 0.0, 0.0), True, hover)
    assert rc.integral[0] == first
    rc.update(DT, (0.0, 0.0, 0.0), (0.5, 0.0, 0.0), True, hover)  # within reach
    rc.update(DT, (0.0, 0.0, 0.0), (0.5, 0.0, 0.0), True, hover)
    assert rc.integral[0] > first


def test_lowpass2p_is_butterworth_at_its_cutoff():
    f = LowPass2p()
    f.set_cutoff(200.0, 40.0)
    y = [f.apply(math.sin(2 * math.pi * 40.0 * k / 200.0)) for k in range(2000)]
    amplitude = math.sqrt(2.0 * float(np.mean(np.square(y[1000:]))))
    assert amplitude == pytest.approx(math.sqrt(0.5), rel=0.01)  # -3 dB at the cutoff
    f.reset()
    assert f.apply(3.0) == pytest.approx(3.0)  # starts at steady state


def test_attitude_law_weights_yaw_and_prioritizes_tilt():
    att = Px4AttitudeControl()
    att.configure(Autopilot(PX4_SIH).params)
    small = math.radians(2.0)
    roll = att.update(qm.IDENTITY, qm.from_euler_zyx(small, 0.0, 0.0))
    yaw = att.update(qm.IDENTITY, qm.from_euler_zyx(0.0, 0.0, small))
    # Gains per rad of a pure error: MC_ROLL_P, and MC_YAW_P for yaw (the weight compensated).
    assert roll[0] / small == pytest.approx(6.5, rel=1e-3)
    assert yaw[2] / small == pytest.approx(2.8, rel=1e-3)
    # A large yaw error with a tilt error: the yaw part scaled by MC_YAW_WEIGHT, not the tilt.
    both = att.update(qm.IDENTITY, qm.from_euler_zyx(small, 0.0, math.radians(40.0)))
    assert both[2] == pytest.approx(7.0 * 2.0 * math.sin(0.4 * math.radians(40.0) / 2.0),
                                    rel=0.01)
    assert math.hypot(both[0], both[1]) / small == pytest.approx(6.5, rel=1e-3)  # all tilt
    # Rate limits: MC_ROLLRATE_MAX 220 deg/s, MC_YAWRATE_MAX 200 deg/s.
    big = att.update(qm.IDENTITY, qm.from_euler_zyx(math.radians(170.0), 0.0, 0.0))
    assert big[0] == pytest.approx(math.radians(220.0))
    # Reversed thrust axis: full attitude control, still finite and limited.
    assert all(map(math.isfinite, att.update(qm.IDENTITY, (0.0, 1.0, 0.0, 0.0))))
    q = shortest_rotation((0.0, 0.0, 1.0), (0.0, 0.0, -1.0))
    assert qm.rotate(q, (0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)


@pytest.mark.parametrize("axis, deg", [(0, 5.0), (1, -5.0), (2, 10.0)])
def test_step_response_is_px4_s_structure_and_gains(axis, deg):
    """Flown on the full nonlinear vehicle (quaternions, mixer, rotors) against the
    small-angle model of PX4's structure: within 2 ticks of rise time and 2 points of
    overshoot (docs/px4-compat.md §12 has the numbers)."""
    seconds = 1.5 if axis < 2 else 3.0
    flown = flown_step(axis, deg, seconds)
    model = derived_step(axis, math.radians(deg), seconds, Autopilot(PX4_SIH).params)
    rise, over = step_metrics(np.sign(deg) * flown, abs(math.radians(deg)))
    rise_m, over_m = step_metrics(np.sign(deg) * model, abs(math.radians(deg)))
    assert abs(rise - rise_m) <= 2 * DT + 1e-9, (rise, rise_m)
    assert abs(over - over_m) <= 2.0, (over, over_m)
    assert flown[-1] == pytest.approx(math.radians(deg), rel=0.02)


@pytest.mark.parametrize("axis, deg, wn, zeta, delay_s", [
    (0, 5.0, 11.4, 0.60, 0.049), (2, 10.0, 3.0, 0.38, 0.148)])
def test_step_response_is_close_to_the_loop_identified_on_real_px4(axis, deg, wn, zeta,
                                                                   delay_s):
    """Not flattering: the simulated PX4 loop is neither faster nor better damped than the
    real one identified on PX4 v1.16 SITL (which also holds the link both ways, a few ms)."""
    seconds = 1.5 if axis < 2 else 3.0
    flown = flown_step(axis, deg, seconds)
    real = identified_step(wn, zeta, delay_s, seconds)
    rise, over = step_metrics(flown, math.radians(deg))
    rise_r, over_r = step_metrics(real, 1.0)
    assert rise == pytest.approx(rise_r, rel=0.15)
    assert over == pytest.approx(over_r, abs=4.0)


def test_a_lower_roll_gain_slows_the_step_as_derived():
    p = dict(Autopilot(PX4_SIH).params, MC_ROLL_P=4.0)
    rise, over = step_metrics(flown_step(0, 5.0, MC_ROLL_P=4.0), math.radians(5.0))
    rise_m, over_m = step_metrics(derived_step(0, math.radians(5.0), 1.5, p), math.radians(5.0))
    assert abs(rise - rise_m) <= 2 * DT + 1e-9 and abs(over - over_m) <= 2.0
    assert rise > 1.5 * step_metrics(flown_step(0, 5.0), math.radians(5.0))[0]


def _roll_step_over_mavlink(c, deg: float, seconds: float) -> tuple[float, float]:
    """Answer every ATTITUDE_QUATERNION with the roll setpoint for `seconds` of vehicle time;
    (10-90 % rise time by the vehicle's stamps, overshoot %) of the roll it reports."""
    q = qm.from_euler_zyx(math.radians(deg), 0.0, 0.0)
    t, roll = [], []
    while not t or t[-1] - t[0] < seconds:
        tick = c.next_tick()
        assert tick is not None
        c.setpoint(q=q, thrust=HOVER)
        t.append(tick.time_boot_ms * 1e-3)
        roll.append(qm.to_euler_zyx((tick.q1, tick.q2, tick.q3, tick.q4))[0])
    y, final = np.array(roll) - roll[0], math.radians(deg) - roll[0]
    rise = t[int(np.argmax(y >= 0.9 * final))] - t[int(np.argmax(y >= 0.1 * final))]
    return rise, (float(y.max()) - final) / final * 100.0


def test_param_set_mc_roll_p_changes_the_response(lockstep_pair):
    """PARAM_SET over MAVLink (in flight, as PX4 allows for MC_ROLL_P): PARAM_VALUE echoes
    the new gain and the next roll step is the slower one PX4's structure gives for it."""
    sim, c = lockstep_pair(scenario=SIH_AIR, vehicle=PX4_SIH, stack="px4", telemetry="sim")
    c.fly(100, thrust=HOVER)
    ack = c.command_and_ack(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6, 0, thrust=HOVER)
    assert ack is not None and ack.result == 0
    c.fly(100, thrust=HOVER)
    r_fast, o_fast = _roll_step_over_mavlink(c, 5.0, 1.5)
    _roll_step_over_mavlink(c, 0.0, 1.5)
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"MC_ROLL_P", 4.0,
                                              mavlink2.MAV_PARAM_TYPE_REAL32))
    echo = c.wait(lambda m: m.get_type() == "PARAM_VALUE", stream=HOVER)
    assert echo is not None and echo.param_id == "MC_ROLL_P" and echo.param_value == 4.0
    assert sim.get_param("MC_ROLL_P") == 4.0
    r_slow, o_slow = _roll_step_over_mavlink(c, 5.0, 1.5)
    assert r_slow > 1.5 * r_fast and o_slow < o_fast - 5.0
    p = dict(sim.autopilot.params)
    r_model, _ = step_metrics(derived_step(0, math.radians(5.0), 1.5, p), math.radians(5.0))
    # PX4's telemetry reaches the companion at most at 125 Hz (flight_stack.py): 8 ms stamps.
    assert abs(r_slow - r_model) <= 0.02


def test_sim_vehicle_cli_takes_the_vehicle_from_a_config(capsys):
    from sim_vehicle.__main__ import build_parser, main

    assert build_parser().parse_args(["--config", "px4_sih_quadx"]).config == "px4_sih_quadx"
    assert main(["--config", "no_such_vehicle", "--connect", "udpout:127.0.0.1:9"]) == 2
    assert "config" in capsys.readouterr().err
    assert main(["--config", "px4_sih_quadx", "--connect", "udpout:127.0.0.1:9", "--lockstep",
                 "--duration", "0.05", "--quiet"]) == 0
