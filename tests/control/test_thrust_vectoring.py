"""Eq (13) + yaw gives exactly the commanded thrust direction; limits before (13)."""

import math
import random

import pytest

from ude_offboard.control import quaternion as qm
from ude_offboard.control.thrust_vectoring import attitude_from_force, limit_force, tilt_quaternion

MINUS_B3 = (0.0, 0.0, -1.0)


def random_directions(n, seed=1):
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        v = [rng.gauss(0, 1) for _ in range(3)]
        s = math.sqrt(sum(x * x for x in v))
        out.append(tuple(x / s for x in v))
    # near-singular: within 1e-3 .. 1e-12 rad of +b3, and exactly +b3 / -b3
    for k in range(3, 13):
        a = 10.0 ** -k
        phi = rng.uniform(0, 2 * math.pi)
        out.append((math.sin(a) * math.cos(phi), math.sin(a) * math.sin(phi), math.cos(a)))
    out += [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)]
    return out


def test_eq13_maps_minus_b3_onto_r_f_for_every_direction():
    for r in random_directions(5000):
        q = tilt_quaternion(r)
        assert all(math.isfinite(x) for x in q)
        assert qm.qnorm(q) == pytest.approx(1.0, abs=1e-14)
        got = qm.rotate(q, MINUS_B3)
        assert max(abs(a - b) for a, b in zip(got, r, strict=True)) < 1e-12
        assert q[3] == 0.0  # (13) has no rotation about b3


def test_eq13_closed_form_matches_paper_away_from_singularity():
    for r in random_directions(500, seed=2)[:500]:
        c = 1.0 + sum(a * b for a, b in zip(MINUS_B3, r, strict=True))
        if c < 1e-3:
            continue
        k = 1.0 / math.sqrt(2.0 * c)
        cr = (MINUS_B3[1] * r[2] - MINUS_B3[2] * r[1], MINUS_B3[2] * r[0] - MINUS_B3[0] * r[2],
              MINUS_B3[0] * r[1] - MINUS_B3[1] * r[0])
        expect = (c * k, cr[0] * k, cr[1] * k, cr[2] * k)
        assert max(abs(a - b) for a, b in zip(tilt_quaternion(r), expect, strict=True)) < 1e-12


def test_yaw_then_direction():
    rng = random.Random(4)
    for r in random_directions(1000, seed=4):
        f = tuple(-3.0 * x for x in r)  # F_xi = -F r_F
        yaw = rng.uniform(-math.pi, math.pi)
        thrust, q = attitude_from_force(f, yaw)
        assert thrust == pytest.approx(3.0)
        assert max(abs(a - b) for a, b in zip(qm.rotate(q, MINUS_B3), r, strict=True)) < 1e-12
        if r[2] < -0.9:  # near level the heading is psi_r
            assert qm.to_euler_zyx(q)[2] == pytest.approx(yaw, abs=0.5)
    thrust, q = attitude_from_force((0.0, 0.0, 0.618), 0.7)
    assert q == pytest.approx(qm.from_euler_zyx(0.0, 0.0, 0.7), abs=1e-15)
    thrust, q = attitude_from_force((0.0, 0.0, 0.0), 0.0)
    assert thrust == 0.0 and all(math.isfinite(x) for x in q)


def test_limits_keep_thrust_up_and_within_tilt():
    tan_t = math.tan(math.radians(30.0))
    f, tilt, thrust = limit_force((0.0, 0.0, -1.0), 0.05, 1.2, tan_t)  # "thrust down"
    assert f == (0.0, 0.0, 0.05) and thrust and not tilt
    f, tilt, thrust = limit_force((1.0, 0.0, 0.6), 0.05, 1.2, tan_t)
    assert tilt and not thrust
    assert math.atan2(math.hypot(f[0], f[1]), f[2]) == pytest.approx(math.radians(30.0))
    f, tilt, thrust = limit_force((0.0, 0.0, 3.0), 0.05, 1.2, tan_t)
    assert f == (0.0, 0.0, 1.2) and thrust
    f, tilt, thrust = limit_force((0.6, 0.8, 1.0), 0.05, 1.2, math.tan(math.radians(80)))
    assert thrust and math.sqrt(sum(x * x for x in f)) == pytest.approx(1.2)
    assert f[2] == 1.0  # vertical first
    f, tilt, thrust = limit_force((0.01, 0.0, 0.6), 0.05, 1.2, tan_t)
    assert f == (0.01, 0.0, 0.6) and not tilt and not thrust
