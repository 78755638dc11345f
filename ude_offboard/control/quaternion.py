"""Unit quaternions: Hamilton product, scalar first, rotating body FRD -> NED.

q = [q0, q1, q2, q3] = [cos(beta/2), r sin(beta/2)] (paper Section II.A); a body vector
r_B maps to the inertial frame as [0, r_I] = q (x) [0, r_B] (x) q*. This is the order of
MAVLink's ATTITUDE_QUATERNION q1..q4 and SET_ATTITUDE_TARGET.q.

Each component is a float (one vehicle) or an array of shape (N,) (N vehicles, structure of
arrays): every function here takes either (control/elementwise.py, docs/design.md §14).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ude_offboard.control import elementwise as ew
from ude_offboard.control.elementwise import BATCH, SCALAR, ndarray
from ude_offboard.control.vec import Vec3, dot, norm

Quat = tuple[float, float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)

_INF = math.inf


def quat(q: Sequence[float]) -> Quat:
    """Coerce any length-4 sequence of numbers to a float tuple (ValueError otherwise);
    components that are arrays (a batch of vehicles) are kept as they are."""
    if len(q) != 4:
        raise ValueError(f"expected a quaternion of length 4, found length {len(q)}")
    a, b, c, d = q
    if a.__class__ is ndarray:
        return (a, b, c, d)
    return (float(a), float(b), float(c), float(d))


def product(q0: float, q1: float, q2: float, q3: float,
            p0: float, p1: float, p2: float, p3: float) -> Quat:
    """q (x) p = [q0 p0 - qv.pv, q0 pv + p0 qv + qv x pv] (paper Section II.A), on the
    components: the 200 Hz step's laws hold them unpacked already (a conjugate is three
    negations, not a tuple to build and unpack again)."""
    return (
        q0 * p0 - q1 * p1 - q2 * p2 - q3 * p3,
        q0 * p1 + q1 * p0 + q2 * p3 - q3 * p2,
        q0 * p2 - q1 * p3 + q2 * p0 + q3 * p1,
        q0 * p3 + q1 * p2 - q2 * p1 + q3 * p0,
    )


def multiply(q: Quat, p: Quat) -> Quat:
    """q (x) p (`product` on the two tuples)."""
    q0, q1, q2, q3 = q
    p0, p1, p2, p3 = p
    return product(q0, q1, q2, q3, p0, p1, p2, p3)


def conjugate(q: Quat) -> Quat:
    q0, q1, q2, q3 = q
    return (q0, -q1, -q2, -q3)


def qnorm(q: Quat) -> float:
    q0, q1, q2, q3 = q
    s = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    return np.sqrt(s) if s.__class__ is ndarray else math.sqrt(s)


def normalize(q: Quat, n: float | None = None) -> Quat:
    """Scale to unit norm; the zero quaternion (no attitude) maps to the identity. `n`: the
    norm, when the caller has it already."""
    if n is None:
        n = qnorm(q)
    if n.__class__ is ndarray:
        bad = (n == 0.0) | ~np.isfinite(n)
        if bad.any():  # those vehicles take the identity, per element
            q = (np.where(bad, 1.0, q[0]), np.where(bad, 0.0, q[1]),
                 np.where(bad, 0.0, q[2]), np.where(bad, 0.0, q[3]))
            n = np.where(bad, 1.0, n)
    elif not 0.0 < n < _INF:  # zero, infinite or NaN
        return IDENTITY
    q0, q1, q2, q3 = q
    return (q0 / n, q1 / n, q2 / n, q3 / n)


def rotate(q: Quat, v: Vec3) -> Vec3:
    """Body -> inertial: q (x) [0, v] (x) q*, expanded to avoid two full products:
    v + w t + u x t with t = 2 u x v, q = [w, u]."""
    w, u0, u1, u2 = q
    v0, v1, v2 = v
    t0, t1, t2 = (2.0 * (u1 * v2 - u2 * v1), 2.0 * (u2 * v0 - u0 * v2),
                  2.0 * (u0 * v1 - u1 * v0))
    return (v0 + w * t0 + (u1 * t2 - u2 * t1), v1 + w * t1 + (u2 * t0 - u0 * t2),
            v2 + w * t2 + (u0 * t1 - u1 * t0))


def rotate_inverse(q: Quat, v: Vec3) -> Vec3:
    """Inertial -> body: q* (x) [0, v] (x) q."""
    return rotate(conjugate(q), v)


def from_axis_angle(axis: Vec3, angle_rad: float) -> Quat:
    n = norm(axis)
    if n == 0.0:
        return IDENTITY
    s = math.sin(0.5 * angle_rad) / n
    return (math.cos(0.5 * angle_rad), axis[0] * s, axis[1] * s, axis[2] * s)


def to_axis_angle(q: Quat) -> tuple[Vec3, float]:
    """Axis and angle in [0, 2 pi); the axis is (1, 0, 0) for the identity."""
    q = normalize(q)
    s = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if s < 1e-12:
        return (1.0, 0.0, 0.0), 0.0
    angle = 2.0 * math.atan2(s, q[0])
    return (q[1] / s, q[2] / s, q[3] / s), angle


def exp_map(omega: Vec3, dt_s: float) -> Quat:
    """Rotation of a constant body rate omega over dt: exp([0, omega dt / 2]).

    Integrating eq (3) as q(t+dt) = q(t) (x) exp_map(omega, dt) keeps q on S^3 exactly,
    which an Euler step of (3) does not.
    """
    half = 0.5 * dt_s
    w0, w1, w2 = omega
    hx, hy, hz = w0 * half, w1 * half, w2 * half
    theta = hx * hx + hy * hy + hz * hz
    batch = theta.__class__ is ndarray
    o = BATCH if batch else SCALAR
    theta = o.sqrt(theta)
    small = theta < 1e-8
    t = theta
    if batch:
        t = np.where(small, 1.0, theta)  # the exact form where it is defined
    elif small:
        k = _sinc_taylor(theta)
        return (_cos_taylor(theta), hx * k, hy * k, hz * k)
    k, c = o.sin(t) / t, o.cos(t)
    if batch:  # both forms, selected per element
        k = np.where(small, _sinc_taylor(theta), k)
        c = np.where(small, _cos_taylor(theta), c)
    return (c, hx * k, hy * k, hz * k)


def _sinc_taylor(t: float) -> float:
    """sin(t)/t = 1 - t^2/6 below 1e-8, exact to double precision there."""
    return 1.0 - t * t / 6.0


def _cos_taylor(t: float) -> float:
    return 1.0 - 0.5 * t * t


def integrate(q: Quat, omega_body: Vec3, dt_s: float) -> Quat:
    """One step of eq (3) with a body rate held constant over dt, renormalized."""
    q0, q1, q2, q3 = q
    e0, e1, e2, e3 = exp_map(omega_body, dt_s)
    return normalize(product(q0, q1, q2, q3, e0, e1, e2, e3))


def derivative(q: Quat, omega_body: Vec3) -> Quat:
    """Eq (3): dq/dt = 1/2 q (x) [0, omega]."""
    d = multiply(q, (0.0, omega_body[0], omega_body[1], omega_body[2]))
    return (0.5 * d[0], 0.5 * d[1], 0.5 * d[2], 0.5 * d[3])


def from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """Aerospace ZYX (yaw, then pitch, then roll) Euler angles to a quaternion."""
    cr, sr = ew.cos(0.5 * roll_rad), ew.sin(0.5 * roll_rad)
    cp, sp = ew.cos(0.5 * pitch_rad), ew.sin(0.5 * pitch_rad)
    cy, sy = ew.cos(0.5 * yaw_rad), ew.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def to_euler_zyx(q: Quat) -> Vec3:
    """(roll, pitch, yaw) in radians, for reporting only: singular at pitch = +/-90 deg."""
    q0, q1, q2, q3 = normalize(q)
    roll = ew.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    s = ew.clip(2.0 * (q0 * q2 - q3 * q1), -1.0, 1.0)
    pitch = np.arcsin(s) if s.__class__ is ndarray else math.asin(s)
    yaw = ew.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return (roll, pitch, yaw)


def tilt_rad(q: Quat) -> float:
    """Angle between body b3 (down) and inertial i3 (down): 0 when level."""
    b3 = rotate(q, (0.0, 0.0, 1.0))
    return ew.acos(ew.clip(b3[2], -1.0, 1.0))


def angle_between(q: Quat, p: Quat) -> float:
    """Rotation angle of q* (x) p in [0, pi], independent of either sign."""
    d = abs(dot((q[1], q[2], q[3]), (p[1], p[2], p[3])) + q[0] * p[0])
    return 2.0 * math.acos(min(1.0, d / (qnorm(q) * qnorm(p))))
