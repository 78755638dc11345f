"""ArduCopter 4.6's attitude controller (AC_AttitudeControl_Multi), the inner loop the
ArduPilot personality flies (docs/px4-compat.md §14).

Written from a reading of ArduPilot's `libraries/AC_AttitudeControl/AC_AttitudeControl.cpp`,
`AC_AttitudeControl_Multi.cpp`, `libraries/AC_PID/AC_PID.cpp` and `AP_Math/control.cpp`
(no code copied). The structure, with q the estimated attitude:

1. Input shaping (input_quaternion with ATC_RATE_FF_ENAB = 1): an attitude *target* q_t
   follows the desired q_d: the rotation error e = axis-angle(q_t^-1 q_d) gives per axis a
   target rate w_t = w_ff + sqrt_controller(e, 1 / ATC_INPUT_TC, a_max), whose change is
   limited to a_max dt; q_t advances by w_t dt. w_ff is the setpoint's body rates (the
   feed-forward), and q_d itself turns at w_ff between setpoints.
2. Angle controller (attitude_controller_run_quat): the error from q to q_t split as
   thrust-vector tilt (roll, pitch) then heading (yaw); rate setpoint = sqrt_controller(
   error, ATC_ANG_*_P, ATC_ACCEL_*_MAX / 2 clamped to 40..720 deg/s^2, 10..120 for yaw)
   plus w_t rotated into the body; beyond a 30 deg thrust error the yaw feed-forward is
   faded out, beyond 60 deg yaw holds the gyro's rate.
3. Rate PIDs (AC_PID::update_all, one per axis): the target through a low-pass at FLTT,
   the error at FLTE, the error's derivative at FLTD; u = P e + I + D de/dt with the
   integrator clamped to IMAX and not grown while the output saturates in its direction.
   u is normalized: AP_MotorsMatrix scales a quad's roll, pitch and yaw factors to +-0.5,
   so u = 1 moves the two rotors of an axis by half their range each way, which is the
   vehicle's `torque_max_nm` (configs/ardupilot_sitl_quad.toml): torque = u torque_max_nm.

The loop runs once per control tick (Copter runs it at 400 Hz; here at the vehicle's rate).
"""

from __future__ import annotations

import math

from sim_vehicle.px4_attitude import canonical, shortest_rotation
from sim_vehicle.px4_rate import alpha, clamp
from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.quaternion import IDENTITY, Quat
from ude_offboard.control.vec import ZERO3, Vec3

E3: Vec3 = (0.0, 0.0, 1.0)
# AC_AttitudeControl.h: the angle controller's acceleration limits (rad/s^2).
ACCEL_RP_CONTROLLER_RAD_S2 = (math.radians(40.0), math.radians(720.0))
ACCEL_Y_CONTROLLER_RAD_S2 = (math.radians(10.0), math.radians(120.0))
THRUST_ERROR_ANGLE_RAD = math.radians(30.0)  # AC_ATTITUDE_THRUST_ERROR_ANGLE
AXES = ("RLL", "PIT", "YAW")


def sqrt_controller(error: float, p: float, accel_max: float, dt_s: float) -> float:
    """AP_Math's sqrt_controller: linear P near zero, the square root of 2 a e (a constant
    deceleration) beyond a_max / p^2, and never past the error in one step."""
    if accel_max <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * accel_max * abs(error)), error)
    else:
        linear = accel_max / (p * p)
        if abs(error) > linear:
            rate = math.copysign(math.sqrt(2.0 * accel_max * (abs(error) - linear / 2.0)),
                                 error)
        else:
            rate = error * p
    if dt_s > 0.0:
        lim = abs(error) / dt_s
        return clamp(rate, -lim, lim)
    return rate


def axis_angle(q: Quat) -> Vec3:
    """The rotation vector (axis times angle, rad) of unit quaternion q, shortest way."""
    w, x, y, z = canonical(q)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (k * x, k * y, k * z)


def from_rotation_vector(v: Vec3) -> Quat:
    a = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if a < 1e-12:
        return qm.normalize((1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]))
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), v[0] * s, v[1] * s, v[2] * s)


def thrust_heading_error(q: Quat, q_target: Quat) -> tuple[Vec3, float]:
    """The body-frame error from q to q_target as a thrust-vector tilt (x, y) then a heading
    (z), and the thrust error angle (AC_AttitudeControl::thrust_heading_rotation_angles)."""
    q_err = qm.multiply(qm.conjugate(q), q_target)  # q_target seen from the body
    z_t = qm.rotate(q_err, E3)
    q_tilt = shortest_rotation(E3, z_t)
    tilt = axis_angle(q_tilt)
    heading = axis_angle(qm.multiply(qm.conjugate(q_tilt), q_err))
    thrust_error = math.acos(clamp(z_t[2], -1.0, 1.0))
    return (tilt[0], tilt[1], heading[2]), thrust_error


class CopterRatePid:
    """AC_PID for one axis (module docstring, 3.)."""

    def __init__(self) -> None:
        self.kp = self.ki = self.kd = 0.0
        self.imax = 0.5
        self.fltt = self.flte = self.fltd = 0.0
        self.reset()

    def reset(self) -> None:
        self.target = self.error = self.derivative = self.integrator = 0.0
        self._fresh = True

    def update(self, dt_s: float, target: float, measured: float, limit: bool) -> float:
        if self._fresh:
            self._fresh = False
            self.target, self.error, self.derivative = target, target - measured, 0.0
        else:
            last = self.error
            self.target += alpha(dt_s, self.fltt) * (target - self.target)
            self.error += alpha(dt_s, self.flte) * ((self.target - measured) - self.error)
            if dt_s > 0.0:
                self.derivative += alpha(dt_s, self.fltd) * ((self.error - last) / dt_s
                                                              - self.derivative)
        e = self.error
        if self.ki == 0.0:
            self.integrator = 0.0
        elif not limit or (self.integrator > 0.0 > e) or (self.integrator < 0.0 < e):
            self.integrator = clamp(self.integrator + e * self.ki * dt_s, -self.imax, self.imax)
        return self.kp * e + self.integrator + self.kd * self.derivative


class CopterAttitudeControl:
    """The three stages of the module docstring; `update` returns the body torque (N m)."""

    def __init__(self, vehicle: VehicleParams, params: dict[str, float]) -> None:
        self.torque_max = vehicle.torque_max_nm
        self.pids = (CopterRatePid(), CopterRatePid(), CopterRatePid())
        self.q_target: Quat = IDENTITY
        self.w_target: Vec3 = ZERO3  # the shaped target's rate, target frame
        self.rate_sp: Vec3 = ZERO3  # the last body-rate setpoint
        self.thrust_error_rad = 0.0
        self._limited = [False, False, False]
        self.configure(params)

    def configure(self, p: dict[str, float]) -> None:
        self.input_tc = p["ATC_INPUT_TC"]
        self.k_ang = tuple(p[f"ATC_ANG_{a}_P"] for a in AXES)
        # ATC_ACCEL_*_MAX are in centidegrees/s^2, as Copter's.
        self.accel_max = tuple(math.radians(p[f"ATC_ACCEL_{a}_MAX"] * 0.01) for a in "RPY")
        for pid, a in zip(self.pids, AXES, strict=True):
            pid.kp, pid.ki, pid.kd = p[f"ATC_RAT_{a}_P"], p[f"ATC_RAT_{a}_I"], p[f"ATC_RAT_{a}_D"]
            pid.imax = p[f"ATC_RAT_{a}_IMAX"]
            pid.fltt, pid.flte, pid.fltd = (p[f"ATC_RAT_{a}_FLTT"], p[f"ATC_RAT_{a}_FLTE"],
                                            p[f"ATC_RAT_{a}_FLTD"])

    def reset(self, q: Quat) -> None:
        """Target = the attitude now, at rest; integrators empty (Copter on the ground:
        reset_rate_controller_I_terms, relax_attitude_controllers)."""
        self.q_target = q
        self.w_target = ZERO3
        self.rate_sp = ZERO3
        self._limited = [False, False, False]
        for pid in self.pids:
            pid.reset()

    def shape(self, dt_s: float, q_desired: Quat, w_ff: Vec3) -> Quat:
        """Stage 1; returns q_desired turned by w_ff dt (Copter updates its caller's copy)."""
        w = self.w_target
        self.q_target = qm.normalize(qm.multiply(
            self.q_target, from_rotation_vector((w[0] * dt_s, w[1] * dt_s, w[2] * dt_s))))
        err = axis_angle(qm.multiply(qm.conjugate(self.q_target), q_desired))
        tc = max(self.input_tc, 0.01)
        out = []
        for i in range(3):
            desired = w_ff[i] + sqrt_controller(err[i], 1.0 / tc, self.accel_max[i], dt_s)
            step = self.accel_max[i] * dt_s
            out.append(clamp(desired, w[i] - step, w[i] + step) if step > 0.0 else desired)
        self.w_target = (out[0], out[1], out[2])
        return qm.normalize(qm.multiply(
            q_desired, from_rotation_vector((w_ff[0] * dt_s, w_ff[1] * dt_s, w_ff[2] * dt_s))))

    def angle_to_rates(self, dt_s: float, q: Quat, gyro_z: float) -> Vec3:
        """Stage 2: the body-rate setpoint."""
        err, self.thrust_error_rad = thrust_heading_error(q, self.q_target)
        rp_lo, rp_hi = ACCEL_RP_CONTROLLER_RAD_S2
        y_lo, y_hi = ACCEL_Y_CONTROLLER_RAD_S2
        lims = (clamp(self.accel_max[0] / 2, rp_lo, rp_hi),
                clamp(self.accel_max[1] / 2, rp_lo, rp_hi),
                clamp(self.accel_max[2] / 2, y_lo, y_hi))
        r = [sqrt_controller(err[i], self.k_ang[i], lims[i], dt_s) for i in range(3)]
        ff = qm.rotate(qm.multiply(qm.conjugate(q), self.q_target), self.w_target)
        te, a = self.thrust_error_rad, THRUST_ERROR_ANGLE_RAD
        if te > 2.0 * a:
            r[2] = gyro_z
        elif te > a:
            s = 1.0 - (te - a) / a
            r = [r[0] + ff[0] * s, r[1] + ff[1] * s, r[2] + ff[2]]
            r[2] = gyro_z * (1.0 - s) + r[2] * s
        else:
            r = [r[0] + ff[0], r[1] + ff[1], r[2] + ff[2]]
        return (r[0], r[1], r[2])

    def rates_to_torque(self, dt_s: float, omega: Vec3, rate_sp: Vec3) -> Vec3:
        """Stage 3: normalized rate-PID outputs (clipped to +-1 as the motors do) in N m."""
        self.rate_sp = rate_sp
        out = []
        for i, pid in enumerate(self.pids):
            u = pid.update(dt_s, rate_sp[i], omega[i], self._limited[i])
            uc = clamp(u, -1.0, 1.0)
            self._limited[i] = uc != u
            out.append(uc * self.torque_max[i])
        return (out[0], out[1], out[2])

    def update(self, dt_s: float, q: Quat, omega: Vec3, q_desired: Quat,
               w_ff: Vec3) -> tuple[Vec3, Quat]:
        """All three stages: (torque N m, q_desired advanced by the feed-forward)."""
        q_next = self.shape(dt_s, q_desired, w_ff)
        rate_sp = self.angle_to_rates(dt_s, q, omega[2])
        return self.rates_to_torque(dt_s, omega, rate_sp), q_next


def angle_boost(throttle: float, q: Quat) -> float:
    """AC_AttitudeControl_Multi::get_throttle_boosted: the throttle divided by the cosine of
    the tilt (clamped at 0.1: at most x10), faded to 0 between 84 and 90 deg of tilt
    (10 cos(roll) cos(pitch) clamped to 0..1)."""
    roll, pitch, _ = qm.to_euler_zyx(q)
    cos_tilt = math.cos(roll) * math.cos(pitch)
    inverted = clamp(10.0 * cos_tilt, 0.0, 1.0)
    return throttle * inverted / clamp(cos_tilt, 0.1, 1.0)
