"""Quaternion operations (Hamilton, scalar first, body FRD -> NED) against known rotations."""

import math
import random

import pytest

from ude_offboard.control import quaternion as qm


def close(a, b, tol=1e-12):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def test_rotate_known_rotations():
    qz = qm.from_axis_angle((0.0, 0.0, 1.0), math.pi / 2)  # yaw +90 deg: nose from north to east
    assert close(qm.rotate(qz, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0))
    qx = qm.from_axis_angle((1.0, 0.0, 0.0), math.pi / 2)  # roll right 90 deg
    assert close(qm.rotate(qx, (0.0, 1.0, 0.0)), (0.0, 0.0, 1.0))  # right wing points down
    qy = qm.from_axis_angle((0.0, 1.0, 0.0), math.pi / 2)  # pitch up 90 deg
    assert close(qm.rotate(qy, (1.0, 0.0, 0.0)), (0.0, 0.0, -1.0))  # nose points up
    assert close(qm.rotate_inverse(qz, (0.0, 1.0, 0.0)), (1.0, 0.0, 0.0))


def test_multiply_matches_paper_formula_and_composes():
    rng = random.Random(3)
    for _ in range(200):
        q = qm.normalize(tuple(rng.gauss(0, 1) for _ in range(4)))
        p = qm.normalize(tuple(rng.gauss(0, 1) for _ in range(4)))
        v = tuple(rng.gauss(0, 1) for _ in range(3))
        # q (x) p = [q0 p0 - qv.pv, q0 pv + p0 qv + qv x pv]
        qv, pv = q[1:], p[1:]
        cr = (qv[1] * pv[2] - qv[2] * pv[1], qv[2] * pv[0] - qv[0] * pv[2],
              qv[0] * pv[1] - qv[1] * pv[0])
        expect = (q[0] * p[0] - sum(a * b for a, b in zip(qv, pv, strict=True)),
                  *(q[0] * pv[i] + p[0] * qv[i] + cr[i] for i in range(3)))
        assert close(qm.multiply(q, p), expect)
        # rotating by q (x) p = rotating by p, then by q
        assert close(qm.rotate(qm.multiply(q, p), v), qm.rotate(q, qm.rotate(p, v)), 1e-12)
        # the sandwich product of Section II.A
        full = qm.multiply(qm.multiply(q, (0.0, *v)), qm.conjugate(q))
        assert abs(full[0]) < 1e-12 and close(full[1:], qm.rotate(q, v), 1e-12)
        assert close(qm.multiply(q, qm.conjugate(q)), qm.IDENTITY, 1e-12)
        # q and -q are the same rotation
        assert close(qm.rotate(tuple(-x for x in q), v), qm.rotate(q, v), 1e-12)


def test_axis_angle_round_trip():
    axis, angle = qm.to_axis_angle(qm.from_axis_angle((0.0, 3.0, 4.0), 1.2))
    assert close(axis, (0.0, 0.6, 0.8)) and angle == pytest.approx(1.2)
    assert qm.to_axis_angle(qm.IDENTITY) == ((1.0, 0.0, 0.0), 0.0)
    assert qm.from_axis_angle((0.0, 0.0, 0.0), 1.0) == qm.IDENTITY


def test_exp_map_integration_is_exact_for_constant_rate():
    w = (0.3, -1.1, 2.0)
    q = qm.IDENTITY
    for _ in range(1000):
        q = qm.integrate(q, w, 0.001)
    n = math.sqrt(sum(x * x for x in w))
    expect = qm.from_axis_angle(w, n * 1.0)
    assert close(q, expect, 1e-10)
    assert qm.qnorm(q) == pytest.approx(1.0, abs=1e-15)
    assert close(qm.exp_map((0.0, 0.0, 0.0), 0.01), qm.IDENTITY)
    # tiny rates take the Taylor branch and stay consistent
    tiny = qm.exp_map((1e-9, 0.0, 0.0), 1.0)
    assert tiny[1] == pytest.approx(0.5e-9, rel=1e-9)


def test_derivative_is_eq3():
    q = qm.normalize((0.9, 0.1, -0.3, 0.2))
    w = (0.5, -0.2, 1.0)
    d = qm.derivative(q, w)
    # eq (3): 1/2 [-qv.w, q0 w + qv x w]
    qv = q[1:]
    cr = (qv[1] * w[2] - qv[2] * w[1], qv[2] * w[0] - qv[0] * w[2], qv[0] * w[1] - qv[1] * w[0])
    expect = (-0.5 * sum(a * b for a, b in zip(qv, w, strict=True)),
              *(0.5 * (q[0] * w[i] + cr[i]) for i in range(3)))
    assert close(d, expect)
    h = 1e-6
    num = tuple((a - b) / h for a, b in zip(qm.multiply(q, qm.exp_map(w, h)), q, strict=True))
    assert close(num, d, 1e-6)


def test_euler_zyx_round_trip_and_convention():
    rng = random.Random(5)
    for _ in range(300):
        e = (rng.uniform(-3.1, 3.1), rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1))
        q = qm.from_euler_zyx(*e)
        assert close(qm.to_euler_zyx(q), e, 1e-9)
        # ZYX: yaw, then pitch, then roll
        expect = qm.multiply(qm.multiply(qm.from_axis_angle((0, 0, 1), e[2]),
                                         qm.from_axis_angle((0, 1, 0), e[1])),
                             qm.from_axis_angle((1, 0, 0), e[0]))
        assert close(q, expect, 1e-12)


def test_tilt_angle_normalize():
    assert qm.tilt_rad(qm.IDENTITY) == 0.0
    assert qm.tilt_rad(qm.from_euler_zyx(0.3, 0.0, 2.0)) == pytest.approx(0.3)
    assert qm.tilt_rad(qm.from_axis_angle((1, 0, 0), math.pi)) == pytest.approx(math.pi)
    assert qm.normalize((0.0, 0.0, 0.0, 0.0)) == qm.IDENTITY
    assert qm.normalize((2.0, 0.0, 0.0, 0.0)) == qm.IDENTITY
    q = qm.from_axis_angle((0, 0, 1), 0.4)
    assert qm.angle_between(q, tuple(-x for x in q)) == pytest.approx(0.0, abs=1e-7)
    assert qm.angle_between(qm.IDENTITY, q) == pytest.approx(0.4)
    with pytest.raises(ValueError):
        qm.quat((1.0, 0.0))
