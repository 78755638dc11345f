"""The comparison controller of Case III (hybrid.py): signs, frames, hysteresis, closed loops."""

from __future__ import annotations

import math
import random
from dataclasses import asdict, replace
from pathlib import Path

import pytest
from harness import ClosedLoop, hover_at, lissajous

from sim_vehicle.dynamics import Inputs, RigidBody, RigidBodyParams, RigidBodyState
from ude_offboard.config import bundled_params
from ude_offboard.control import load_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.hybrid import (
    HybridAttitude,
    HybridParams,
    HybridPosition,
    saturate,
)
from ude_offboard.control.types import Measurement, Reference
from ude_offboard.control.vec import cross
from ude_offboard.errors import ConfigError

VEHICLE = bundled_params().vehicle
PAPER_HYBRID = bundled_params("paper").hybrid  # Case III of [1] as printed
DEFAULT_HYBRID = bundled_params().hybrid  # re-tuned for the Mambo (hybrid.py, item 7)
M = VEHICLE.mass_kg
G = VEHICLE.gravity_m_s2
J = VEHICLE.inertia_kg_m2


def test_defaults_are_the_papers_case_iii_values() -> None:
    p = PAPER_HYBRID
    assert p.k1 == (70.0, 70.0, 10.0) and p.k2 == (0.01, 0.01, 0.3)
    assert p.lambda1 == (10.0, 10.0, 10.0) and p.lambda2 == (10.0, 10.0, 10.0)
    assert p.delta == 0.15 and p.j_u == (0.01, 0.01, 0.02)
    assert p.kp == (0.03, 0.03, 0.01) and p.kd == (0.06, 0.06, 0.02)
    assert p.jump_energy_max == pytest.approx(2 * 0.15 * 0.06)
    assert replace(PAPER_HYBRID, **asdict(p)) == p
    assert DEFAULT_HYBRID.k2 == (0.504, 0.504, 0.756)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"k1": [1.0, -1.0, 1.0]}, "hybrid.k1[1]"),
        ({"k2": [1.0, 2.0]}, "hybrid.k2"),
        ({"lambda2": "big"}, "hybrid.lambda2"),
        ({"kp": [0.1, float("nan"), 0.1]}, "hybrid.kp[1]"),
        ({"delta": 0.0}, "hybrid.delta"),
        ({"delta": 1.0}, "hybrid.delta"),
        ({"delta": True}, "hybrid.delta"),
        ({"energy_gate": "yes"}, "hybrid.energy_gate"),
        ({"jump_energy_max": -1.0}, "hybrid.jump_energy_max"),
    ],
)
def test_invalid_params_name_the_key(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError) as e:
        replace(PAPER_HYBRID, **kwargs)
    assert e.value.key == key


def test_saturation_function() -> None:
    assert [saturate(x) for x in (-3.0, -1.0, -0.2, 0.0, 0.7, 1.0, 9.0)] == [
        -1.0, -1.0, -0.2, 0.0, 0.7, 1.0, 1.0]


# --- position law -------------------------------------------------------------------------

def test_hover_force_is_weight_up() -> None:
    pos = HybridPosition(PAPER_HYBRID, VEHICLE)
    f = pos.update(0.005, Measurement(pos_ned_m=(0, 0, -1)), Reference(pos_ned_m=(0, 0, -1)))
    assert f == pytest.approx((0.0, 0.0, M * G))
    f = pos.update(0.005, Measurement(pos_ned_m=(0, 0, -1)),
                   Reference(pos_ned_m=(0, 0, -1), acc_ned_m_s2=(1.0, -2.0, 0.5)))
    assert f == pytest.approx((-M, 2 * M, M * (G - 0.5)))


@pytest.mark.parametrize("params", [PAPER_HYBRID, DEFAULT_HYBRID])
def test_feedback_is_stabilizing(params: HybridParams) -> None:
    """Unsaturated: d(v_e)/dt = -(k2/m) (v_e + k1 xi_e) with dv/dt = g - F_xi/m (eq 6)."""
    pos = HybridPosition(params, VEHICLE)
    xi_e = (0.004, -0.003, 0.002)
    v_e = (-0.01, 0.02, 0.015)
    meas = Measurement(pos_ned_m=tuple(-x for x in xi_e), vel_ned_m_s=tuple(-v for v in v_e))
    f = pos.update(0.005, meas, Reference())
    assert pos.saturated == ()
    dv = (-f[0] / M, -f[1] / M, G - f[2] / M)
    for i in range(3):
        expected = -(params.k2[i] / M) * (v_e[i] + params.k1[i] * xi_e[i])
        assert -dv[i] == pytest.approx(expected, rel=1e-9)
    # Physically: below the reference (z larger) the law asks for more than the weight.
    f = pos.update(0.005, Measurement(pos_ned_m=(0, 0, -0.9)), Reference(pos_ned_m=(0, 0, -1)))
    assert f[2] > M * G
    # North of the reference: the thrust (-F_xi) points south.
    f = pos.update(0.005, Measurement(pos_ned_m=(0.1, 0, -1)), Reference(pos_ned_m=(0, 0, -1)))
    assert -f[0] < 0.0


def test_nested_saturation_levels() -> None:
    p = DEFAULT_HYBRID
    pos = HybridPosition(p, VEHICLE)
    # Large position error, zero velocity: inner term saturates at lambda1, the force at
    # k2 lambda1 < lambda2.
    f = pos.update(0.005, Measurement(pos_ned_m=(-5.0, 0, -1)), Reference(pos_ned_m=(0, 0, -1)))
    assert "hybrid.inner[0]" in pos.saturated and "hybrid.outer[0]" not in pos.saturated
    assert -f[0] == pytest.approx(p.k2[0] * p.lambda1[0])
    # And a large velocity error saturates the force at lambda2.
    f = pos.update(0.005, Measurement(vel_ned_m_s=(0, -20.0, 0)), Reference())
    assert "hybrid.outer[1]" in pos.saturated
    assert -f[1] == pytest.approx(p.lambda2[1])


def test_axis_modes() -> None:
    pos = HybridPosition(DEFAULT_HYBRID, VEHICLE)
    meas = Measurement(pos_ned_m=(0.5, -0.5, -0.5), vel_ned_m_s=(0.1, 0.2, 0.3))
    ref = Reference(pos_ned_m=(0, 0, -1), acc_ned_m_s2=(0.1, 0.0, 0.0),
                    axis_modes=("off", "vel", "pos"))
    f = pos.update(0.005, meas, ref)
    assert f[0] == pytest.approx(-M * 0.1)  # feed-forward only
    vel_only = HybridPosition(DEFAULT_HYBRID, VEHICLE).update(
        0.005, Measurement(vel_ned_m_s=(0.1, 0.2, 0.3)), Reference(axis_modes=("pos",) * 3))
    assert f[1] == pytest.approx(vel_only[1])  # position error ignored
    assert pos.xi_e[1] == 0.0 and pos.xi_e[2] == pytest.approx(-0.5)


# --- attitude law ------------------------------------------------------------------------

def random_quat(rng: random.Random) -> qm.Quat:
    return qm.normalize(tuple(rng.gauss(0.0, 1.0) for _ in range(4)))


def random_vec(rng: random.Random, s: float) -> tuple[float, float, float]:
    return (rng.uniform(-s, s), rng.uniform(-s, s), rng.uniform(-s, s))


def test_error_kinematics_frame_choice() -> None:
    """With w~* = w - R(q_e)' w_d, dq_e/dt = 1/2 q_e (x) [0, w~*] exactly."""
    rng = random.Random(3)
    att = HybridAttitude(PAPER_HYBRID, VEHICLE)
    h = 1e-6
    for _ in range(50):
        q, q_d = random_quat(rng), random_quat(rng)
        w, w_d = random_vec(rng, 4.0), random_vec(rng, 4.0)
        att.update(0.005, q, w, q_d, w_d, (0.0, 0.0, 0.0))
        q_e, wt = att.q_e, att.omega_tilde
        q2, qd2 = qm.integrate(q, w, h), qm.integrate(q_d, w_d, h)
        q_e2 = qm.multiply(qm.conjugate(qd2), q2)
        fd = tuple((a - b) / h for a, b in zip(q_e2, q_e, strict=True))
        assert fd == pytest.approx(qm.derivative(q_e, wt), abs=1e-4)


def test_following_the_desired_motion_with_an_offset_gives_zero_rate_error() -> None:
    rng = random.Random(5)
    att = HybridAttitude(PAPER_HYBRID, VEHICLE)
    for _ in range(20):
        q_d, q_c = random_quat(rng), random_quat(rng)
        w_d = random_vec(rng, 3.0)
        w = qm.rotate_inverse(q_c, w_d)  # body of q = q_d (x) q_c rotating with q_d
        att.update(0.005, qm.multiply(q_d, q_c), w, q_d, w_d, (0.0, 0.0, 0.0))
        assert att.omega_tilde == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_feed_forward_on_the_reference_is_the_printed_one() -> None:
    """At q = q_d, w = w_d: tau = J dw_r - S(J w_r) w_r = J dw_r + w_r x J w_r."""
    rng = random.Random(7)
    att = HybridAttitude(PAPER_HYBRID, VEHICLE)
    for _ in range(20):
        q_d = random_quat(rng)
        w_d, dw_d = random_vec(rng, 5.0), random_vec(rng, 20.0)
        tau = att.update(0.005, q_d, w_d, q_d, w_d, dw_d)
        jw = (J[0] * w_d[0], J[1] * w_d[1], J[2] * w_d[2])
        g = cross(w_d, jw)
        expected = tuple(J[i] * dw_d[i] + g[i] for i in range(3))
        assert tau == pytest.approx(expected, abs=1e-15)


def test_torque_signs_and_units() -> None:
    p = PAPER_HYBRID
    att = HybridAttitude(p, VEHICLE)
    # Rolled +10 deg right: the law rolls back left, kp sin(5 deg) N m.
    q = qm.from_axis_angle((1.0, 0.0, 0.0), math.radians(10.0))
    tau = att.update(0.005, q, (0, 0, 0), qm.IDENTITY, (0, 0, 0), (0, 0, 0))
    assert tau[0] == pytest.approx(-p.kp[0] * math.sin(math.radians(5.0)))
    assert tau[1] == pytest.approx(0.0) and tau[2] == pytest.approx(0.0)
    # A rate error is damped with kp kd N m s/rad.
    att.reset()
    tau = att.update(0.005, qm.IDENTITY, (0.0, 1.0, 0.0), qm.IDENTITY, (0, 0, 0), (0, 0, 0))
    assert tau[1] == pytest.approx(-p.kp[1] * p.kd[1])
    # The printed attitude gains are a well-damped loop for the Mambo's inertia (docstring
    # item 7): roll/pitch natural frequency 14-16 rad/s, damping ratio 0.85-1.
    for i in (0, 1):
        wn = math.sqrt(p.kp[i] / (2.0 * J[i]))
        zeta = p.kp[i] * p.kd[i] / J[i] / (2.0 * wn)
        assert 14.0 < wn < 16.5 and 0.85 < zeta < 1.0


def test_antipodal_quaternions_give_the_same_torque() -> None:
    rng = random.Random(11)
    for _ in range(50):
        q, q_d = random_quat(rng), random_quat(rng)
        w, w_d, dw_d = random_vec(rng, 3.0), random_vec(rng, 3.0), random_vec(rng, 3.0)
        a = HybridAttitude(PAPER_HYBRID, VEHICLE)
        b = HybridAttitude(PAPER_HYBRID, VEHICLE)
        ta = a.update(0.005, q, w, q_d, w_d, dw_d)
        tb = b.update(0.005, tuple(-x for x in q), w, q_d, w_d, dw_d)
        assert ta == pytest.approx(tb, abs=1e-12)
        assert a.h == -b.h or abs(a.q_e[0]) < 1e-12


def attitude_with_error(q_e0_sign: float, angle_rad: float, axis=(0.3, -0.5, 0.8)) -> qm.Quat:
    q = qm.from_axis_angle(axis, angle_rad)
    return q if q_e0_sign >= 0 or q[0] < 0 else tuple(-x for x in q)


def test_h_jumps_when_it_should() -> None:
    att = HybridAttitude(PAPER_HYBRID, VEHICLE)
    zero = (0.0, 0.0, 0.0)
    # First update: h = sgn(q_e0).
    att.update(0.005, qm.from_axis_angle((1, 0, 0), 2.0), zero, qm.IDENTITY, zero, zero)
    assert att.h == 1 and att.q_e[0] > 0 and att.jumps == 0
    # q_e0 = cos(angle/2): inside the hysteresis band (h q_e0 = -0.1 > -delta): no jump.
    q_in = qm.from_axis_angle((1, 0, 0), 2.0 * math.acos(-0.1))
    att.update(0.005, q_in, zero, qm.IDENTITY, zero, zero)
    assert att.h == 1 and att.jumps == 0
    # Beyond it (h q_e0 = -0.2 < -delta) with small rates: h = sgn(q_e0) = -1.
    q_out = qm.from_axis_angle((1, 0, 0), 2.0 * math.acos(-0.2))
    att.update(0.005, q_out, zero, qm.IDENTITY, zero, zero)
    assert att.h == -1 and att.jumps == 1
    # And back: h q_e0 = -0.1 flows, h q_e0 = -0.3 jumps to +1.
    att.update(0.005, qm.from_axis_angle((1, 0, 0), 2.0 * math.acos(0.1)), zero,
               qm.IDENTITY, zero, zero)
    assert att.h == -1
    att.update(0.005, qm.from_axis_angle((1, 0, 0), 2.0 * math.acos(0.3)), zero,
               qm.IDENTITY, zero, zero)
    assert att.h == 1 and att.jumps == 2


def test_energy_gate_delays_the_jump_while_turning_fast() -> None:
    zero = (0.0, 0.0, 0.0)
    q_far = qm.from_axis_angle((1, 0, 0), 2.0 * math.acos(-0.5))  # q_e0 = -0.5
    for gate, expect_h in ((True, 1), (False, -1)):
        att = HybridAttitude(replace(PAPER_HYBRID, energy_gate=gate), VEHICLE)
        att.update(0.005, qm.IDENTITY, zero, qm.IDENTITY, zero, zero)
        att.update(0.005, q_far, (2.0, 0.0, 0.0), qm.IDENTITY, zero, zero)
        assert att.energy > att.params.jump_energy_max
        assert att.h == expect_h
    # Once the rate has dropped the gated controller jumps too.
    att = HybridAttitude(PAPER_HYBRID, VEHICLE)
    att.update(0.005, qm.IDENTITY, zero, qm.IDENTITY, zero, zero)
    att.update(0.005, q_far, (2.0, 0.0, 0.0), qm.IDENTITY, zero, zero)
    att.update(0.005, q_far, (0.2, 0.0, 0.0), qm.IDENTITY, zero, zero)
    assert att.h == -1 and att.jumps == 1


def count_jumps_near_half_turn(params: HybridParams, steps: int = 4000) -> int:
    """Attitude 180 deg from the reference (q_e0 = 0) with attitude noise of 3 deg (q_e0
    noise 0.026, delta / 6) and rate noise of 0.05 rad/s."""
    rng = random.Random(2024)
    att = HybridAttitude(params, VEHICLE)
    axis = (0.6, 0.0, 0.8)
    q_d = qm.from_euler_zyx(0.1, -0.2, 0.3)
    for _ in range(steps):
        angle = math.pi + rng.gauss(0.0, math.radians(3.0))
        q_e = qm.from_axis_angle(axis, angle)
        omega = (rng.gauss(0.0, 0.05), rng.gauss(0.0, 0.05), rng.gauss(0.0, 0.05))
        att.update(0.005, qm.multiply(q_d, q_e), omega, q_d, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return att.jumps


def test_no_chattering_under_noise_near_q_e0_zero() -> None:
    assert count_jumps_near_half_turn(PAPER_HYBRID) <= 1
    assert count_jumps_near_half_turn(replace(PAPER_HYBRID, energy_gate=False)) <= 1
    # Without hysteresis (delta -> 0) the same noise makes h chatter: the test has teeth.
    assert count_jumps_near_half_turn(replace(PAPER_HYBRID, delta=1e-6, energy_gate=False)) > 500


def fly_attitude(params: HybridParams, q0: qm.Quat, w0, seconds: float = 3.0):
    body = RigidBody(RigidBodyParams(M, J), RigidBodyState((0, 0, -50), (0, 0, 0), q0, w0))
    att = HybridAttitude(params, VEHICLE)
    zero = (0.0, 0.0, 0.0)
    tilt_ok_at = None
    for k in range(int(seconds / 0.005)):
        s = body.state
        tau = att.update(0.005, s.q_wxyz, s.omega_frd_rad_s, qm.IDENTITY, zero, zero)
        tau = tuple(max(-m, min(m, t)) for t, m in zip(tau, VEHICLE.torque_max_nm, strict=True))
        body.update(0.005, Inputs(thrust_n=M * G, torque_frd_nm=tau))
        if tilt_ok_at is None and qm.tilt_rad(body.state.q_wxyz) < math.radians(10.0):
            tilt_ok_at = k * 0.005
    return body.state, att, tilt_ok_at


@pytest.mark.parametrize("seed", range(6))
def test_recovers_large_attitudes_with_torque_limits(seed: int) -> None:
    rng = random.Random(seed)
    q0 = random_quat(rng)
    w0 = random_vec(rng, 5.0)
    state, att, tilt_ok_at = fly_attitude(PAPER_HYBRID, q0, w0, seconds=4.0)
    assert tilt_ok_at is not None and tilt_ok_at < 3.0
    assert qm.tilt_rad(state.q_wxyz) < math.radians(3.0)
    assert abs(att.q_e[0]) > 0.99  # at one of the two equilibria q_e = +/-1


# --- the cascade with controller = "hybrid" -------------------------------------------------

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "mambo.toml"


def hybrid_params(preset: str):
    return load_params(CONFIG, preset=preset, controller="hybrid")


def test_default_preset_hybrid_is_the_tuned_set() -> None:
    p = hybrid_params("default")
    assert p.controller == "hybrid"
    assert p.hybrid.k2 == (0.504, 0.504, 0.756) and p.hybrid.kd == (0.07, 0.08, 0.1)
    assert hybrid_params("paper").hybrid.k2 == (0.01, 0.01, 0.3)


def test_tracks_the_lissajous_nominally() -> None:
    sim = ClosedLoop(hybrid_params("default"), pos0=(0.0, 0.0, -1.0), vel0=(0.5, 0.25, 0.0),
                     rotor_limits=True, motor_lag_s=0.01)
    log = sim.run(30.0, lissajous, keep_states=True)
    rmse = log.rmse_pos(t_from=5.0)
    assert max(rmse) < 2e-3  # about 0.3 mm in x with ideal sensors and no disturbance
    assert log.max_abs_pos_err(t_from=5.0) < 5e-3
    assert all(s["hybrid_h"] == 1.0 for s in log.states)
    assert sim.ctrl.hybrid_attitude.jumps == 0


def test_printed_position_gains_do_not_track() -> None:
    """The paper's printed k2 = 0.01 N s/m leaves the horizontal loop almost undamped
    (hybrid.py docstring item 7): the vehicle swings about the curve by about a metre."""
    sim = ClosedLoop(hybrid_params("paper"), pos0=(0.0, 0.0, -1.0), vel0=(0.5, 0.25, 0.0))
    log = sim.run(30.0, lissajous)
    rmse = log.rmse_pos(t_from=5.0)
    assert min(rmse[0], rmse[1]) > 0.1
    assert rmse[2] < 0.01  # the vertical gains (k2 = 0.3 N s/m) are usable


def test_constant_force_leaves_the_proportional_offset() -> None:
    """No integral action: a constant d_xi gives the steady error d / (k1 k2) per axis,
    which the UDE removes (the point of Case III)."""
    p = hybrid_params("default")
    d = (0.01, -0.008, 0.02)
    sim = ClosedLoop(p, pos0=(0.0, 0.0, -1.0), force_ned_n=d)
    log = sim.run(12.0, hover_at((0.0, 0.0, -1.0)))
    err = tuple(log.pos[-1][i] - (0.0, 0.0, -1.0)[i] for i in range(3))
    for i in range(3):
        assert err[i] == pytest.approx(d[i] / (p.hybrid.k1[i] * p.hybrid.k2[i]), rel=0.05)


def test_linearized_margins_of_the_presets() -> None:
    """The tuned set meets the UDE default's target (>= 40 deg on every axis, with the motor
    lag and the hold); the printed position gains are unstable horizontally."""
    from ude_offboard.control.analysis import analyze

    assert analyze(hybrid_params("default")).meets(40.0)
    paper = analyze(hybrid_params("paper"))
    for model in paper.models:
        assert not model.axis("x").stable and not model.axis("y").stable
        assert model.axis("z").stable
