"""The autopilot's onboard controllers for the Mambo: the loops that turn a setpoint into
body torque (every other vehicle flies PX4 v1.16's own loops: px4_attitude.py,
px4_rate.py, px4_position.py; autopilot_params.OWN_LOOPS).

`AttitudeControl` stands in for PX4's `mc_att_control` (reduced attitude first, yaw
weighted, quaternion error times P to body rates, then a rate PI with feed-forward);
`PositionControl` is PX4's `mc_pos_control` in miniature, for the autopilot's own modes
(take-off, hold, land, RTL); `OnboardUde` is the paper's attitude UDE (eqs (15)-(31)) from
the control core, flown onboard instead of `AttitudeControl` when SIM_ATT_CTRL = 1.
They are apart from the state machine (autopilot.py) because they are control laws: pure
functions of the measurement and their own integrators, with no mode logic
(docs/design.md §5, docs/px4-compat.md).
"""

from __future__ import annotations

import math

from ude_offboard.control import quaternion as qm
from ude_offboard.control.attitude_ude import AttitudeUde
from ude_offboard.control.params import AttitudeUdeParams, VehicleParams
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import ZERO3, Vec3, cross, dot, norm


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def quat_from_columns(b1: Vec3, b2: Vec3, b3: Vec3) -> Quat:
    """Quaternion of the rotation whose matrix has columns b1, b2, b3 (body axes in NED)."""
    m00, m10, m20 = b1
    m01, m11, m21 = b2
    m02, m12, m22 = b3
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2.0
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2.0
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2.0
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return qm.normalize(q)


def yaw_of(q: Quat) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def attitude_from_thrust_dir(b3: Vec3, yaw_rad: float) -> Quat:
    """Body z axis along `b3` (unit, NED) with the heading closest to `yaw_rad`."""
    xc = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
    b2 = cross(b3, xc)
    n = norm(b2)
    if n < 1e-6:
        b2 = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    else:
        b2 = (b2[0] / n, b2[1] / n, b2[2] / n)
    b1 = cross(b2, b3)
    return quat_from_columns(b1, b2, b3)


class AttitudeControl:
    """PX4 mc_att_control style: reduced attitude first, yaw weighted (Brescianini et al.),
    quaternion error times P gives body rate setpoints, plus the feed-forward rates; then a
    rate PI scaled by the inertia, with the gyroscopic term compensated."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.j = vehicle.inertia_kg_m2
        self.torque_max = vehicle.torque_max_nm
        self.k_att = (15.0, 15.0, 6.0)
        self.yaw_w = 0.4
        self.k_rate = (55.0, 55.0, 20.0)
        self.k_i = 150.0
        self.rate_max = (12.0, 12.0, 4.0)
        self.integral: Vec3 = ZERO3
        self._prev_ff: Vec3 | None = None

    def reset(self) -> None:
        self.integral = ZERO3
        self._prev_ff = None

    def configure(self, p: dict[str, float]) -> None:
        self.yaw_w = clamp(p["MC_YAW_WEIGHT"], 0.0, 1.0)
        self.k_att = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
        self.k_rate = (p["SIM_RATE_K_RP"], p["SIM_RATE_K_RP"], p["SIM_RATE_K_Y"])
        self.k_i = p["SIM_RATE_I"]

    def attitude_to_rates(self, q: Quat, qd: Quat, yawspeed_rad_s: float = 0.0) -> Vec3:
        """`yawspeed_rad_s` is for the interface PX4's loops share (px4_attitude.py);
        the autopilot's own modes never ask this loop for a yaw rate."""
        e_z = qm.rotate(q, (0.0, 0.0, 1.0))
        e_z_d = qm.rotate(qd, (0.0, 0.0, 1.0))
        d = dot(e_z, e_z_d)
        full = qd
        if d > -0.9999:
            c = cross(e_z, e_z_d)
            q_tilt = qm.normalize((1.0 + d, c[0], c[1], c[2]))
            qd_red = qm.multiply(q_tilt, q)
            q_mix = qm.multiply(qm.conjugate(qd_red), qd)
            if q_mix[0] < 0.0:
                q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
            w = clamp(q_mix[0], -1.0, 1.0)
            z = clamp(q_mix[3], -1.0, 1.0)
            yw = self.yaw_w
            full = qm.multiply(qd_red, (math.cos(yw * math.acos(w)), 0.0, 0.0,
                                        math.sin(yw * math.asin(z))))
        qe = qm.multiply(qm.conjugate(q), full)
        s = 2.0 if qe[0] >= 0.0 else -2.0
        ky = self.k_att[2] / self.yaw_w if self.yaw_w > 1e-4 else self.k_att[2]
        return (s * qe[1] * self.k_att[0], s * qe[2] * self.k_att[1], s * qe[3] * ky)

    def rates_to_torque(self, dt_s: float, omega: Vec3, rate_sp: Vec3, integrate: bool,
                        rate_ff: Vec3 = ZERO3, thrust_n: float = 0.0) -> Vec3:
        """Rate PI with feed-forward: the angular acceleration of the feed-forward rates
        (finite difference between ticks, as the setpoint arrives at the control rate) is
        applied through J, and the gyroscopic term w x Jw is compensated. `thrust_n` is for
        the interface PX4's loops share (their allocator feedback); unused here."""
        prev = self._prev_ff
        self._prev_ff = rate_ff
        ff = prev is not None and dt_s > 0.0
        j, k_rate, rate_max, torque_max = self.j, self.k_rate, self.rate_max, self.torque_max
        gyro = cross(omega, (j[0] * omega[0], j[1] * omega[1], j[2] * omega[2]))
        ii = list(self.integral)
        out = [0.0, 0.0, 0.0]
        for i in range(3):
            dff = clamp((rate_ff[i] - prev[i]) / dt_s, -200.0, 200.0) if ff else 0.0  # type: ignore[index]
            e = clamp(rate_sp[i], -rate_max[i], rate_max[i]) - omega[i]
            t = j[i] * (k_rate[i] * e + ii[i] + dff) + gyro[i]
            tc = out[i] = clamp(t, -torque_max[i], torque_max[i])
            # Integrate only while unsaturated in the error's direction, and less at large
            # errors (PX4's i_factor), so a big slew does not wind the integral up.
            if integrate and (tc == t or (t > tc) != (e > 0.0)):
                f = max(0.0, 1.0 - (e / 1.0) ** 2)
                lim = 2.0 * k_rate[i]
                ii[i] = clamp(ii[i] + f * self.k_i * e * dt_s, -lim, lim)
        self.integral = (ii[0], ii[1], ii[2])
        return (out[0], out[1], out[2])


class PositionControl:
    """PD/PI cascade for the autopilot's own modes: position P -> velocity PI -> acceleration
    -> thrust vector -> attitude and collective thrust (PX4 mc_pos_control in miniature)."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.g = vehicle.gravity_m_s2
        self.thrust_max = vehicle.thrust_max_n
        self.k_pos = (1.5, 1.5, 2.0)
        self.k_vel = (4.0, 4.0, 6.0)
        self.k_vel_i = (1.0, 1.0, 3.0)
        self.integral: Vec3 = ZERO3
        self.tilt_max = math.radians(35.0)
        self.vxy_max = 2.0
        self.hover_norm = vehicle.hover_thrust_n / vehicle.thrust_max_n

    def reset(self) -> None:
        self.integral = ZERO3

    def configure(self, p: dict[str, float]) -> None:
        self.hover_norm = p["MPC_THR_HOVER"]
        self.tilt_max = math.radians(p["MPC_TILTMAX_AIR"])
        self.vxy_max = p["MPC_XY_VEL_MAX"]

    def update(self, dt_s: float, pos: Vec3, vel: Vec3, pos_sp: tuple, vz_up: float,
               vz_down: float, yaw_sp: float, integrate: bool = True) -> tuple[Quat, float]:
        """pos_sp entries may be None (velocity 0 on that axis, or `vz_down` on z)."""
        vsp = [0.0, 0.0, 0.0]
        for i in range(3):
            if pos_sp[i] is not None:
                vsp[i] = self.k_pos[i] * (pos_sp[i] - pos[i])
        if pos_sp[2] is None:
            vsp[2] = vz_down
        h = math.hypot(vsp[0], vsp[1])
        if h > self.vxy_max:
            vsp[0] *= self.vxy_max / h
            vsp[1] *= self.vxy_max / h
        vsp[2] = clamp(vsp[2], -vz_up, vz_down)
        e = (vsp[0] - vel[0], vsp[1] - vel[1], vsp[2] - vel[2])
        ii = self.integral
        if integrate:
            ii = tuple(clamp(ii[i] + self.k_vel_i[i] * e[i] * dt_s, -3.0, 3.0)
                       for i in range(3))  # type: ignore[assignment]
            self.integral = ii
        acc = [self.k_vel[i] * e[i] + ii[i] for i in range(3)]
        # Hover thrust from MPC_THR_HOVER, as PX4 scales its acceleration command.
        hover_n = self.hover_norm * self.thrust_max
        az = clamp(acc[2], -0.8 * self.g, 0.8 * self.g)
        fz = hover_n * (az - self.g) / self.g  # desired thrust force z (NED, negative = up)
        fz = min(fz, -0.1 * hover_n)
        fx, fy = hover_n * acc[0] / self.g, hover_n * acc[1] / self.g
        hmax = -fz * math.tan(self.tilt_max)
        fh = math.hypot(fx, fy)
        if fh > hmax:
            fx, fy = fx * hmax / fh, fy * hmax / fh
        f = (fx, fy, fz)
        fn = norm(f)
        thrust = min(fn, self.thrust_max)
        b3 = (-f[0] / fn, -f[1] / fn, -f[2] / fn)
        return attitude_from_thrust_dir(b3, yaw_sp), thrust


class OnboardUde(AttitudeUde):
    """The paper's attitude UDE (eqs (15)-(31)) tracking (q_m, omega_m) = the setpoint's
    attitude and feed-forward rates; d(omega_m)/dt from their difference between ticks; the
    torque clamped to the vehicle's limits."""

    def __init__(self, params: AttitudeUdeParams, vehicle: VehicleParams) -> None:
        self._prev_rates: Vec3 | None = None
        super().__init__(params, vehicle)

    def reset(self) -> None:
        super().reset()
        self._prev_rates = None

    def track(self, dt_s: float, q: Quat, omega: Vec3, q_sp: Quat, rates_sp: Vec3,
              frozen: bool) -> Vec3:
        """`frozen` (on the ground, or held before a toss): start again from rest."""
        if frozen:
            self.reset()
        prev = self._prev_rates
        r = rates_sp
        self._prev_rates = r
        if prev is None or dt_s <= 0.0:
            dw: Vec3 = ZERO3
        else:
            dw = ((r[0] - prev[0]) / dt_s, (r[1] - prev[1]) / dt_s, (r[2] - prev[2]) / dt_s)
        tau = self.update(dt_s, q, omega, q_sp, r, dw)
        tm = self.vehicle.torque_max_nm
        return (clamp(tau[0], -tm[0], tm[0]), clamp(tau[1], -tm[1], tm[1]),
                clamp(tau[2], -tm[2], tm[2]))
