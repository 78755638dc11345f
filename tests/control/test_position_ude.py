"""Position UDE, eqs (5)-(12): closed form, axis modes, initialization, anti-windup."""

from dataclasses import replace

import pytest

from ude_offboard.config import bundled_params
from ude_offboard.control.position_ude import PositionUde
from ude_offboard.control.types import Measurement, Reference

VEH = bundled_params().vehicle
M, G = VEH.mass_kg, VEH.gravity_m_s2


def make(tilt_max_deg=80.0, **kw):
    p = replace(bundled_params().position, k1=(1.0, 2.0, 3.0), k2=(2.0, 3.0, 4.0),
                t_xi_s=(0.1, 0.05, 0.04), tilt_max_deg=tilt_max_deg, **kw)
    return PositionUde(p, VEH), p


def test_hover_at_the_reference_gives_m_g():
    ude, _ = make()
    f = ude.update(0.005, Measurement(pos_ned_m=(1.0, 2.0, -1.0)),
                   Reference(pos_ned_m=(1.0, 2.0, -1.0)))
    assert f == pytest.approx((0.0, 0.0, M * G))


def test_closed_form_of_eq12_and_the_disturbance_estimate():
    ude, p = make(init="zero_state")
    meas = Measurement(pos_ned_m=(0.1, -0.05, -0.9), vel_ned_m_s=(0.02, 0.01, -0.03))
    ref = Reference(pos_ned_m=(0.12, -0.04, -1.0), vel_ned_m_s=(0.0, 0.02, 0.0),
                    acc_ned_m_s2=(0.1, -0.2, 0.05))
    integral = [0.0, 0.0, 0.0]
    for _ in range(4):
        f = ude.update(0.01, meas, ref)
        for i in range(3):
            xe = ref.pos_ned_m[i] - meas.pos_ned_m[i]
            ve = ref.vel_ned_m_s[i] - meas.vel_ned_m_s[i]
            w = p.k1[i] * xe + p.k2[i] * ve
            u = ref.acc_ned_m_s2[i] + w + integral[i] / p.t_xi_s[i] + ve / p.t_xi_s[i]
            g = G if i == 2 else 0.0
            assert f[i] == pytest.approx(M * (g - u), rel=1e-12)
            assert ude.d_xi_law[i] == pytest.approx(-M * (integral[i] + ve) / p.t_xi_s[i])
            integral[i] += w * 0.01


def test_axis_modes_off_and_vel():
    ude, p = make()
    meas = Measurement(pos_ned_m=(0.5, 0.5, -0.5), vel_ned_m_s=(0.1, 0.1, 0.1))
    ref = Reference(pos_ned_m=(0.0, 0.0, -1.0), acc_ned_m_s2=(0.3, 0.0, 0.0),
                    axis_modes=("off", "vel", "pos"))
    f = ude.update(0.005, meas, ref)
    assert f[0] == pytest.approx(-M * 0.3)  # feed-forward only
    # "vel": no position term; zero_estimate init: u = w = k2 v_e
    assert f[1] == pytest.approx(-M * (p.k2[1] * -0.1))
    assert ude.enabled == [False, True, True]


def test_init_policies():
    meas = Measurement(pos_ned_m=(0.0, 0.0, -0.5), vel_ned_m_s=(0.0, 0.0, 0.4))
    ref = Reference(pos_ned_m=(0.0, 0.0, -1.0))
    ve, xe = -0.4, -0.5
    ude, p = make(init="zero_estimate")
    f = ude.update(0.005, meas, ref)
    assert ude.d_xi_hat[2] == 0.0
    assert f[2] == pytest.approx(M * (G - (p.k1[2] * xe + p.k2[2] * ve)))
    ude, p = make(init="zero_state")
    ude.update(0.005, meas, ref)
    assert ude.d_xi_hat[2] == pytest.approx(-M * ve / p.t_xi_s[2])
    ude, p = make(init="bumpless")
    ude.disable((0.0, 0.0, 0.7 * M * G))  # attitude-only stage flew with F = 0.7 m g
    f = ude.update(0.005, meas, ref)
    assert f[2] == pytest.approx(0.7 * M * G)


def test_anti_windup_freezes_integrals_while_limited():
    ude, _ = make(tilt_max_deg=30.0)
    meas = Measurement(pos_ned_m=(-2.0, 0.0, -1.0))  # far: horizontal demand beyond the tilt
    ref = Reference(pos_ned_m=(0.0, 0.0, -1.0))
    for _ in range(100):
        ude.update(0.005, meas, ref)
    assert ude.tilt_limited and not ude.thrust_limited
    frozen = list(ude.integral)
    for _ in range(100):
        ude.update(0.005, meas, ref)
    assert ude.integral[0] == frozen[0] and ude.integral[1] == frozen[1]  # x, y stopped
    assert ude.integral[0] == pytest.approx(0.1 * (9.81 * 0.57735 - 2.0), rel=2e-2)
    ude.update(0.005, Measurement(pos_ned_m=(0.0, 0.0, 50.0)), ref)  # huge climb demand
    assert ude.thrust_limited


def test_a_biased_velocity_estimate_gives_the_predicted_steady_offset():
    """docs/design.md §3.1: with the velocity estimate off by b while the position is right,
    (12) settles where w = K1 xi_e + K2 v_e = 0 with v_e = -b: xi_e = (K2 / K1) b. The law
    keeps the paper's form and trusts the flight stack's estimate (the decision there)."""
    from harness import ClosedLoop

    from ude_offboard.control.cascade import Cascade

    params = bundled_params("default")
    bias = (0.018, -0.018, 0.01)  # m/s, as measured on ArduPilot SITL horizontally

    class BiasedVelocity:
        def __init__(self) -> None:
            self.inner = Cascade(params)

        def update(self, dt_s, meas, ref):
            v = meas.vel_ned_m_s
            return self.inner.update(dt_s, replace(
                meas, vel_ned_m_s=(v[0] + bias[0], v[1] + bias[1], v[2] + bias[2])), ref)

    sim = ClosedLoop(params, controller=BiasedVelocity())
    log = sim.run(8.0, lambda t, m: Reference(pos_ned_m=(0.0, 0.0, -1.0)))
    k1, k2 = params.position.k1, params.position.k2
    p, r = log.pos[-1], log.pos_ref[-1]
    for i in range(3):
        assert p[i] - r[i] == pytest.approx(-(k2[i] / k1[i]) * bias[i], rel=0.02, abs=2e-5)
