"""Rigid-body quadrotor model, paper eqs (1)-(4), integrated with RK4.

    d(xi)/dt = v                                              (1)
    dv/dt    = -(1/m) q (x) [0, F] (x) q* + g + d_xi / m       (2)   F = [0, 0, F] in FRD
    dq/dt    = 1/2 q (x) [0, omega]                            (3)
    J domega/dt = -omega x J omega + tau + d_q                 (4)

NED inertial frame, FRD body frame, thrust along -b3 (so `F` > 0 pushes up). The inertia
may be a full symmetric matrix (a payload off the centre adds products of inertia).
Quaternions are renormalized after every step. Ground contact: the ground is the plane
z = 0; the body cannot go below it, and while it rests there with the net vertical force
pointing down it is `landed` (velocity and rates zero).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ude_offboard.control import quaternion as qm
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import ZERO3, Vec3, cross

Mat3 = tuple[Vec3, Vec3, Vec3]


def diag(d: Vec3) -> Mat3:
    return ((d[0], 0.0, 0.0), (0.0, d[1], 0.0), (0.0, 0.0, d[2]))


def matvec(a: Mat3, v: Vec3) -> Vec3:
    return (
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    )


def inverse(a: Mat3) -> Mat3:
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    c00 = a11 * a22 - a12 * a21
    c01 = a02 * a21 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a10 * c01 + a20 * c02
    if det == 0.0:
        raise ValueError("inertia matrix is singular")
    k = 1.0 / det
    return (
        (c00 * k, c01 * k, c02 * k),
        ((a12 * a20 - a10 * a22) * k, (a00 * a22 - a02 * a20) * k, (a02 * a10 - a00 * a12) * k),
        ((a10 * a21 - a11 * a20) * k, (a01 * a20 - a00 * a21) * k, (a00 * a11 - a01 * a10) * k),
    )


@dataclass(frozen=True)
class RigidBodyParams:
    mass_kg: float
    inertia_kg_m2: Mat3
    gravity_m_s2: float = 9.81
    inertia_inv: Mat3 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.mass_kg > 0.0:
            raise ValueError(f"mass_kg: expected > 0, found {self.mass_kg!r}")
        j = self.inertia_kg_m2
        if len(j) == 3 and all(isinstance(x, (int, float)) for x in j):
            j = diag((float(j[0]), float(j[1]), float(j[2])))  # type: ignore[arg-type]
            object.__setattr__(self, "inertia_kg_m2", j)
        object.__setattr__(self, "inertia_inv", inverse(j))


@dataclass(frozen=True, slots=True)
class RigidBodyState:
    pos_ned_m: Vec3 = ZERO3
    vel_ned_m_s: Vec3 = ZERO3
    q_wxyz: Quat = qm.IDENTITY
    omega_frd_rad_s: Vec3 = ZERO3


@dataclass(frozen=True, slots=True)
class Inputs:
    """Held constant over one integration step."""

    thrust_n: float = 0.0
    torque_frd_nm: Vec3 = ZERO3
    force_ned_n: Vec3 = ZERO3  # d_xi: external force, inertial frame
    dist_torque_frd_nm: Vec3 = ZERO3  # d_q: external torque, body frame


def acceleration_ned(p: RigidBodyParams, q: Quat, u: Inputs) -> Vec3:
    """Eq (2): total acceleration in NED (what an accelerometer does not see of gravity)."""
    f = qm.rotate(q, (0.0, 0.0, -u.thrust_n))
    k = 1.0 / p.mass_kg
    return (
        (f[0] + u.force_ned_n[0]) * k,
        (f[1] + u.force_ned_n[1]) * k,
        (f[2] + u.force_ned_n[2]) * k + p.gravity_m_s2,
    )


def angular_acceleration(p: RigidBodyParams, omega: Vec3, u: Inputs) -> Vec3:
    """Eq (4)."""
    jw = matvec(p.inertia_kg_m2, omega)
    g = cross(omega, jw)
    t = u.torque_frd_nm
    d = u.dist_torque_frd_nm
    return matvec(p.inertia_inv, (t[0] + d[0] - g[0], t[1] + d[1] - g[1], t[2] + d[2] - g[2]))


def _deriv(p: RigidBodyParams, s: tuple, u: Inputs) -> tuple:
    _, v, q, w = s
    return (v, acceleration_ned(p, q, u), qm.derivative(q, w), angular_acceleration(p, w, u))


def _axpy(s: tuple, k: tuple, h: float) -> tuple:
    (x, v, q, w), (dx, dv, dq, dw) = s, k
    return (
        (x[0] + h * dx[0], x[1] + h * dx[1], x[2] + h * dx[2]),
        (v[0] + h * dv[0], v[1] + h * dv[1], v[2] + h * dv[2]),
        (q[0] + h * dq[0], q[1] + h * dq[1], q[2] + h * dq[2], q[3] + h * dq[3]),
        (w[0] + h * dw[0], w[1] + h * dw[1], w[2] + h * dw[2]),
    )


def rk4_step(p: RigidBodyParams, state: RigidBodyState, u: Inputs, dt_s: float) -> RigidBodyState:
    """One classical RK4 step of (1)-(4) in free flight (no ground), q renormalized."""
    s = (state.pos_ned_m, state.vel_ned_m_s, state.q_wxyz, state.omega_frd_rad_s)
    k1 = _deriv(p, s, u)
    k2 = _deriv(p, _axpy(s, k1, 0.5 * dt_s), u)
    k3 = _deriv(p, _axpy(s, k2, 0.5 * dt_s), u)
    k4 = _deriv(p, _axpy(s, k3, dt_s), u)
    h = dt_s / 6.0
    acc = tuple(
        tuple(a + 2.0 * b + 2.0 * c + d for a, b, c, d in zip(*parts, strict=True))
        for parts in zip(k1, k2, k3, k4, strict=True)
    )
    x, v, q, w = _axpy(s, acc, h)
    return RigidBodyState(x, v, qm.normalize(q), w)


@dataclass
class RigidBody:
    """Explicit-state wrapper: RK4 in the air, ground contact at z = 0."""

    params: RigidBodyParams
    state: RigidBodyState = field(default_factory=RigidBodyState)
    landed: bool = False

    def update(self, dt_s: float, u: Inputs) -> RigidBodyState:
        if self.landed:
            # Resting: lift off only once the net vertical force points up.
            if acceleration_ned(self.params, self.state.q_wxyz, u)[2] >= 0.0:
                return self.state
            self.landed = False
        new = rk4_step(self.params, self.state, u, dt_s)
        if new.pos_ned_m[2] >= 0.0:
            touching_down = acceleration_ned(self.params, new.q_wxyz, u)[2] >= 0.0
            x, y, _ = new.pos_ned_m
            vx, vy, vz = new.vel_ned_m_s
            if touching_down:
                new = RigidBodyState((x, y, 0.0), ZERO3, new.q_wxyz, ZERO3)
                self.landed = True
            else:
                new = RigidBodyState((x, y, 0.0), (vx, vy, min(vz, 0.0)), new.q_wxyz,
                                     new.omega_frd_rad_s)
        self.state = new
        return new
