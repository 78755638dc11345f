"""Reference model, eq (14): on S^3, converges to q_r, second-order small-angle response."""

import math
import random
from dataclasses import replace

import pytest

from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.reference_model import ReferenceModel

RM = bundled_params().reference_model


def random_unit(rng):
    return qm.normalize(tuple(rng.gauss(0, 1) for _ in range(4)))


@pytest.mark.parametrize("seed", range(20))
def test_stays_on_s3_and_converges(seed):
    rng = random.Random(seed)
    rm = ReferenceModel(replace(RM, a_m1=(100.0, 100.0, 25.0), a_m2=(20.0, 20.0, 10.0)))
    q0 = random_unit(rng)
    q_r = random_unit(rng)
    w0 = tuple(rng.uniform(-10, 10) for _ in range(3))
    q_m, w_m, _ = rm.update(0.005, q_r, q0, w0)
    assert q_m == pytest.approx(q0) and w_m == w0  # starts at the measurement
    for _ in range(3000):  # 15 s
        q_m, w_m, dw = rm.update(0.005, q_r, q0, w0)
        assert abs(qm.qnorm(q_m) - 1.0) < 1e-12
    assert qm.angle_between(q_m, q_r) < 1e-6
    assert max(abs(x) for x in w_m) < 1e-6 and max(abs(x) for x in dw) < 1e-5


def test_q_r_and_minus_q_r_are_the_same_target():
    p = replace(RM, a_m1=(100.0, 100.0, 25.0), a_m2=(20.0, 20.0, 10.0))
    a, b = ReferenceModel(p), ReferenceModel(p)
    q0 = qm.from_euler_zyx(2.5, -0.4, 1.0)
    q_r = qm.from_euler_zyx(0.0, 0.0, 0.3)
    neg = tuple(-x for x in q_r)
    for _ in range(200):
        qa, wa, _ = a.update(0.005, q_r, q0, (0.0, 0.0, 0.0))
        qb, wb, _ = b.update(0.005, neg, q0, (0.0, 0.0, 0.0))
        assert qa == pytest.approx(qb, abs=1e-12) and wa == pytest.approx(wb, abs=1e-12)


def test_small_angle_step_is_the_linear_second_order_response():
    # theta_m'' = -a1 (theta_m - theta_r) - a2 theta_m'; a1 = 100, a2 = 20: critically damped
    # at 10 rad/s, theta_m(t) = theta_r (1 - (1 + 10 t) e^{-10 t}).
    rm = ReferenceModel(replace(RM, a_m1=(100.0, 100.0, 25.0),
                                             a_m2=(20.0, 20.0, 10.0)))
    theta_r = 0.01
    q_r = qm.from_axis_angle((1.0, 0.0, 0.0), theta_r)
    dt = 0.0005
    rm.update(dt, q_r, qm.IDENTITY, (0.0, 0.0, 0.0))
    t = 0.0
    for _ in range(800):
        q_m, _, _ = rm.update(dt, q_r, None, None)
        t += dt
        theta = qm.to_euler_zyx(q_m)[0]
        expect = theta_r * (1.0 - (1.0 + 10.0 * t) * math.exp(-10.0 * t))
        assert theta == pytest.approx(expect, abs=2e-3 * theta_r + 1e-6)


def test_domega_is_eq14_at_the_reported_state():
    p = replace(RM, a_m1=(50.0, 60.0, 70.0), a_m2=(5.0, 6.0, 7.0))
    rm = ReferenceModel(p)
    q_r = qm.from_euler_zyx(0.2, -0.1, 0.4)
    rm.update(0.01, q_r, qm.from_euler_zyx(-0.5, 0.3, 0.0), (1.0, -2.0, 0.5))
    q_m, w_m, dw = rm.update(0.01, q_r)
    e = qm.multiply(qm.conjugate(q_r), q_m)
    for i in range(3):
        assert dw[i] == pytest.approx(-p.a_m1[i] * 2 * e[0] * e[i + 1] - p.a_m2[i] * w_m[i])
