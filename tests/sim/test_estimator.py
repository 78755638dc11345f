"""The estimator's errors (`[sensors] estimator = "gps_ekf"`, sim_vehicle/estimator.py):
the hovering PX4 SIH vehicle's estimate minus truth is what PX4 v1.16 SIH measured (100-250
mm horizontally, 200-300 mm vertically, a few tenths of a degree), the error wanders slowly,
is seeded and deterministic, leaves the other noise alone, and is what the telemetry sends
while the snapshot keeps the truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import autopilot as ap
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.estimator import GPS_EKF, EstimateErrors
from sim_vehicle.flight_stack import flight_stack
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import InitialState, Scenario, load_scenario, scenario_from_dict
from sim_vehicle.sensors import SensorParams
from sim_vehicle.vehicle import vehicle_from_config
from ude_offboard.config import bundled_params, scenario_path
from ude_offboard.control import quaternion as qm
from ude_offboard.errors import ConfigError

PX4_SIH = vehicle_from_config("px4_sih_quadx")
DT = 0.005
HOLD = (0.0, 0.0, -2.0)
POSITION_ONLY = 0b1001_1111_1000  # MAVSDK's set_position_ned: velocity, acceleration ignored


def px4_sih_in_air(physics_rate_hz: float = 1000.0) -> Scenario:
    sc = load_scenario(scenario_path("px4_sih_lissajous"))
    return dataclasses.replace(sc, physics_rate_hz=physics_rate_hz,
                               initial=InitialState(pos_ned_m=HOLD, motors_at_hover=True))


def hover_errors(seconds: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PX4's loops hold a position setpoint in OFFBOARD on their own estimate; the estimate
    minus the truth (position, velocity) and the attitude estimate's error angle (rad)."""
    # The physics at the control rate (one RK4 step per tick): the estimate's error does not
    # depend on it, and the test stays fast.
    plant = Plant(PX4_SIH, px4_sih_in_air(200.0), seed=seed)
    a = Autopilot(PX4_SIH, stack=flight_stack("px4"))
    a.start_in_air()
    ep, ev, ea = [], [], []
    for k in range(round(seconds / DT) + 100):
        t = k * DT
        assert a.on_position_target(t, 1, POSITION_ONLY, HOLD, (0, 0, 0), (0, 0, 0), 0.0,
                                    0.0).accepted
        if k == 50:
            assert a.set_mode(t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
        out = a.update(t, DT, plant.sensors(), plant.landed)
        plant.step(DT, out.thrust_n, out.torque_frd_nm)
        if k >= 100:
            s, tr = plant.sensors(), plant.truth
            ep.append(np.subtract(s.pos_ned_m, tr.pos_ned_m))
            ev.append(np.subtract(s.vel_ned_m_s, tr.vel_ned_m_s))
            ea.append(qm.angle_between(s.q_wxyz, tr.q_wxyz))
    assert a.mode_name == "OFFBOARD" and not plant.landed
    return np.array(ep), np.array(ev), np.array(ea)


def rms(x: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def test_hovering_px4_sih_estimate_errors_are_px4_sih_s():
    ep, ev, ea = hover_errors(300.0)
    x, y, z = rms(ep)
    horizontal = float(np.sqrt(np.mean(ep[:, 0] ** 2 + ep[:, 1] ** 2)))
    assert 0.10 <= x <= 0.25 and 0.10 <= y <= 0.25, (x, y)
    assert 0.10 <= horizontal <= 0.25, horizontal
    assert 0.20 <= z <= 0.30, z
    assert 0.02 <= float(rms(ev).max()) <= 0.10
    assert 0.1 <= math.degrees(float(rms(ea))) <= 0.6


def test_the_error_model_has_its_stated_size_and_memory():
    """Over a long window (sampled at 20 Hz: the Gauss-Markov process is discretized exactly
    for any step) the stationary spread is the model's, and the bias remembers for its time
    constant: correlation exp(-1) one time constant later."""
    e = EstimateErrors(GPS_EKF, np.random.default_rng(5))
    dt, n = 0.05, 72000  # one hour
    p = np.array([e.apply(k * dt, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), qm.IDENTITY)[0]
                  for k in range(n)])
    sd = np.hypot(GPS_EKF.position_m.bias_std, GPS_EKF.position_m.white_std)
    assert rms(p) == pytest.approx(sd, rel=0.12)
    lag = round(GPS_EKF.position_m.bias_time_constant_s / dt)
    corr = [float(np.corrcoef(p[:-lag, i], p[lag:, i])[0, 1]) for i in range(3)]
    assert np.mean(corr) == pytest.approx(math.exp(-1.0), abs=0.12)
    # Little white noise: consecutive 50 ms samples almost the same.
    assert float(np.corrcoef(p[:-1, 0], p[1:, 0])[0, 1]) > 0.99


def test_estimate_errors_are_seeded_and_leave_the_other_noise_alone():
    def run(seed: int, estimator: str) -> tuple[list, list]:
        sc = px4_sih_in_air()
        sc = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, estimator=estimator))
        plant = Plant(PX4_SIH, sc, seed=seed)
        pos, gyro = [], []
        for _ in range(200):
            plant.step(DT, PX4_SIH.hover_thrust_n, (0.0, 0.0, 0.0))
            pos.append(plant.sensors().pos_ned_m)
            gyro.append(plant.sensors().omega_frd_rad_s)
        return pos, gyro

    a, b, c = run(3, "gps_ekf"), run(3, "gps_ekf"), run(4, "gps_ekf")
    assert a == b and a[0] != c[0]
    plain = run(3, "none")
    assert plain[1] == a[1]  # the gyro noise is the same draw with or without the estimator
    assert plain[0] != a[0]


def test_no_estimator_means_the_truth():
    plant = Plant(bundled_params().vehicle, Scenario(initial=InitialState(
        pos_ned_m=(0.1, 0.2, -1.0), motors_at_hover=True)))
    plant.step(DT, plant.hover_thrust_n, (0.0, 0.0, 0.0))
    s, tr = plant.sensors(), plant.truth
    assert s.pos_ned_m == tr.pos_ned_m and s.q_wxyz == tr.q_wxyz
    assert plant.sensor_model.estimate is None


def test_estimator_is_checked_in_the_scenario():
    with pytest.raises(ConfigError) as e:
        scenario_from_dict({"sensors": {"estimator": "kalman"}})
    assert e.value.key == "sensors.estimator"
    with pytest.raises(ConfigError) as e:
        scenario_from_dict({"angular_drag_n_m_s": -1.0})
    assert e.value.key == "angular_drag_n_m_s"
    assert SensorParams(estimator="gps_ekf").estimator == "gps_ekf"


def test_telemetry_sends_the_estimate_and_the_snapshot_keeps_the_truth(lockstep_pair):
    # Armed in the air the vehicle holds its position by itself (AUTO.LOITER): no setpoint is
    # due, so it does not wait for ours. The truth and the estimate's error are noted at the
    # end of every tick (the sample the next tick's telemetry sends, stamped with its time)
    # and matched to the telemetry by that stamp.
    at_end: dict[int, tuple] = {}
    vehicle: list = []

    def note(snapshot) -> None:
        if vehicle:
            at_end[round(snapshot.t_s * 1000)] = (
                snapshot, vehicle[0].plant.sensor_model.estimate.last)

    sim, c = lockstep_pair(scenario=px4_sih_in_air(), vehicle=PX4_SIH, stack="px4",
                           telemetry="sim", params={"SIM_TLM_MAX_HZ": 0.0}, on_tick=note)
    vehicle.append(sim)
    hover = PX4_SIH.hover_thrust_n / PX4_SIH.thrust_max_n
    for _ in range(20):
        assert c.next_tick() is not None
        c.setpoint(thrust=hover)
    diffs = []
    for lp in (m for m in c.messages if m.get_type() == "LOCAL_POSITION_NED"):
        if lp.time_boot_ms in at_end:
            truth, err = at_end[lp.time_boot_ms]
            diffs.append(np.subtract((lp.x, lp.y, lp.z), truth.pos_ned_m) - np.array(err[0]))
    assert len(diffs) >= 20
    assert np.abs(diffs).max() < 1e-5  # float32 on the wire
    assert np.abs(np.array(err[0])).max() > 0.01  # and the error is there
    # The truth for logs: HIL_STATE_QUATERNION (off unless asked, as PX4 SITL's stream).
    c.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
    hil = c.wait_type("HIL_STATE_QUATERNION", stream=None)
    assert hil is not None and hil.time_usec % 1000 == 0
    truth, _ = at_end[hil.time_usec // 1000]
    assert hil.attitude_quaternion == pytest.approx(truth.q_wxyz, abs=1e-6)
    assert hil.alt == round((488.0 - truth.pos_ned_m[2]) * 1000)
    tick = next(m for m in c.messages if m.get_type() == "ATTITUDE_QUATERNION"
                and m.time_boot_ms * 1000 == hil.time_usec)
    estimate = (tick.q1, tick.q2, tick.q3, tick.q4)
    assert qm.angle_between(estimate, truth.q_wxyz) > 1e-5
