"""Plant: composition, sub-stepping, hand release, determinism, saturation reporting."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_vehicle.disturbances import WindParams
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import InitialState, Scenario, load_scenario
from sim_vehicle.sensors import SensorParams
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.vec import norm

V = bundled_params().vehicle
SCENARIOS = Path(__file__).resolve().parents[2] / "configs" / "scenarios"
AIR = InitialState(pos_ned_m=(0.0, 0.0, -1.0), motors_at_hover=True)


def _noisy_gusty() -> Scenario:
    return Scenario(initial=AIR,
                    wind=WindParams(mean_ned_m_s=(1.6, 0.0, 0.0), gust_std_m_s=(0.3, 0.3, 0.1)),
                    sensors=SensorParams(accel_noise_std_m_s2=0.05, gyro_noise_std_rad_s=0.01))


def _fly(p: Plant, n: int) -> list[tuple]:
    out = []
    for k in range(n):
        p.step(0.005, p.hover_thrust_n * (1.0 + 0.05 * math.sin(0.01 * k)),
               (1e-4 * math.sin(0.03 * k), -1e-4 * math.cos(0.02 * k), 0.0))
        s = p.sensors()
        out.append((s.pos_ned_m, s.vel_ned_m_s, s.q_wxyz, s.omega_frd_rad_s, s.accel_frd_m_s2))
    return out


def test_deterministic_for_a_seed() -> None:
    a = _fly(Plant(V, _noisy_gusty(), seed=7), 400)
    b = _fly(Plant(V, _noisy_gusty(), seed=7), 400)
    c = _fly(Plant(V, _noisy_gusty(), seed=8), 400)
    assert a == b
    assert a != c


def test_hover_holds_and_time_is_exact() -> None:
    p = Plant(V, Scenario(initial=AIR))
    for _ in range(1000):
        p.step(0.005, p.hover_thrust_n, (0.0, 0.0, 0.0))
    assert p.t_ns == 5_000_000_000 and p.t_s == 5.0
    assert p.physics_steps == 5000
    assert p.truth.pos_ned_m == pytest.approx((0.0, 0.0, -1.0), abs=1e-9)
    assert p.motor_outputs == pytest.approx((V.hover_thrust_n / 4 / V.rotor_thrust_max_n,) * 4)
    assert not p.saturated and not p.landed and not p.held


def test_non_multiple_control_period() -> None:
    p = Plant(V, Scenario(initial=AIR))
    p.step(0.0047, p.hover_thrust_n, (0.0, 0.0, 0.0))
    assert p.physics_steps == 5 and p.t_ns == 4_700_000
    p.step(0.0002, p.hover_thrust_n, (0.0, 0.0, 0.0))
    assert p.physics_steps == 6 and p.t_ns == 4_900_000
    # Same physics whatever the split: free fall from rest, no drag.
    nd = WindParams(drag_linear_n_s_m=0.0, drag_quadratic_n_s2_m2=0.0)
    ini = InitialState(pos_ned_m=(0.0, 0.0, -10.0))
    p1, p2 = Plant(V, Scenario(initial=ini, wind=nd)), Plant(V, Scenario(initial=ini, wind=nd))
    for _ in range(100):
        p1.step(0.005, 0.0, (0.0, 0.0, 0.0))
    for _ in range(77):
        p2.step(0.5 / 77, 0.0, (0.0, 0.0, 0.0))
    assert p2.truth.pos_ned_m[2] == pytest.approx(p1.truth.pos_ned_m[2], abs=1e-12)
    assert p1.truth.pos_ned_m[2] == pytest.approx(-10.0 + 0.5 * 9.81 * 0.25, abs=1e-12)
    with pytest.raises(ValueError):
        p1.step(0.0, 0.0, (0.0, 0.0, 0.0))


def test_step_rotors_matches_step() -> None:
    p1, p2 = Plant(V, Scenario(initial=AIR)), Plant(V, Scenario(initial=AIR))
    tau = (2e-4, -1e-4, 5e-5)
    rotors = p1.mixer.mix_unlimited(0.65, tau)
    for _ in range(100):
        p1.step(0.005, 0.65, tau)
        p2.step_rotors(0.005, rotors)
    assert p1.truth == p2.truth
    assert p1.rotor_commands_n == pytest.approx(rotors)
    assert p1.thrust_n == pytest.approx(0.65) and p1.torque_frd_nm == pytest.approx(tau)
    p2.step_rotors(0.005, (1.0, 0.0, 0.0, 0.0))
    assert p2.saturated and p2.saturation.rotor


def test_saturation_reported() -> None:
    p = Plant(V, Scenario(initial=AIR))
    p.step(0.005, p.hover_thrust_n, (0.0, 0.0, 0.01))  # 3x the yaw authority
    assert p.saturated and p.saturation.yaw and not p.saturation.roll_pitch
    p.step(0.005, p.hover_thrust_n, (0.0, 0.0, 0.0))
    assert not p.saturated


def test_hand_release_and_launch_detection() -> None:
    sc = load_scenario(SCENARIOS / "case1_toss.toml")
    p = Plant(V, sc)
    q0 = sc.initial.q_wxyz
    # The toss waits for the vehicle to be armed in OFFBOARD: held however long that takes.
    assert sc.initial.release_after == "armed_offboard"
    for _ in range(400):
        p.step(0.005, 0.0, (0.0, 0.0, 0.0))
    assert p.held and p.sensors().pos_ned_m == sc.initial.pos_ned_m
    t_armed = p.t_s
    p.start_release_clock()  # what the endpoint does on the first tick armed in OFFBOARD
    while p.t_s < t_armed + 2.39:
        p.step(0.005, 0.0, (0.0, 0.0, 0.0))
        s = p.sensors()
        assert p.held and s.pos_ned_m == sc.initial.pos_ned_m and s.q_wxyz == q0
        assert abs(norm(s.accel_frd_m_s2) - 9.81) < 0.5  # noisy, but |a| ~ g in the hand
    window = []
    for _ in range(8):
        p.step(0.005, 0.0, (0.0, 0.0, 0.0))
        window.append(norm(p.sensors().accel_frd_m_s2))
    assert not p.held
    assert p.truth.omega_frd_rad_s == pytest.approx(sc.initial.omega_frd_rad_s, abs=0.05)
    assert p.truth.vel_ned_m_s[2] < 0.0  # tossed upwards
    assert sum(window[-4:]) / 4 < 3.0  # the paper's launch threshold over 20 ms
    # Uncontrolled, it reaches the ground within about 0.8 s, hard.
    while not p.landed and p.t_s < t_armed + 5.0:
        p.step(0.005, 0.0, (0.0, 0.0, 0.0))
    assert p.landed and p.touchdown is not None and p.touchdown.hard
    assert 2.9 < p.touchdown.t_s - t_armed < 3.4
    assert p.truth.pos_ned_m[2] == 0.0


def test_take_off_and_gentle_landing() -> None:
    p = Plant(V, Scenario())
    assert p.landed
    for _ in range(200):  # 1 s at 1.2 m g
        p.step(0.005, 1.2 * p.hover_thrust_n, (0.0, 0.0, 0.0))
    assert not p.landed and p.truth.pos_ned_m[2] < -0.5
    while not p.landed:  # settle to a slow descent and touch down
        vz = p.truth.vel_ned_m_s[2]
        p.step(0.005, p.hover_thrust_n * (1.0 + 2.0 * (vz - 0.3)), (0.0, 0.0, 0.0))
    assert p.touchdown is not None and not p.touchdown.hard
    assert p.touchdown.speed_m_s < 0.4
    assert p.sensors().accel_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81))


def test_case3_coin_step_scenario() -> None:
    sc = load_scenario(SCENARIOS / "case3_coin_step.toml")
    p = Plant(V, sc)
    assert p.hover_thrust_n == pytest.approx(0.069 * 9.81)
    assert p.vehicle == V  # the coin is a payload, the nominal vehicle is unchanged
    assert p.mass.inertia_kg_m2[0][0] > 1.1 * V.inertia_kg_m2[0]
    (inj,) = sc.injections
    p._t_ns = round(inj.start_s * 1e9) - 5_000_000  # jump to just before the step (test only)
    p.step(0.005, 0.0, (0.0, 0.0, 0.0))
    assert p.dist_torque_frd_nm == (0.0, 0.0, 0.0)
    p.step(0.005, 0.0, (0.0, 0.0, 0.0))
    p.step(0.005, 0.0, (0.0, 0.0, 0.0))
    assert p.dist_torque_frd_nm == pytest.approx((0.002, 0.002, 0.0))  # on the ground: no CoM


def test_truth_and_airborne_tilted_start() -> None:
    q = qm.from_euler_zyx(0.3, 0.0, 0.0)
    p = Plant(V, Scenario(initial=InitialState(pos_ned_m=(1.0, 2.0, -3.0), q_wxyz=q,
                                               vel_ned_m_s=(0.5, 0.0, 0.0))))
    t = p.truth
    assert t.pos_ned_m == (1.0, 2.0, -3.0) and t.vel_ned_m_s == (0.5, 0.0, 0.0)
    assert t.q_wxyz == pytest.approx(q)
    assert not p.landed


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_runs(path: Path) -> None:
    p = Plant(V, load_scenario(path), seed=1)
    for _ in range(200):
        p.step(0.005, p.hover_thrust_n, (0.0, 0.0, 0.0))
        s = p.sensors()
        assert all(math.isfinite(x) for x in (*s.pos_ned_m, *s.vel_ned_m_s, *s.q_wxyz,
                                              *s.omega_frd_rad_s, *s.accel_frd_m_s2))
        assert p.truth.pos_ned_m[2] <= 0.0
    assert p.t_s == pytest.approx(1.0)
