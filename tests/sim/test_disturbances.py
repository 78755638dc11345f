"""Wind drag and gusts, the 6 g coin payload (mass, inertia, CoM torque), injections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.disturbances import (
    COIN_6G,
    Injection,
    Injections,
    PayloadParams,
    Wind,
    WindParams,
    drag_force,
    mass_properties,
)
from sim_vehicle.dynamics import Inputs, angular_acceleration
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import InitialState, Scenario
from ude_offboard.config import bundled_params
from ude_offboard.control.vec import norm
from ude_offboard.errors import ConfigError

V = bundled_params().vehicle
AIR = InitialState(pos_ned_m=(0.0, 0.0, -1.0), motors_at_hover=True)


def test_default_drag_is_a_few_percent_of_weight_at_1p6() -> None:
    w = WindParams(mean_ned_m_s=(1.6, 0.0, 0.0))
    f = drag_force(w, (0.0, 0.0, 0.0), w.mean_ned_m_s)
    weight = V.mass_kg * V.gravity_m_s2
    assert f[0] == pytest.approx(0.008 * 1.6 + 0.006 * 1.6 ** 2)
    assert 0.02 < f[0] / weight < 0.06
    assert f[1] == 0.0 and f[2] == 0.0


def test_wind_drag_force_and_steady_state() -> None:
    w = WindParams(mean_ned_m_s=(1.6, -0.5, 0.0))
    p = Plant(V, Scenario(initial=AIR, wind=w))
    expect = drag_force(w, (0.0, 0.0, 0.0), w.mean_ned_m_s)
    p.step(0.001, p.hover_thrust_n, (0.0, 0.0, 0.0))
    assert p.force_ned_n == pytest.approx(expect, rel=1e-9)
    # The body is blown along until it moves with the air: drag -> 0.
    for _ in range(12000):  # 60 s at hover thrust (level: no horizontal thrust); m/c = 8 s
        p.step(0.005, p.hover_thrust_n, (0.0, 0.0, 0.0))
    v = p.truth.vel_ned_m_s
    assert v[0] == pytest.approx(1.6, abs=0.01) and v[1] == pytest.approx(-0.5, abs=0.01)
    assert norm(p.force_ned_n) < 2e-4


def test_gusts_statistics_and_seed() -> None:
    w = WindParams(mean_ned_m_s=(1.6, 0.0, 0.0), gust_std_m_s=(0.3, 0.3, 0.1),
                   gust_time_constant_s=0.5)

    def series(seed: int) -> np.ndarray:
        wind = Wind(w, np.random.default_rng(seed))
        out = []
        for _ in range(100_000):
            wind.update(1e-3)
            out.append(wind.velocity_ned_m_s)
        return np.array(out)

    a = series(1)
    assert np.array_equal(a, series(1))
    assert not np.array_equal(a, series(2))
    assert a[:, 0].mean() == pytest.approx(1.6, abs=0.1)
    std = a.std(axis=0)
    assert std == pytest.approx([0.3, 0.3, 0.1], rel=0.25)
    # First-order correlation: lag-T autocorrelation ~ e^-1.
    x = a[:, 1] - a[:, 1].mean()
    lag = 500
    rho = float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))
    assert rho == pytest.approx(math.exp(-1.0), abs=0.15)


def test_coin_mass_inertia_and_com_offset() -> None:
    m, j = V.mass_kg, V.inertia_kg_m2
    mp = mass_properties(m, j, COIN_6G)
    mc, (_, y, _) = COIN_6G.mass_kg, COIN_6G.offset_frd_m
    assert mp.mass_kg == pytest.approx(m + mc)
    assert mp.com_offset_frd_m == pytest.approx((0.0, mc * y / (m + mc), 0.0))
    reduced = m * mc / (m + mc)
    assert mp.inertia_kg_m2[0][0] == pytest.approx(j[0] + reduced * y * y)
    assert mp.inertia_kg_m2[1][1] == pytest.approx(j[1])
    assert mp.inertia_kg_m2[2][2] == pytest.approx(j[2] + reduced * y * y)
    assert (mp.inertia_kg_m2[0][0] - j[0]) / j[0] == pytest.approx(0.15, abs=0.01)
    # Off-diagonal: an offset in x and y gives a product of inertia -m_r x y.
    mp2 = mass_properties(m, j, PayloadParams(0.006, (0.03, 0.04, 0.0)))
    assert mp2.inertia_kg_m2[0][1] == pytest.approx(-reduced * 0.03 * 0.04)
    assert mp2.inertia_kg_m2[1][0] == mp2.inertia_kg_m2[0][1]
    # Hover torque = gravity torque of the coin about the geometric centre.
    tau = mp.thrust_torque(mp.mass_kg * V.gravity_m_s2)
    assert tau == pytest.approx((mc * V.gravity_m_s2 * y, 0.0, 0.0))
    assert tau[0] == pytest.approx(2.354e-3, rel=1e-3)
    assert mass_properties(m, j, None).com_offset_frd_m == (0.0, 0.0, 0.0)


def test_coin_in_the_plant_rolls_right_with_expected_acceleration() -> None:
    p = Plant(V, Scenario(initial=AIR, payload=COIN_6G))
    assert p.hover_thrust_n == pytest.approx((V.mass_kg + 0.006) * V.gravity_m_s2)
    hover = p.hover_thrust_n
    p2 = Plant(V, Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -1.0)), payload=COIN_6G))
    p2.motors.thrusts_n = (hover / 4,) * 4
    p2.step(0.001, hover, (0.0, 0.0, 0.0))
    tau = p2.dist_torque_frd_nm
    assert tau == pytest.approx((0.006 * V.gravity_m_s2 * 0.04, 0.0, 0.0), rel=1e-9)
    alpha = angular_acceleration(p2.body_params, (0.0, 0.0, 0.0), Inputs(torque_frd_nm=tau))
    assert p2.truth.omega_frd_rad_s[0] == pytest.approx(alpha[0] * 0.001, rel=1e-6)
    assert p2.truth.omega_frd_rad_s[0] > 0.0  # right side heavy: rolls right
    # Cancelling torque from the rotors holds it level.
    p3 = Plant(V, Scenario(initial=AIR, payload=COIN_6G,
                           vehicle_overrides={"motor_time_constant_s": 0.0}))
    for _ in range(200):
        p3.step(0.005, hover, (-tau[0], 0.0, 0.0))
    assert norm(p3.truth.omega_frd_rad_s) < 1e-9


def test_injections_step_ramp_end() -> None:
    step = Injection("torque", (0.002, 0.002, 0.0), start_s=20.0)
    ramp = Injection("force", (0.0, 0.1, 0.0), start_s=1.0, end_s=3.0, ramp_s=1.0)
    inj = Injections((step, ramp))
    assert inj.torque_frd_nm(19.999) == (0.0, 0.0, 0.0)
    assert inj.torque_frd_nm(20.0) == (0.002, 0.002, 0.0)
    assert inj.torque_frd_nm(1e6) == (0.002, 0.002, 0.0)
    assert inj.force_ned_n(0.5) == (0.0, 0.0, 0.0)
    assert inj.force_ned_n(1.5)[1] == pytest.approx(0.05)
    assert inj.force_ned_n(2.5)[1] == pytest.approx(0.1)
    assert inj.force_ned_n(3.0) == (0.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match=r"injection\.kind"):
        Injection("moment", (0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match=r"injection\.end_s"):
        Injection("force", (0.0, 0.0, 0.0), start_s=2.0, end_s=1.0)


def test_torque_injection_reaches_the_body_at_its_time() -> None:
    sc = Scenario(initial=AIR, injections=(Injection("torque", (0.002, 0.0, 0.0), start_s=0.1),))
    p = Plant(V, sc)
    for _ in range(20):
        p.step(0.005, p.hover_thrust_n, (0.0, 0.0, 0.0))
    assert p.truth.omega_frd_rad_s == (0.0, 0.0, 0.0)
    p.step(0.005, p.hover_thrust_n, (0.0, 0.0, 0.0))
    assert p.dist_torque_frd_nm == pytest.approx((0.002, 0.0, 0.0))
    w = p.truth.omega_frd_rad_s[0]
    assert w == pytest.approx(0.002 / V.inertia_kg_m2[0] * 0.005, rel=1e-6)


def test_wind_params_validation() -> None:
    with pytest.raises(ConfigError, match=r"wind\.mean_ned_m_s"):
        WindParams(mean_ned_m_s=(1.0, 2.0))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"wind\.gust_time_constant_s"):
        WindParams(gust_time_constant_s=0.0)
    with pytest.raises(ConfigError, match=r"payload\.mass_kg"):
        PayloadParams(mass_kg=-1.0)
    assert WindParams(gust_std_m_s=0.2).gust_std_m_s == (0.2, 0.2, 0.2)  # type: ignore[arg-type]


def test_fan_jet_profile() -> None:
    w = WindParams(mean_ned_m_s=(1.6, 0.0, 0.0), jet_width_m=1.2)
    wind = Wind(w, np.random.default_rng(0))
    assert wind.mean_at(0.0, 0.0, -1.0) == pytest.approx((1.6, 0.0, 0.0))
    assert wind.mean_at(-3.0, 0.0, -1.0) == pytest.approx((1.6, 0.0, 0.0))  # along the axis
    assert wind.mean_at(0.5, 1.0, -1.0)[0] == pytest.approx(1.6 * math.exp(-1.0 / 2.88))
    assert wind.mean_at(0.0, 0.0, 0.2)[0] == pytest.approx(1.6 * math.exp(-1.44 / 2.88))
    assert Wind(WindParams(mean_ned_m_s=(1.6, 0.0, 0.0)), np.random.default_rng(0)).mean_at(
        0.0, 5.0, 0.0) == (1.6, 0.0, 0.0)
    with pytest.raises(ConfigError, match=r"wind\.jet_width_m"):
        WindParams(jet_width_m=1.0)
    # In the plant the drag follows the local wind.
    ini = InitialState(pos_ned_m=(0.0, 1.0, -1.0), motors_at_hover=True)
    p = Plant(V, Scenario(initial=ini, wind=w))
    p.step(0.001, p.hover_thrust_n, (0.0, 0.0, 0.0))
    local = wind.mean_at(0.0, 1.0, -1.0)
    assert p.wind_ned_m_s == pytest.approx(local, rel=1e-6)
    assert p.force_ned_n == pytest.approx(drag_force(w, (0.0, 0.0, 0.0), local), rel=1e-9)
