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
"""

from __future__ import annotations

import math

from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import Vec3


def limit_force(f_xi: Vec3, thrust_min_n: float, thrust_max_n: float,
                tan_tilt_max: float) -> tuple[Vec3, bool, bool]:
    """Apply the thrust and tilt limits to F_xi; returns (F_xi limited, tilt_limited,
    thrust_limited)."""
    fx, fy, fz = f_xi
    thrust_limited = False
    tilt_limited = False
    if fz < thrust_min_n:
        fz = thrust_min_n
        thrust_limited = True
    elif fz > thrust_max_n:
        fz = thrust_max_n
        thrust_limited = True
    h = math.sqrt(fx * fx + fy * fy)
    h_max = fz * tan_tilt_max
    if h > h_max:
        tilt_limited = True
    h_thrust = math.sqrt(max(0.0, thrust_max_n * thrust_max_n - fz * fz))
    if h_thrust < h_max:
        h_max = h_thrust
        if h > h_max:
            thrust_limited = True
    if h > h_max:
        k = h_max / h
        fx *= k
        fy *= k
    return (fx, fy, fz), tilt_limited, thrust_limited


def tilt_quaternion(r_f: Vec3) -> Quat:
    """Eq (13): the rotation without yaw taking -b3 to the unit direction r_F."""
    rx, ry, rz = r_f
    # 1 + (-b3).r_F = 1 - rz; for rz near +1 use (rx^2 + ry^2) / (1 + rz) (no cancellation).
    c = (rx * rx + ry * ry) / (1.0 + rz) if rz > 0.0 else 1.0 - rz
    # (-b3) x r_F = (0, 0, -1) x r_F = (ry, -rx, 0)
    n = math.sqrt(c * c + rx * rx + ry * ry)
    if n < 1e-150:
        return (0.0, 1.0, 0.0, 0.0)  # r_F = +b3: a half-turn about b1 (any horizontal axis)
    return (c / n, ry / n, -rx / n, 0.0)


def attitude_from_force(f_xi: Vec3, yaw_rad: float) -> tuple[float, Quat]:
    """(F, q_r) for a (limited) F_xi and heading psi_r: eq (13) then the yaw rotation."""
    fx, fy, fz = f_xi
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    if f == 0.0:
        r = (0.0, 0.0, -1.0)
    else:
        r = (-fx / f, -fy / f, -fz / f)
    a0, a1, a2, _ = tilt_quaternion(r)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    # (a0, a1, a2, 0) (x) (cy, 0, 0, sy), expanded.
    return f, (a0 * cy, a1 * cy + a2 * sy, a2 * cy - a1 * sy, a0 * sy)
