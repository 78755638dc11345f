"""IMU specific force (hover, free fall, ground, hand), gyro, noise, bias, delay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.disturbances import WindParams
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import InitialState, Scenario
from sim_vehicle.sensors import SensorParams, Sensors, specific_force_frd
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.vec import norm
from ude_offboard.errors import ConfigError

V = bundled_params().vehicle
G = V.gravity_m_s2
NO_DRAG = WindParams(drag_linear_n_s_m=0.0, drag_quadratic_n_s2_m2=0.0)


def test_hover_reads_minus_g_exactly() -> None:
    p = Plant(V, Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -1.0), motors_at_hover=True)))
    assert p.sensors().accel_frd_m_s2 == pytest.approx((0.0, 0.0, -G), abs=1e-12)
    for _ in range(100):
        p.step(0.005, p.hover_thrust_n, (0.0, 0.0, 0.0))
    s = p.sensors()
    assert s.accel_frd_m_s2 == pytest.approx((0.0, 0.0, -G), abs=1e-12)
    assert s.omega_frd_rad_s == (0.0, 0.0, 0.0)
    assert s.pos_ned_m == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)
    assert s.t_s == pytest.approx(0.5)


def test_free_fall_reads_near_zero() -> None:
    q = qm.from_euler_zyx(2.0, -1.0, 0.5)
    ini = InitialState(pos_ned_m=(0.0, 0.0, -20.0), q_wxyz=q, omega_frd_rad_s=(1.0, -5.0, 0.3))
    p = Plant(V, Scenario(initial=ini, wind=NO_DRAG))
    for _ in range(100):
        p.step(0.005, 0.0, (0.0, 0.0, 0.0))
        assert norm(p.sensors().accel_frd_m_s2) < 1e-12
    # With the default drag the reading stays well under the 3 m/s^2 launch threshold.
    p = Plant(V, Scenario(initial=ini))
    for _ in range(100):
        p.step(0.005, 0.0, (0.0, 0.0, 0.0))
        assert norm(p.sensors().accel_frd_m_s2) < 3.0
    assert norm(p.sensors().accel_frd_m_s2) > 0.0


def test_tilted_hover_thrust_reading() -> None:
    # Whatever the attitude, the accelerometer sees thrust + drag only: -F/m along b3.
    q = qm.from_euler_zyx(0.4, 0.2, 1.0)
    ini = InitialState(pos_ned_m=(0.0, 0.0, -5.0), q_wxyz=q)
    p = Plant(V, Scenario(initial=ini, wind=NO_DRAG,
                          vehicle_overrides={"motor_time_constant_s": 0.0}))
    p.step(0.005, 0.5, (0.0, 0.0, 0.0))
    assert p.sensors().accel_frd_m_s2 == pytest.approx((0.0, 0.0, -0.5 / V.mass_kg), abs=1e-9)


def test_landed_and_held_read_the_reaction() -> None:
    p = Plant(V, Scenario())
    assert p.landed
    p.step(0.005, 0.0, (0.0, 0.0, 0.0))
    assert p.sensors().accel_frd_m_s2 == pytest.approx((0.0, 0.0, -G))
    q = qm.from_euler_zyx(math.radians(-159.556), math.radians(-62.748), math.radians(-169.603))
    ini = InitialState(pos_ned_m=(0.0, 0.0, -1.5), q_wxyz=q, release_time_s=1.0)
    p = Plant(V, Scenario(initial=ini))
    assert p.held and not p.landed
    p.step(0.005, 0.0, (0.0, 0.0, 0.0))
    a = p.sensors().accel_frd_m_s2
    assert norm(a) == pytest.approx(G)
    assert a == pytest.approx(qm.rotate_inverse(q, (0.0, 0.0, -G)), abs=1e-12)


def test_specific_force_rotation() -> None:
    q = qm.from_euler_zyx(0.3, -0.7, 2.0)
    a = (0.5, -1.0, 2.0)
    expect = qm.rotate_inverse(q, (a[0], a[1], a[2] - G))
    assert specific_force_frd(q, a, G) == pytest.approx(expect, abs=1e-12)


def test_noise_bias_statistics_and_determinism() -> None:
    sp = SensorParams(accel_noise_std_m_s2=0.1, gyro_noise_std_rad_s=0.01, pos_noise_std_m=0.002,
                      vel_noise_std_m_s=0.02, accel_bias_m_s2=(0.1, 0.0, 0.0),
                      gyro_bias_rad_s=(0.0, 0.0, -0.01))

    def run(seed: int) -> np.ndarray:
        s = Sensors(sp, np.random.default_rng(seed), G)
        rows = []
        for i in range(5000):
            m = s.measure(i * 0.005, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), qm.IDENTITY,
                          (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            rows.append(m.accel_frd_m_s2 + m.omega_frd_rad_s + m.pos_ned_m + m.vel_ned_m_s)
        return np.array(rows)

    a = run(5)
    assert np.array_equal(a, run(5)) and not np.array_equal(a, run(6))
    mean, std = a.mean(axis=0), a.std(axis=0)
    assert mean[:3] == pytest.approx([0.1, 0.0, -G], abs=0.01)
    assert mean[3:6] == pytest.approx([0.0, 0.0, -0.01], abs=0.001)
    assert std == pytest.approx([0.1] * 3 + [0.01] * 3 + [0.002] * 3 + [0.02] * 3, rel=0.1)


def test_one_sample_delay() -> None:
    s = Sensors(SensorParams(delay_samples=1), np.random.default_rng(0), G)
    first = s.measure(0.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), qm.IDENTITY, (0.0, 0.0, 0.0),
                      (0.0, 0.0, 0.0))
    assert first.pos_ned_m == (1.0, 0.0, 0.0)
    second = s.measure(0.005, (2.0, 0.0, 0.0), (0.0, 0.0, 0.0), qm.IDENTITY, (0.0, 0.0, 0.0),
                       (0.0, 0.0, 0.0))
    assert second.pos_ned_m == (1.0, 0.0, 0.0) and second.t_s == 0.005


def test_sensor_params_validation() -> None:
    with pytest.raises(ConfigError, match=r"sensors\.delay_samples"):
        SensorParams(delay_samples=2)
    with pytest.raises(ConfigError, match=r"sensors\.gyro_noise_std_rad_s"):
        SensorParams(gyro_noise_std_rad_s=-1.0)
    with pytest.raises(ConfigError, match=r"sensors\.accel_bias_m_s2"):
        SensorParams(accel_bias_m_s2=(0.0, 0.0))  # type: ignore[arg-type]
