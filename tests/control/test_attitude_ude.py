"""Attitude UDE, eqs (19)-(31): closed form, antipodal invariance, saturation."""

import random
from dataclasses import replace

import pytest

from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.attitude_ude import AttitudeUde

VEH = replace(bundled_params().vehicle, torque_max_nm=(10.0, 10.0, 10.0))  # no saturation unless
# asked for


def rand_state(rng):
    q = qm.normalize(tuple(rng.gauss(0, 1) for _ in range(4)))
    q_m = qm.normalize(tuple(rng.gauss(0, 1) for _ in range(4)))
    w = tuple(rng.uniform(-8, 8) for _ in range(3))
    w_m = tuple(rng.uniform(-8, 8) for _ in range(3))
    dw_m = tuple(rng.uniform(-50, 50) for _ in range(3))
    return q, w, q_m, w_m, dw_m


def test_q_e_and_minus_q_e_give_the_same_torque():
    rng = random.Random(7)
    p = bundled_params().attitude
    for _ in range(500):
        q, w, q_m, w_m, dw_m = rand_state(rng)
        a, b, c = AttitudeUde(p, VEH), AttitudeUde(p, VEH), AttitudeUde(p, VEH)
        neg_q = tuple(-x for x in q)
        neg_qm = tuple(-x for x in q_m)
        for _ in range(5):  # also with the integral state built up
            ta = a.update(0.005, q, w, q_m, w_m, dw_m)
            tb = b.update(0.005, neg_q, w, q_m, w_m, dw_m)  # q_e -> -q_e
            tc = c.update(0.005, q, w, neg_qm, w_m, dw_m)  # q_e -> -q_e the other way
            assert tb == pytest.approx(ta, abs=1e-12)
            assert tc == pytest.approx(ta, abs=1e-12)


def test_closed_form_of_eq31():
    rng = random.Random(8)
    p = replace(bundled_params().attitude, c1=(1.0, 2.0, 3.0), c2=(2.0, 3.0, 4.0),
                t_q_s=(0.02, 0.03, 0.05))
    j = VEH.inertia_kg_m2
    for _ in range(100):
        q, w, q_m, w_m, dw_m = rand_state(rng)
        ude = AttitudeUde(p, VEH)
        integral = [0.0, 0.0, 0.0]
        for _ in range(3):
            tau = ude.update(0.01, q, w, q_m, w_m, dw_m)
            qe = qm.multiply(qm.conjugate(q_m), q)
            jw = tuple(j[i] * w[i] for i in range(3))
            gyro = (w[1] * jw[2] - w[2] * jw[1], w[2] * jw[0] - w[0] * jw[2],
                    w[0] * jw[1] - w[1] * jw[0])
            for i in range(3):
                z1 = qe[i + 1]
                alpha = 2 * p.c1[i] * qe[0] * z1
                omega_e = w_m[i] - w[i]  # (16)
                z2 = -omega_e + alpha  # (19)
                wq = p.c2[i] * z2 + 0.5 * qe[0] * z1
                expect = (gyro[i] + j[i] * dw_m[i] - j[i] * wq
                          - j[i] / p.t_q_s[i] * integral[i] - j[i] / p.t_q_s[i] * z2)
                assert tau[i] == pytest.approx(expect, rel=1e-12, abs=1e-15)
                assert ude.u_d_hat[i] == pytest.approx((integral[i] + z2) / p.t_q_s[i])
                integral[i] += wq * 0.01


def test_at_the_reference_the_torque_is_the_feed_forward():
    ude = AttitudeUde(bundled_params().attitude, VEH)
    q = qm.from_euler_zyx(0.3, -0.2, 1.0)
    w = (1.0, -0.5, 0.3)
    tau = ude.update(0.005, q, w, q, w, (2.0, 3.0, -1.0))
    j = VEH.inertia_kg_m2
    jw = tuple(j[i] * w[i] for i in range(3))
    gyro = (w[1] * jw[2] - w[2] * jw[1], w[2] * jw[0] - w[0] * jw[2], w[0] * jw[1] - w[1] * jw[0])
    assert tau == pytest.approx(tuple(gyro[i] + j[i] * d for i, d in
                                      enumerate((2.0, 3.0, -1.0))), abs=1e-15)


def test_saturation_and_frozen_integral():
    veh = bundled_params().vehicle
    ude = AttitudeUde(bundled_params().attitude, veh)
    q = qm.from_axis_angle((1.0, 0.0, 0.0), 2.0)
    for _ in range(10):
        tau = ude.update(0.005, q, (0.0, 0.0, 0.0), qm.IDENTITY, (30.0, 0.0, 0.0),
                         (0.0, 0.0, 0.0))
    assert ude.saturated[0] and abs(tau[0]) == veh.torque_max_nm[0]
    assert ude.integral[0] == 0.0  # frozen while saturated
    assert not ude.saturated[1] and not ude.saturated[2]
