"""Rigid-body quadrotor model, paper eqs (1)-(4), integrated with RK4.

    d(xi)/dt = v                                              (1)
    dv/dt    = -(1/m) q (x) [0, F] (x) q* + g + d_xi / m       (2)   F = [0, 0, F] in FRD
    dq/dt    = 1/2 q (x) [0, omega]                            (3)
    J domega/dt = -omega x J omega + tau + d_q                 (4)

NED inertial frame, FRD body frame, thrust along -b3 (so `F` > 0 pushes up). The inertia
may be a full symmetric matrix (a payload off the centre adds products of inertia). The
state is the centre of mass; inputs are held constant over one step (zero-order hold).

Equations (1)-(4) are written once, in `_make_derivative`, on plain floats; `rk4_flat` is
the classical RK4 combination unrolled over the 13 state scalars (about 8 us per step in
CPython). Quaternions are renormalized after every step. Both take numpy arrays of shape
(N,) in place of the floats (mass and inertia too): N vehicles in one call, as a campaign
flies them (`make_derivative`, docs/design.md §14).

Ground contact: the ground is the plane z = 0; the body never goes below it.
- Touchdown (the step ends at z >= 0 moving down, or with the net vertical force not
  lifting it): the impact stops the body: z = 0, velocity and body rates zero, attitude
  levelled keeping its heading
  (the Mambo settles on its feet; no bounce, slide or tumble is modelled). The impact
  velocity and tilt are recorded in `RigidBody.touchdown` so a test or an autopilot can
  call a touchdown hard (faster than 1 m/s, or tilted more than 45 deg).
- Ground contact while moving up with the thrust exceeding the weight (a take-off in
  progress): z is clamped to 0; the body stays airborne.
- Landed: the ground reaction cancels whatever does not lift the body (rotation included);
  it lifts off, level, as soon as the net vertical force points up (by more than
  LIFTOFF_ACCEL_M_S2, so a thrust of exactly m g stays down whatever the rounding).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import ZERO3, Vec3

Mat3 = tuple[Vec3, Vec3, Vec3]
# (x, y, z, vx, vy, vz, q0, q1, q2, q3, wx, wy, wz)
Flat = tuple[float, float, float, float, float, float, float, float, float, float, float, float,
             float]

HARD_TOUCHDOWN_SPEED_M_S = 1.0
# Net upward acceleration needed to leave the ground (so a thrust of exactly m g, up to
# rounding, does not lift off).
LIFTOFF_ACCEL_M_S2 = 1e-6
HARD_TOUCHDOWN_TILT_RAD = math.radians(45.0)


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
    if ew.any_(det == 0.0):
        raise ValueError("inertia matrix is singular")
    k = 1.0 / det
    return (
        (c00 * k, c01 * k, c02 * k),
        ((a12 * a20 - a10 * a22) * k, (a00 * a22 - a02 * a20) * k, (a02 * a10 - a00 * a12) * k),
        ((a10 * a21 - a11 * a20) * k, (a01 * a20 - a00 * a21) * k, (a00 * a11 - a01 * a10) * k),
    )


Derivative = Callable[..., tuple[float, ...]]


def _make_derivative(mass_kg: float, j: Mat3, j_inv: Mat3, g: float) -> Derivative:
    """Eqs (2)-(4) as one function of plain floats; eq (1) is d(xi)/dt = v itself.

    f(q0, q1, q2, q3, wx, wy, wz, thrust, fx, fy, fz, tx, ty, tz) -> (dv[3], dq[4], domega[3])
    with f = external force d_xi (NED, N) and t = tau + d_q (FRD, N m).
    """
    inv_m = 1.0 / mass_kg
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = j
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = j_inv

    def f(q0: float, q1: float, q2: float, q3: float, wx: float, wy: float, wz: float,
          thrust: float, fx: float, fy: float, fz: float, tx: float, ty: float, tz: float,
          ) -> tuple[float, ...]:
        # (2): q (x) [0, 0, 0, -F] (x) q* is -F times the third column of R(q).
        k = -thrust * inv_m
        k2 = k + k
        dvx = k2 * (q1 * q3 + q0 * q2) + fx * inv_m
        dvy = k2 * (q2 * q3 - q0 * q1) + fy * inv_m
        dvz = k * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) + fz * inv_m + g
        # (3): 1/2 q (x) [0, omega].
        dq0 = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
        dq1 = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
        dq2 = 0.5 * (q0 * wy + q3 * wx - q1 * wz)
        dq3 = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
        # (4): J^-1 (tau + d_q - omega x J omega).
        hx = j00 * wx + j01 * wy + j02 * wz
        hy = j10 * wx + j11 * wy + j12 * wz
        hz = j20 * wx + j21 * wy + j22 * wz
        rx = tx - (wy * hz - wz * hy)
        ry = ty - (wz * hx - wx * hz)
        rz = tz - (wx * hy - wy * hx)
        return (dvx, dvy, dvz, dq0, dq1, dq2, dq3,
                i00 * rx + i01 * ry + i02 * rz,
                i10 * rx + i11 * ry + i12 * rz,
                i20 * rx + i21 * ry + i22 * rz)

    return f


def make_derivative(mass_kg: float, inertia_kg_m2: Mat3, gravity_m_s2: float) -> Derivative:
    """Eqs (2)-(4) for these mass properties: floats (one vehicle) or arrays of shape (N,)
    (N vehicles; a constant entry, e.g. a zero product of inertia, may stay a float)."""
    return _make_derivative(mass_kg, inertia_kg_m2, inverse(inertia_kg_m2), gravity_m_s2)


@dataclass(frozen=True)
class RigidBodyParams:
    """Mass, inertia about the centre of mass (diagonal 3-vector or full symmetric 3x3)."""

    mass_kg: float
    inertia_kg_m2: Mat3
    gravity_m_s2: float = 9.81
    inertia_inv: Mat3 = field(init=False, repr=False, compare=False)
    deriv: Derivative = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.mass_kg > 0.0:
            raise ValueError(f"mass_kg: expected > 0, found {self.mass_kg!r}")
        j = self.inertia_kg_m2
        if len(j) == 3 and all(isinstance(x, (int, float)) for x in j):
            j = diag((float(j[0]), float(j[1]), float(j[2])))  # type: ignore[arg-type]
        j = tuple(tuple(float(x) for x in row) for row in j)  # type: ignore[assignment]
        if len(j) != 3 or any(len(row) != 3 for row in j):
            raise ValueError(f"inertia_kg_m2: expected 3 numbers or a 3x3 matrix, found {j!r}")
        for a in range(3):
            for b in range(a + 1, 3):
                if abs(j[a][b] - j[b][a]) > 1e-12 * (abs(j[a][b]) + abs(j[a][a])):
                    raise ValueError(f"inertia_kg_m2: expected a symmetric matrix, found {j!r}")
        object.__setattr__(self, "inertia_kg_m2", j)
        inv = inverse(j)
        object.__setattr__(self, "inertia_inv", inv)
        object.__setattr__(self, "deriv",
                           _make_derivative(self.mass_kg, j, inv, float(self.gravity_m_s2)))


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


def to_flat(s: RigidBodyState) -> Flat:
    (x, y, z), (vx, vy, vz), (q0, q1, q2, q3), (wx, wy, wz) = (
        s.pos_ned_m, s.vel_ned_m_s, s.q_wxyz, s.omega_frd_rad_s)
    return (float(x), float(y), float(z), float(vx), float(vy), float(vz),
            float(q0), float(q1), float(q2), float(q3), float(wx), float(wy), float(wz))


def from_flat(s: Flat) -> RigidBodyState:
    return RigidBodyState((s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]),
                          (s[10], s[11], s[12]))


def acceleration_ned(p: RigidBodyParams, q: Quat, u: Inputs) -> Vec3:
    """Eq (2): total acceleration of the centre of mass in NED (gravity included)."""
    f, t, d = u.force_ned_n, u.torque_frd_nm, u.dist_torque_frd_nm
    r = p.deriv(q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0, u.thrust_n, f[0], f[1], f[2],
                t[0] + d[0], t[1] + d[1], t[2] + d[2])
    return (r[0], r[1], r[2])


def angular_acceleration(p: RigidBodyParams, omega: Vec3, u: Inputs) -> Vec3:
    """Eq (4)."""
    t, d = u.torque_frd_nm, u.dist_torque_frd_nm
    r = p.deriv(1.0, 0.0, 0.0, 0.0, omega[0], omega[1], omega[2], 0.0, 0.0, 0.0, 0.0,
                t[0] + d[0], t[1] + d[1], t[2] + d[2])
    return (r[7], r[8], r[9])


def rk4_flat(f: Derivative, s: Flat, h: float, thrust: float, fx: float, fy: float, fz: float,
             tx: float, ty: float, tz: float) -> Flat:
    """One classical RK4 step of (1)-(4) on the flat state, inputs held; q renormalized."""
    x, y, z, vx, vy, vz, q0, q1, q2, q3, wx, wy, wz = s
    a1, b1, c1, p1, r1, s1, t1, u1, v1, w1 = f(q0, q1, q2, q3, wx, wy, wz,
                                               thrust, fx, fy, fz, tx, ty, tz)
    hh = 0.5 * h
    vx2, vy2, vz2 = vx + hh * a1, vy + hh * b1, vz + hh * c1
    wx2, wy2, wz2 = wx + hh * u1, wy + hh * v1, wz + hh * w1
    a2, b2, c2, p2, r2, s2, t2, u2, v2, w2 = f(
        q0 + hh * p1, q1 + hh * r1, q2 + hh * s1, q3 + hh * t1, wx2, wy2, wz2,
        thrust, fx, fy, fz, tx, ty, tz)
    vx3, vy3, vz3 = vx + hh * a2, vy + hh * b2, vz + hh * c2
    wx3, wy3, wz3 = wx + hh * u2, wy + hh * v2, wz + hh * w2
    a3, b3, c3, p3, r3, s3, t3, u3, v3, w3 = f(
        q0 + hh * p2, q1 + hh * r2, q2 + hh * s2, q3 + hh * t2, wx3, wy3, wz3,
        thrust, fx, fy, fz, tx, ty, tz)
    vx4, vy4, vz4 = vx + h * a3, vy + h * b3, vz + h * c3
    wx4, wy4, wz4 = wx + h * u3, wy + h * v3, wz + h * w3
    a4, b4, c4, p4, r4, s4, t4, u4, v4, w4 = f(
        q0 + h * p3, q1 + h * r3, q2 + h * s3, q3 + h * t3, wx4, wy4, wz4,
        thrust, fx, fy, fz, tx, ty, tz)
    k = h / 6.0
    n0 = q0 + k * (p1 + 2.0 * (p2 + p3) + p4)
    n1 = q1 + k * (r1 + 2.0 * (r2 + r3) + r4)
    n2 = q2 + k * (s1 + 2.0 * (s2 + s3) + s4)
    n3 = q3 + k * (t1 + 2.0 * (t2 + t3) + t4)
    n = n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3
    n = 1.0 / (np.sqrt(n) if n.__class__ is np.ndarray else math.sqrt(n))
    return (
        x + k * (vx + 2.0 * (vx2 + vx3) + vx4),
        y + k * (vy + 2.0 * (vy2 + vy3) + vy4),
        z + k * (vz + 2.0 * (vz2 + vz3) + vz4),
        vx + k * (a1 + 2.0 * (a2 + a3) + a4),
        vy + k * (b1 + 2.0 * (b2 + b3) + b4),
        vz + k * (c1 + 2.0 * (c2 + c3) + c4),
        n0 * n, n1 * n, n2 * n, n3 * n,
        wx + k * (u1 + 2.0 * (u2 + u3) + u4),
        wy + k * (v1 + 2.0 * (v2 + v3) + v4),
        wz + k * (w1 + 2.0 * (w2 + w3) + w4),
    )


def rk4_step(p: RigidBodyParams, state: RigidBodyState, u: Inputs, dt_s: float) -> RigidBodyState:
    """One classical RK4 step of (1)-(4) in free flight (no ground), q renormalized."""
    t, d, f = u.torque_frd_nm, u.dist_torque_frd_nm, u.force_ned_n
    return from_flat(rk4_flat(p.deriv, to_flat(state), dt_s, u.thrust_n, f[0], f[1], f[2],
                              t[0] + d[0], t[1] + d[1], t[2] + d[2]))


def level_keep_heading(q0: float, q1: float, q2: float, q3: float) -> Quat:
    """The level attitude with the heading (yaw) of q."""
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


@dataclass(frozen=True, slots=True)
class Touchdown:
    """The last arrival on the ground: when, how fast and how tilted."""

    t_s: float
    vel_ned_m_s: Vec3
    tilt_rad: float

    @property
    def speed_m_s(self) -> float:
        v = self.vel_ned_m_s
        return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])

    @property
    def hard(self) -> bool:
        return self.speed_m_s > HARD_TOUCHDOWN_SPEED_M_S or self.tilt_rad > HARD_TOUCHDOWN_TILT_RAD


class RigidBody:
    """Explicit-state wrapper: RK4 in the air, ground contact at z = 0 (module docstring).

    `landed=True` puts the body at rest on the ground (z = 0, level, heading kept).
    """

    def __init__(self, params: RigidBodyParams, state: RigidBodyState | None = None,
                 landed: bool = False) -> None:
        self.params = params
        self.flat: Flat = to_flat(state if state is not None else RigidBodyState())
        self.landed = landed
        if landed:
            self._rest()
        self.t_s = 0.0
        self.touchdown: Touchdown | None = None

    @property
    def state(self) -> RigidBodyState:
        return from_flat(self.flat)

    @state.setter
    def state(self, s: RigidBodyState) -> None:
        self.flat = to_flat(s)

    def _rest(self) -> None:
        s = self.flat
        q = level_keep_heading(s[6], s[7], s[8], s[9])
        self.flat = (s[0], s[1], 0.0, 0.0, 0.0, 0.0, q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0)

    def update(self, dt_s: float, u: Inputs) -> RigidBodyState:
        t, d, f = u.torque_frd_nm, u.dist_torque_frd_nm, u.force_ned_n
        self.advance(dt_s, u.thrust_n, f[0], f[1], f[2], t[0] + d[0], t[1] + d[1], t[2] + d[2])
        return self.state

    def advance(self, h: float, thrust: float, fx: float, fy: float, fz: float,
                tx: float, ty: float, tz: float) -> None:
        """One step with thrust (N), external force (NED, N) and total torque (FRD, N m)."""
        s = self.flat
        f = self.params.deriv
        if self.landed:
            # Resting: lift off only once the net vertical force points up.
            up = f(s[6], s[7], s[8], s[9], 0.0, 0.0, 0.0, thrust, fx, fy, fz, 0.0, 0.0, 0.0)[2]
            if up >= -LIFTOFF_ACCEL_M_S2:
                self.t_s += h
                return
            self.landed = False
        n = rk4_flat(f, s, h, thrust, fx, fy, fz, tx, ty, tz)
        self.t_s += h
        if n[2] >= 0.0:
            az = f(n[6], n[7], n[8], n[9], 0.0, 0.0, 0.0, thrust, fx, fy, fz, 0.0, 0.0, 0.0)[2]
            if az >= 0.0 or n[5] > 0.0:
                b3z = n[6] * n[6] - n[7] * n[7] - n[8] * n[8] + n[9] * n[9]
                self.touchdown = Touchdown(self.t_s, (n[3], n[4], n[5]),
                                           math.acos(max(-1.0, min(1.0, b3z))))
                self.flat = n
                self.landed = True
                self._rest()
                return
            n = (n[0], n[1], 0.0, n[3], n[4], min(n[5], 0.0), *n[6:])  # type: ignore[assignment]
        self.flat = n
