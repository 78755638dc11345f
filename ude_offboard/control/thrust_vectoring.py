"""Thrust vectoring: from the position law's F_xi to (F, q_r), paper eq (13) and the yaw step.

F_xi is the paper's force of eq (6) in NED (the thrust force is -F_xi; hover F_xi = (0, 0, m g)):
    F = |F_xi|,   r_F = -F_xi / F,
    q_r^{b1b2} = [1 + (-b3).r_F, (-b3) x r_F] / sqrt(2 (1 + (-b3).r_F))        (13)
    q_r = q_r^{b1b2} (x) [cos(psi_r/2), 0, 0, sin(psi_r/2)].

(13) is singular for r_F = +b3 (thrust commanded straight down). `limit_force` is applied
first: it keeps the vertical component of F_xi within [thrust_min, thrust_max] (so r_F always
points up), limits the tilt of r_F from up to tilt_max, and the total thrust to thrust_max,
keeping the vertical component first (altitude has priority over horizontal acceleration).
`tilt_quaternion` itself stays finite for every direction: it evaluates
1 + (-b3).r_F = 1 - r_z without cancellation, and returns a half-turn about b1 exactly at +b3.

For a batch of vehicles (arrays, docs/design.md §14) each limit and branch acts per element;
the limit flags are then masks.
"""

from __future__ import annotations

import math

import numpy as np

from ude_offboard.control.elementwise import BATCH, SCALAR, ndarray
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import Vec3


def limit_force(f_xi: Vec3, thrust_min_n: float, thrust_max_n: float,
                tan_tilt_max: float) -> tuple[Vec3, bool, bool]:
    """Apply the thrust and tilt limits to F_xi; returns (F_xi limited, tilt_limited,
    thrust_limited). 0 < thrust_min_n < thrust_max_n, as PositionUdeParams checks."""
    fx, fy, fz = f_xi
    batch = fz.__class__ is ndarray
    o = BATCH if batch else SCALAR
    thrust_limited = (fz < thrust_min_n) | (fz > thrust_max_n)
    if batch or thrust_limited:
        fz = o.clip(fz, thrust_min_n, thrust_max_n)
    h = o.sqrt(fx * fx + fy * fy)
    h_max = fz * tan_tilt_max
    tilt_limited = h > h_max
    # 0 < fz <= thrust_max_n here (NaN aside): the difference of the squares is >= 0
    h_thrust = o.sqrt(thrust_max_n * thrust_max_n - fz * fz)
    by_thrust = h_thrust < h_max  # the total thrust bounds the horizontal part
    if batch or by_thrust:
        h_max = o.minimum(h_max, h_thrust) if batch else h_thrust  # the smaller of the two
        thrust_limited = thrust_limited | (by_thrust & (h > h_max))
    over = h > h_max
    if batch:  # a factor of 1 (exact) where not over
        h, h_max = np.where(over, h, 1.0), np.where(over, h_max, 1.0)
    elif not over:
        return (fx, fy, fz), tilt_limited, thrust_limited
    k = h_max / h
    return (fx * k, fy * k, fz), tilt_limited, thrust_limited


def tilt_quaternion(r_f: Vec3) -> Quat:
    """Eq (13): the rotation without yaw taking -b3 to the unit direction r_F."""
    rx, ry, rz = r_f
    # 1 + (-b3).r_F = 1 - rz; for rz near +1 use (rx^2 + ry^2) / (1 + rz) (no cancellation;
    # |rz| only where a batch does not select it: 1 + |rz| >= 1).
    c = 1.0 - rz
    up = rz > 0.0
    batch = up.__class__ is ndarray
    if batch or up:
        c_up = (rx * rx + ry * ry) / (1.0 + abs(rz))
        c = np.where(up, c_up, c) if batch else c_up
    # (-b3) x r_F = (0, 0, -1) x r_F = (ry, -rx, 0)
    n = c * c + rx * rx + ry * ry
    n = np.sqrt(n) if n.__class__ is ndarray else math.sqrt(n)
    down = n < 1e-150  # r_F = +b3: a half-turn about b1 (any horizontal axis)
    if down.__class__ is ndarray:
        if down.any():  # those vehicles: (c, ry, -rx) / n = (0, 1, 0)
            c, rx = np.where(down, 0.0, c), np.where(down, 0.0, rx)
            ry, n = np.where(down, 1.0, ry), np.where(down, 1.0, n)
    elif down:
        return (0.0, 1.0, 0.0, 0.0)
    return (c / n, ry / n, -rx / n, 0.0)


def attitude_from_force(f_xi: Vec3, yaw_rad: float, thrust_n: float | None = None
                        ) -> tuple[float, Quat]:
    """(F, q_r) for a (limited) F_xi and heading psi_r: eq (13) then the yaw rotation.
    `thrust_n`: F = |F_xi|, when the caller has it already."""
    fx, fy, fz = f_xi
    if thrust_n is None:
        f = fx * fx + fy * fy + fz * fz
        o = BATCH if f.__class__ is ndarray else SCALAR
        f = o.sqrt(f)
    else:
        f = thrust_n
        o = BATCH if f.__class__ is ndarray else SCALAR
    zero = f == 0.0  # no force: r_F straight up, -(0, 0, 1) / 1
    d = f
    if zero.__class__ is ndarray:
        if zero.any():
            d, fz = np.where(zero, 1.0, f), np.where(zero, 1.0, fz)
    elif zero:
        d = fz = 1.0
    a0, a1, a2, _ = tilt_quaternion((-fx / d, -fy / d, -fz / d))
    h = 0.5 * yaw_rad
    cy, sy = (np.cos(h), np.sin(h)) if h.__class__ is ndarray else (o.cos(h), o.sin(h))
    # (a0, a1, a2, 0) (x) (cy, 0, 0, sy), expanded.
    return f, (a0 * cy, a1 * cy + a2 * sy, a2 * cy - a1 * sy, a0 * sy)
