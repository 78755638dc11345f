"""X-quad mixer (allocation matrix and inverse), saturation priority, motor lag."""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from sim_vehicle.vehicle import Mixer, Motors
from ude_offboard.config import bundled_params

V = bundled_params().vehicle
MIX = Mixer(V)
A = V.arm_length_m * math.sqrt(0.5)


def test_rotor_geometry_signs() -> None:
    # PX4 quad X: 1 front-right CCW, 2 back-left CCW, 3 front-left CW, 4 back-right CW.
    f, tau = MIX.unmix((0.1, 0.0, 0.0, 0.0))  # front-right pushes up
    assert f == pytest.approx(0.1)
    assert tau[0] < 0.0 and tau[1] > 0.0 and tau[2] > 0.0  # roll left, nose up, CCW -> yaw +
    _, tau = MIX.unmix((0.0, 0.0, 0.1, 0.0))  # front-left (CW)
    assert tau[0] > 0.0 and tau[1] > 0.0 and tau[2] < 0.0
    _, tau = MIX.unmix((0.0, 0.1, 0.0, 0.0))  # back-left (CCW)
    assert tau[0] > 0.0 and tau[1] < 0.0 and tau[2] > 0.0
    _, tau = MIX.unmix((0.0, 0.0, 0.0, 0.1))  # back-right (CW)
    assert tau[0] < 0.0 and tau[1] < 0.0 and tau[2] < 0.0
    # Magnitudes: arm at 45 deg, drag torque ratio.
    _, tau = MIX.unmix((0.1, 0.0, 0.0, 0.0))
    assert tau == pytest.approx((-0.1 * A, 0.1 * A, 0.1 * V.rotor_torque_per_thrust_m))


def test_max_torques_match_wire_normalization() -> None:
    t = V.rotor_thrust_max_n
    _, tau = MIX.unmix((0.0, t, t, 0.0))
    assert tau[0] == pytest.approx(V.torque_max_nm[0], rel=1e-4)
    _, tau = MIX.unmix((t, 0.0, t, 0.0))
    assert tau[1] == pytest.approx(V.torque_max_nm[1], rel=1e-4)
    _, tau = MIX.unmix((t, t, 0.0, 0.0))
    assert tau[2] == pytest.approx(V.torque_max_nm[2], rel=1e-4)
    assert MIX.unmix((t, t, t, t))[0] == pytest.approx(V.thrust_max_n)


def test_allocation_matrix_and_inverse() -> None:
    b, bi = MIX.matrix, MIX.inverse_matrix
    for i in range(4):
        for j in range(4):
            assert sum(b[i][m] * bi[m][j] for m in range(4)) == pytest.approx(float(i == j))
    rotors = (0.1, 0.2, 0.05, 0.15)
    f, tau = MIX.unmix(rotors)
    assert [sum(b[i][j] * rotors[j] for j in range(4)) for i in range(4)] == pytest.approx(
        [f, *tau])
    w = (0.6, 1e-3, -2e-3, 5e-4)
    assert [sum(bi[i][j] * w[j] for j in range(4)) for i in range(4)] == pytest.approx(
        list(MIX.mix_unlimited(w[0], w[1:])))


def test_mixer_round_trips() -> None:
    rng = random.Random(3)
    for _ in range(500):
        rotors = tuple(rng.uniform(0.0, V.rotor_thrust_max_n) for _ in range(4))
        f, tau = MIX.unmix(rotors)  # type: ignore[arg-type]
        back, sat = MIX.mix(f, tau)
        assert not sat.any
        assert back == pytest.approx(rotors, abs=1e-12)
        f2, tau2 = MIX.unmix(back)
        assert f2 == pytest.approx(f, abs=1e-12)
        assert tau2 == pytest.approx(tau, abs=1e-15)
    assert MIX.mix_unlimited(0.6, (1e-3, -2e-3, 5e-4)) == pytest.approx(
        MIX.mix(0.6, (1e-3, -2e-3, 5e-4))[0], abs=1e-15)


def test_yaw_gives_way_first() -> None:
    hover = V.hover_thrust_n
    rp = (0.004, -0.003, 0.0)
    rotors, sat = MIX.mix(hover, (rp[0], rp[1], 0.05))  # impossible yaw
    f, tau = MIX.unmix(rotors)
    assert sat.yaw and not sat.roll_pitch and not sat.thrust
    assert f == pytest.approx(hover) and tau[0] == pytest.approx(rp[0])
    assert tau[1] == pytest.approx(rp[1])
    assert 0.0 < tau[2] < 0.05  # as much yaw as fits, same sign
    assert all(V.rotor_thrust_min_n <= r <= V.rotor_thrust_max_n for r in rotors)


def test_thrust_gives_way_before_roll_pitch() -> None:
    rotors, sat = MIX.mix(1.15, (0.01, 0.0, 0.0))  # near full thrust + roll
    f, tau = MIX.unmix(rotors)
    assert sat.thrust and not sat.roll_pitch
    assert tau[0] == pytest.approx(0.01) and f < 1.15
    rotors, sat = MIX.mix(0.02, (0.0, -0.008, 0.0))  # airmode: thrust raised to keep pitch
    f, tau = MIX.unmix(rotors)
    assert sat.thrust and tau[1] == pytest.approx(-0.008) and f > 0.02


def test_roll_pitch_scaled_keeping_direction() -> None:
    rotors, sat = MIX.mix(0.6, (0.05, 0.03, 0.0))  # beyond the 0.0265 N m authority
    f, tau = MIX.unmix(rotors)
    assert sat.roll_pitch
    assert tau[1] / tau[0] == pytest.approx(0.03 / 0.05)
    assert max(rotors) == pytest.approx(V.rotor_thrust_max_n)
    assert min(rotors) == pytest.approx(V.rotor_thrust_min_n)
    assert f == pytest.approx(0.6)


def test_non_finite_and_clip() -> None:
    rotors, sat = MIX.mix(math.nan, (0.0, 0.0, 0.0))
    assert sat.any and rotors == (0.0,) * 4
    rotors, sat = MIX.clip((0.5, -0.1, 0.1, math.nan))
    assert sat.rotor and rotors == (V.rotor_thrust_max_n, 0.0, 0.1, 0.0)
    rotors, sat = MIX.clip((0.1, 0.1, 0.1, 0.1))
    assert not sat.any


def test_motor_lag_first_order() -> None:
    m = Motors(V)
    tau = V.motor_time_constant_s
    h = 1e-3
    for _ in range(round(tau / h)):
        m.update(h, (0.2, 0.1, 0.0, 0.2))
    assert m.thrusts_n[0] == pytest.approx(0.2 * (1.0 - math.exp(-1.0)), rel=1e-9)
    assert m.thrusts_n[1] == pytest.approx(0.1 * (1.0 - math.exp(-1.0)), rel=1e-9)
    assert m.thrusts_n[2] == 0.0
    m0 = Motors(dataclasses.replace(V, motor_time_constant_s=0.0))
    assert m0.update(h, (0.2, 0.1, 0.0, 0.2)) == (0.2, 0.1, 0.0, 0.2)
