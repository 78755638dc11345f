"""PX4 v1.16's multicopter attitude loop (mc_att_control), and the attitude-plus-rate stack
the autopilot flies for every vehicle but the Mambo (docs/px4-compat.md §12).

Written from a reading of `src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp`
(v1.16; no code copied). The law, with q the estimated attitude and q_d the setpoint:

1. Reduced attitude: q_red = q(e_z -> e_z,d) (x) q, the shortest rotation that tilts the
   thrust axis e_z = R(q) b3 onto the desired one, applied to q: roll and pitch first.
2. The yaw left over, q_mix = q_red* (x) q_d = (cos(a/2), 0, 0, sin(a/2)) (canonical), is
   scaled by the yaw weight w = MC_YAW_WEIGHT: q_d' = q_red (x) (cos(w a/2), 0, 0, sin(w a/2))
   ("deprioritizing yaw": multicopters have little yaw authority).
3. q_e = q* (x) q_d', e = 2 sign(q_e0) q_e,v, and the rate setpoint is
   w_sp = diag(MC_ROLL_P, MC_PITCH_P, MC_YAW_P / w) e (the yaw gain is divided by the
   weight so that MC_YAW_P is the gain of a pure yaw error),
4. plus the yaw-rate feed-forward about the world z axis in body axes, R(q)^T e3 yawspeed
   (from a position setpoint's yaw rate; 0 for SET_ATTITUDE_TARGET),
5. each axis limited to MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX.

SET_ATTITUDE_TARGET's body rates are not this controller's business: PX4 v1.16's mavlink
receiver publishes them as a separate vehicle_rates_setpoint that competes with this
controller's (measured, docs/px4-compat.md §5), which the autopilot reproduces before the
rate loop (flight_stack.offboard_rates, SIM_OF_RATES) for either set of loops.

One vehicle or many (docs/design.md §14): every quaternion and vector is a tuple of floats
(one vehicle) or of numpy arrays of shape (N,) (a batch), the law's branches are
element-wise selects (`ude_offboard.control.elementwise`), and the gains are shared.
"""

from __future__ import annotations

import math

import numpy as np

from sim_vehicle.px4_rate import Px4RateControl
from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import ZERO3, Vec3, cross, dot

E3: Vec3 = (0.0, 0.0, 1.0)


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def asin(x: ew.Real) -> ew.Real:
    return np.arcsin(x) if ew.is_batch(x) else math.asin(x)


def canonical(q: Quat) -> Quat:
    """The one of q, -q with a non-negative scalar part (PX4's Quaternion::canonical)."""
    if not ew.is_batch(q[0]):
        return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])
    s = ew.sign_nonnegative(q[0])  # x (-1) is exact: the same numbers as the branch
    return (s * q[0], s * q[1], s * q[2], s * q[3])


def shortest_rotation(src: Vec3, dst: Vec3) -> Quat:
    """The quaternion of the shortest rotation taking unit `src` onto unit `dst` (PX4's
    Quaternion(src, dst)); for opposite vectors a half turn about an axis normal to src."""
    c = cross(src, dst)
    d = dot(src, dst)
    opposite = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2] < 1e-10) & (d < 0.0)
    if not ew.any_(opposite):
        return qm.normalize((d + 1.0, c[0], c[1], c[2]))
    # The axis least aligned with src (per element for a batch: 0/1 factors, exact).
    a = (abs(src[0]), abs(src[1]), abs(src[2]))
    x_least = (a[0] < a[1]) & (a[0] < a[2])
    y_least = ew.not_(a[0] < a[1]) & (a[1] < a[2])
    z_least = ew.not_(x_least) & ew.not_(y_least)
    ax = (x_least * 1.0, y_least * 1.0, z_least * 1.0)
    h = cross(src, ax)
    half = qm.normalize((abs(d) * 0.0, h[0], h[1], h[2]))
    if not ew.is_batch(opposite):
        return half
    turn = qm.normalize((d + 1.0, c[0], c[1], c[2]))
    return tuple(ew.where(opposite, half[i], turn[i]) for i in range(4))  # type: ignore[return-value]


class Px4AttitudeControl:
    """AttitudeControl::update: attitude setpoint -> body-rate setpoint (rad/s)."""

    def __init__(self) -> None:
        self.gain: Vec3 = ZERO3
        self.yaw_weight = 0.0
        self.rate_limit: Vec3 = ZERO3

    def configure(self, p: dict[str, float]) -> None:
        self.yaw_weight = clamp(p["MC_YAW_WEIGHT"], 0.0, 1.0)
        ky = p["MC_YAW_P"]
        if self.yaw_weight > 1e-4:  # compensate the weight's scaling of the yaw error
            ky /= self.yaw_weight
        self.gain = (p["MC_ROLL_P"], p["MC_PITCH_P"], ky)
        self.rate_limit = (math.radians(p["MC_ROLLRATE_MAX"]),
                           math.radians(p["MC_PITCHRATE_MAX"]),
                           math.radians(p["MC_YAWRATE_MAX"]))

    def update(self, q: Quat, qd: Quat, yawspeed_rad_s: ew.Real = 0.0) -> Vec3:
        e_z = qm.rotate(q, E3)
        e_z_d = qm.rotate(qd, E3)
        q_red = shortest_rotation(e_z, e_z_d)
        # Thrust axis exactly reversed: full attitude control (as AttitudeControl.cpp).
        reversed_ = (abs(q_red[1]) > 1.0 - 1e-5) | (abs(q_red[2]) > 1.0 - 1e-5)
        if ew.is_batch(reversed_):
            tilt = qm.multiply(q_red, q)
            q_red = tuple(ew.where(reversed_, qd[i], tilt[i]) for i in range(4))  # type: ignore[assignment]
        elif reversed_:
            q_red = qd
        else:
            q_red = qm.multiply(q_red, q)
        q_mix = canonical(qm.multiply(qm.conjugate(q_red), qd))
        c0 = ew.clip(q_mix[0], -1.0, 1.0)
        c3 = ew.clip(q_mix[3], -1.0, 1.0)
        w = self.yaw_weight
        zero = abs(c0) * 0.0  # +0.0, or zeros of the batch's shape
        qd_w = qm.multiply(q_red, (ew.cos(w * ew.acos(c0)), zero, zero, ew.sin(w * asin(c3))))
        qe = canonical(qm.multiply(qm.conjugate(q), qd_w))
        g = self.gain
        sp = [2.0 * qe[1] * g[0], 2.0 * qe[2] * g[1], 2.0 * qe[3] * g[2]]
        if ew.is_batch(yawspeed_rad_s) or yawspeed_rad_s:
            z_b = qm.rotate_inverse(q, E3)  # the world z axis in body axes
            sp = [sp[i] + z_b[i] * yawspeed_rad_s for i in range(3)]
        lim = self.rate_limit
        return (ew.clip(sp[0], -lim[0], lim[0]), ew.clip(sp[1], -lim[1], lim[1]),
                ew.clip(sp[2], -lim[2], lim[2]))


class Px4AttitudeStack:
    """mc_att_control over mc_rate_control, with the interface the autopilot flies
    (onboard_control.AttitudeControl's): attitude -> rates -> torque (N m)."""

    def __init__(self, vehicle: VehicleParams, params: dict[str, float]) -> None:
        self.attitude = Px4AttitudeControl()
        self.rate = Px4RateControl(vehicle)
        self.configure(params)

    def configure(self, p: dict[str, float]) -> None:
        self.attitude.configure(p)
        self.rate.configure(p)

    def reset(self) -> None:
        self.rate.reset()

    @property
    def integral(self) -> Vec3:
        return self.rate.integral

    def attitude_to_rates(self, q: Quat, qd: Quat, yawspeed_rad_s: float = 0.0) -> Vec3:
        return self.attitude.update(q, qd, yawspeed_rad_s)

    def rates_to_torque(self, dt_s: float, omega: Vec3, rate_sp: Vec3, integrate: bool,
                        rate_ff: Vec3 = ZERO3, thrust_n: float = 0.0) -> Vec3:
        """`rate_ff` is accepted for the interface and unused (no feed-forward in PX4)."""
        return self.rate.update(dt_s, omega, rate_sp, integrate, thrust_n)
