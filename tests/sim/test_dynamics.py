"""Rigid-body model (paper eqs 1-4) and its RK4 integration, ground contact."""

from __future__ import annotations

import itertools
import math

import pytest

from sim_vehicle.dynamics import (
    Inputs,
    RigidBody,
    RigidBodyParams,
    RigidBodyState,
    acceleration_ned,
    angular_acceleration,
    inverse,
    matvec,
    rk4_step,
)
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.vec import cross, dot, norm, sub

V = bundled_params().vehicle
P = RigidBodyParams(V.mass_kg, V.inertia_kg_m2, V.gravity_m_s2)
# A full inertia with products (as a side payload gives), symmetric positive definite.
J_FULL = ((6.0e-5, 2.0e-6, -1.5e-6), (2.0e-6, 7.5e-5, 1.0e-6), (-1.5e-6, 1.0e-6, 1.1e-4))


def _run(p: RigidBodyParams, s: RigidBodyState, u: Inputs, dt: float, t_end: float
         ) -> RigidBodyState:
    for _ in range(round(t_end / dt)):
        s = rk4_step(p, s, u, dt)
    return s


def test_hover_at_mg_holds() -> None:
    s0 = RigidBodyState((0.0, 0.0, -1.0))
    s = _run(P, s0, Inputs(thrust_n=V.mass_kg * V.gravity_m_s2), 1e-3, 5.0)
    assert s.pos_ned_m == pytest.approx((0.0, 0.0, -1.0), abs=1e-9)
    assert norm(s.vel_ned_m_s) < 1e-9
    assert qm.angle_between(s.q_wxyz, qm.IDENTITY) < 1e-12


def test_free_fall_and_external_force() -> None:
    s = _run(P, RigidBodyState((0.0, 0.0, -100.0)), Inputs(), 1e-3, 1.0)
    assert s.vel_ned_m_s[2] == pytest.approx(9.81, rel=1e-9)
    assert s.pos_ned_m[2] == pytest.approx(-100.0 + 0.5 * 9.81, rel=1e-9)
    f = (0.01, -0.02, 0.0)
    a = acceleration_ned(P, qm.IDENTITY, Inputs(thrust_n=0.3, force_ned_n=f))
    m = V.mass_kg
    assert a == pytest.approx((0.01 / m, -0.02 / m, 9.81 - 0.3 / m), rel=1e-12)


def test_thrust_acts_along_minus_b3() -> None:
    q = qm.from_euler_zyx(0.3, -0.2, 1.0)
    a = acceleration_ned(P, q, Inputs(thrust_n=0.5))
    expect = qm.rotate(q, (0.0, 0.0, -0.5 / V.mass_kg))
    assert a == pytest.approx((expect[0], expect[1], expect[2] + 9.81), abs=1e-12)


def test_angular_acceleration_full_inertia() -> None:
    p = RigidBodyParams(0.07, J_FULL)
    w = (3.0, -2.0, 5.0)
    tau = (1e-4, -2e-4, 5e-5)
    d = (2e-5, 0.0, -1e-5)
    got = angular_acceleration(p, w, Inputs(torque_frd_nm=tau, dist_torque_frd_nm=d))
    jw = matvec(J_FULL, w)
    gyro = cross(w, jw)
    rhs = tuple(tau[i] + d[i] - gyro[i] for i in range(3))
    expect = matvec(inverse(J_FULL), rhs)  # type: ignore[arg-type]
    assert got == pytest.approx(expect, rel=1e-12)
    # J (J^-1 x) = x
    back = matvec(J_FULL, got)
    assert back == pytest.approx(rhs, rel=1e-9, abs=1e-15)


def test_diagonal_inertia_as_vector() -> None:
    assert P.inertia_kg_m2[0][0] == V.inertia_kg_m2[0]
    assert P.inertia_kg_m2[0][1] == 0.0
    with pytest.raises(ValueError):
        RigidBodyParams(0.05, ((1.0, 0.1, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    with pytest.raises(ValueError):
        RigidBodyParams(0.0, V.inertia_kg_m2)


def test_torque_free_rotation_conserves_momentum_and_energy() -> None:
    p = RigidBodyParams(0.07, J_FULL)
    s = RigidBodyState((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), qm.from_euler_zyx(0.4, -0.3, 2.0),
                       (4.0, -6.0, 9.0))

    def momentum(st: RigidBodyState) -> tuple[float, float, float]:
        return qm.rotate(st.q_wxyz, matvec(J_FULL, st.omega_frd_rad_s))

    def energy(st: RigidBodyState) -> float:
        return 0.5 * dot(st.omega_frd_rad_s, matvec(J_FULL, st.omega_frd_rad_s))

    l0, e0 = momentum(s), energy(s)
    u = Inputs(thrust_n=0.07 * 9.81)  # thrust through the CoM: no torque
    for _ in range(5000):  # 5 s
        s = rk4_step(p, s, u, 1e-3)
    assert norm(sub(momentum(s), l0)) < 1e-7 * norm(l0)
    assert energy(s) == pytest.approx(e0, rel=1e-7)
    assert qm.qnorm(s.q_wxyz) == pytest.approx(1.0, abs=1e-14)


def _axisymmetric_omega(t: float, w0: float, w3: float, i: float, i3: float
                        ) -> tuple[float, float, float]:
    lam = (i3 - i) / i * w3
    return (w0 * math.cos(lam * t), w0 * math.sin(lam * t), w3)


@pytest.mark.parametrize("dt", [0.004, 0.002])
def test_rk4_matches_axisymmetric_solution(dt: float) -> None:
    i, i3 = 6.0e-5, 1.0e-4
    p = RigidBodyParams(0.063, (i, i, i3))
    w0, w3 = 3.0, 20.0
    s = _run(p, RigidBodyState(omega_frd_rad_s=(w0, 0.0, w3)), Inputs(), dt, 1.0)
    assert s.omega_frd_rad_s == pytest.approx(_axisymmetric_omega(1.0, w0, w3, i, i3), abs=1e-5)


def test_rk4_converges_at_fourth_order_on_a_known_solution() -> None:
    i, i3 = 6.0e-5, 1.0e-4
    p = RigidBodyParams(0.063, (i, i, i3))
    w0, w3 = 3.0, 20.0
    exact = _axisymmetric_omega(1.0, w0, w3, i, i3)
    errs = []
    for dt in (0.01, 0.005, 0.0025):
        s = _run(p, RigidBodyState(omega_frd_rad_s=(w0, 0.0, w3)), Inputs(), dt, 1.0)
        errs.append(norm(sub(s.omega_frd_rad_s, exact)))
    for a, b in itertools.pairwise(errs):
        assert 12.0 < a / b < 20.0, errs


def test_rk4_full_state_converges_at_fourth_order() -> None:
    # Thrust, torque and a tilted spinning start couple (1)-(4); compare with a fine solution.
    p = RigidBodyParams(0.063, J_FULL)
    s0 = RigidBodyState((0.0, 0.0, -1.0), (0.5, 0.0, -0.2), qm.from_euler_zyx(0.5, 0.3, 0.0),
                        (2.0, -3.0, 4.0))
    u = Inputs(thrust_n=0.7, torque_frd_nm=(1e-4, -5e-5, 2e-5), force_ned_n=(0.01, 0.0, 0.0))
    ref = _run(p, s0, u, 0.5 / 1024, 0.5)

    def err(s: RigidBodyState) -> float:
        return (norm(sub(s.pos_ned_m, ref.pos_ned_m)) + norm(sub(s.vel_ned_m_s, ref.vel_ned_m_s))
                + qm.angle_between(s.q_wxyz, ref.q_wxyz)
                + 1e-2 * norm(sub(s.omega_frd_rad_s, ref.omega_frd_rad_s)))

    e1 = err(_run(p, s0, u, 0.5 / 32, 0.5))
    e2 = err(_run(p, s0, u, 0.5 / 64, 0.5))
    assert 12.0 < e1 / e2 < 20.0, (e1, e2)


def test_quaternion_stays_unit_under_fast_spin() -> None:
    s = RigidBodyState(q_wxyz=qm.from_euler_zyx(1.0, 0.2, -0.5),
                       omega_frd_rad_s=(30.0, -20.0, 10.0))
    s = _run(P, s, Inputs(), 1e-3, 2.0)
    assert qm.qnorm(s.q_wxyz) == pytest.approx(1.0, abs=1e-14)


def test_ground_stops_a_fall_and_records_touchdown() -> None:
    q = qm.from_euler_zyx(0.2, 0.1, 1.2)
    b = RigidBody(P, RigidBodyState((0.0, 0.0, -0.5), (0.3, 0.0, 0.0), q, (1.0, 0.0, 0.0)))
    min_z = -1.0
    for _ in range(2000):
        b.update(1e-3, Inputs())
        min_z = max(min_z, b.state.pos_ned_m[2])
    assert b.landed
    s = b.state
    assert min_z == 0.0 and s.pos_ned_m[2] == 0.0
    assert s.vel_ned_m_s == (0.0, 0.0, 0.0) and s.omega_frd_rad_s == (0.0, 0.0, 0.0)
    assert qm.tilt_rad(s.q_wxyz) < 1e-12
    assert qm.to_euler_zyx(s.q_wxyz)[2] == pytest.approx(qm.to_euler_zyx(q)[2], abs=1e-9)
    td = b.touchdown
    assert td is not None
    assert td.vel_ned_m_s[2] == pytest.approx(math.sqrt(2 * 9.81 * 0.5), rel=0.01)
    assert td.hard  # 3.1 m/s
    # Resting with less than the weight: stays; more: lifts off.
    for _ in range(100):
        b.update(1e-3, Inputs(thrust_n=0.9 * V.hover_thrust_n, torque_frd_nm=(1e-3, 0.0, 0.0)))
    assert b.landed and b.state.omega_frd_rad_s == (0.0, 0.0, 0.0)
    for _ in range(500):
        b.update(1e-3, Inputs(thrust_n=1.2 * V.hover_thrust_n))
    assert not b.landed and b.state.pos_ned_m[2] < -0.01


def test_soft_touchdown_is_not_hard() -> None:
    b = RigidBody(P, RigidBodyState((0.0, 0.0, -0.05), (0.0, 0.0, 0.5)))
    for _ in range(500):
        b.update(1e-3, Inputs(thrust_n=V.hover_thrust_n))  # coasting down at 0.5 m/s
    assert b.landed and b.touchdown is not None
    assert b.touchdown.speed_m_s == pytest.approx(0.5, rel=1e-6)
    assert not b.touchdown.hard


def test_takeoff_from_ground_contact_not_landed() -> None:
    b = RigidBody(P, RigidBodyState(), landed=True)
    for _ in range(1000):
        b.update(1e-3, Inputs(thrust_n=1.5 * V.hover_thrust_n))
    # 0.5 g upward for 1 s: z = -0.5 * 4.905 * 1^2
    assert b.state.pos_ned_m[2] == pytest.approx(-0.5 * 0.5 * 9.81, rel=0.01)
