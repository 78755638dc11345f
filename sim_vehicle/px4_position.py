"""PX4 v1.16's multicopter position controller (mc_pos_control) for the PX4 personality: the
autopilot's own modes and OFFBOARD's SET_POSITION_TARGET_LOCAL_NED (docs/px4-compat.md §12).

Written from a reading of PX4's sources (no code copied):
`src/modules/mc_pos_control/PositionControl/PositionControl.cpp` and `ControlMath.cpp`,
`MulticopterPositionControl.cpp` (the state it is given), and
`src/modules/mavlink/mavlink_receiver.cpp` (handle_message_set_position_target_local_ned:
how type_mask becomes a trajectory setpoint). Per NED axis, NaN (here: None on input,
NaN inside, as PX4 does) for a component that was not given:

    v_sp  = v_ff + MPC_XY_P / MPC_Z_P (p_sp - p)          (only the given terms)
            horizontal norm limited to MPC_XY_VEL_MAX, the position part having priority
            (ControlMath::constrainXY); vertical to [-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN]
    a_sp  = a_ff + P_acc (v_sp - v) + i - D_acc dv/dt     (MPC_*_VEL_P/I/D_ACC; dv/dt the
            velocity estimate's derivative low-passed at MPC_VELD_LP, 5 Hz)
    b3    = (-a_x, -a_y, g) / |.|, its tilt limited to MPC_TILTMAX_AIR (ControlMath::limitTilt;
            horizontal and vertical acceleration decoupled, v1.16's default)
    T     = b3 min((a_z h / g - h) / b3_z, -MPC_THR_MIN)  (h = MPC_THR_HOVER: the hover-thrust
            estimate, normalized thrust; negative = up)
    then the vertical thrust is limited keeping MPC_THR_XY_MARG for the horizontal, the
    horizontal limited to what MPC_THR_MAX leaves; anti-windup: vertical integral frozen
    against a thrust limit and clamped to +-g, horizontal by tracking (gain 2 / P_acc,
    Rundqwist 1990) while saturated.
    attitude: body z along -T with the yaw setpoint's heading (ControlMath::bodyzToAttitude),
    collective thrust |T|; yaw not given: the current heading, yaw rate not given: 0.

The hover-thrust estimator (mc_hover_thrust_estimator) is not modelled: MPC_THR_HOVER
starts at the vehicle's own m g / thrust_max_n (where PX4's estimate converges) and the
vertical integral takes up any difference (a payload).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_vehicle.onboard_control import quat_from_columns, yaw_of
from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import Vec3

NAN = float("nan")
Opt3 = tuple[float | None, float | None, float | None]
NONE3: Opt3 = (None, None, None)
# CONSTANTS_ONE_G: PX4 scales thrust by the standard gravity, not the vehicle's.
ONE_G = 9.80665


@dataclass(frozen=True)
class PositionTarget:
    """A trajectory setpoint (PX4's trajectory_setpoint), NED; None = not given."""

    pos: Opt3 = NONE3
    vel: Opt3 = NONE3
    acc: Opt3 = NONE3
    yaw: float | None = None
    yaw_rate: float | None = None

    def valid(self) -> bool:
        """PositionControl::_inputValid: every axis has some setpoint and x, y come in pairs."""
        for i in range(3):
            if self.pos[i] is None and self.vel[i] is None and self.acc[i] is None:
                return False
        return all((v[0] is None) == (v[1] is None) for v in (self.pos, self.vel, self.acc))


def _nan(v: Opt3) -> list[float]:
    return [NAN if x is None else float(x) for x in v]


def _add_if_not_nan(sp: list[float], add: list[float]) -> None:
    """PositionControl's _addIfNotNan, per axis: a NaN addition changes nothing, a NaN
    setpoint takes the addition."""
    for i in range(3):
        if math.isfinite(sp[i]) and math.isfinite(add[i]):
            sp[i] += add[i]
        elif not math.isfinite(sp[i]):
            sp[i] = add[i]


def constrain_xy(v0: tuple[float, float], v1: tuple[float, float], vmax: float
                 ) -> tuple[float, float]:
    """ControlMath::constrainXY: v0 + v1 limited to vmax, v0 keeping priority."""
    s = (v0[0] + v1[0], v0[1] + v1[1])
    if math.hypot(*s) <= vmax:
        return s
    n0 = math.hypot(*v0)
    if n0 >= vmax:
        return (v0[0] / n0 * vmax, v0[1] / n0 * vmax)
    if math.hypot(v1[0] - v0[0], v1[1] - v0[1]) < 0.001:
        return (v0[0] / n0 * vmax, v0[1] / n0 * vmax)
    n1 = math.hypot(*v1)
    if n0 < 0.001:
        return (v1[0] / n1 * vmax, v1[1] / n1 * vmax)
    u1 = (v1[0] / n1, v1[1] / n1)
    m = u1[0] * v0[0] + u1[1] * v0[1]
    c = v0[0] * v0[0] + v0[1] * v0[1] - vmax * vmax
    k = -m + math.sqrt(m * m - c)
    return (v0[0] + u1[0] * k, v0[1] + u1[1] * k)


def limit_tilt(b: list[float], max_rad: float) -> list[float]:
    """ControlMath::limitTilt about the world z axis, for a unit vector b."""
    d = max(-1.0, min(1.0, b[2]))
    angle = min(math.acos(d), max_rad)
    rej = [b[0], b[1], b[2] - d]
    n = math.sqrt(rej[0] ** 2 + rej[1] ** 2 + rej[2] ** 2)
    if n * n < 1.2e-7:  # FLT_EPSILON: exactly vertical
        rej, n = [1.0, 0.0, 0.0], 1.0
    s, c = math.sin(angle) / n, math.cos(angle)
    return [s * rej[0], s * rej[1], c + s * rej[2]]


def bodyz_to_attitude(body_z: list[float], yaw: float) -> Quat:
    """ControlMath::bodyzToAttitude: body z along `body_z`, heading `yaw`."""
    n = math.sqrt(body_z[0] ** 2 + body_z[1] ** 2 + body_z[2] ** 2)
    z = [0.0, 0.0, 1.0] if n * n < 1.2e-7 else [body_z[0] / n, body_z[1] / n, body_z[2] / n]
    yc = (-math.sin(yaw), math.cos(yaw), 0.0)
    x = [yc[1] * z[2] - yc[2] * z[1], yc[2] * z[0] - yc[0] * z[2], yc[0] * z[1] - yc[1] * z[0]]
    if z[2] < 0.0:  # keep the nose to the front while inverted
        x = [-x[0], -x[1], -x[2]]
    if abs(z[2]) < 1e-6:
        x = [0.0, 0.0, 1.0]
    nx = math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
    x = [x[0] / nx, x[1] / nx, x[2] / nx]
    y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]]
    return quat_from_columns((x[0], x[1], x[2]), (y[0], y[1], y[2]), (z[0], z[1], z[2]))


class Px4PositionControl:
    """Position, velocity and acceleration setpoints -> attitude and collective thrust."""

    def __init__(self, vehicle: VehicleParams, params: dict[str, float]) -> None:
        self.thrust_max_n = vehicle.thrust_max_n
        self.configure(params)
        self.reset()

    def configure(self, p: dict[str, float]) -> None:
        self.k_pos = (p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"])
        self.k_vel = (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"])
        self.k_vel_i = (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"])
        self.k_vel_d = (p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"])
        self.vxy_max = p["MPC_XY_VEL_MAX"]
        self.vz_up_max = p["MPC_Z_VEL_MAX_UP"]
        self.vz_down_max = p["MPC_Z_VEL_MAX_DN"]
        self.tilt_max = math.radians(p["MPC_TILTMAX_AIR"])
        self.hover = p["MPC_THR_HOVER"]
        self.thr_min = max(p["MPC_THR_MIN"], -10e-4)
        self.thr_max = p["MPC_THR_MAX"]
        self.thr_xy_margin = p["MPC_THR_XY_MARG"]
        self.veld_lp_hz = p["MPC_VELD_LP"]

    def reset(self) -> None:
        self.integral: list[float] = [0.0, 0.0, 0.0]
        self._prev_vel: Vec3 | None = None
        self.vel_dot: list[float] = [0.0, 0.0, 0.0]
        self.acc_sp: list[float] = [0.0, 0.0, 0.0]
        self.vel_sp: list[float] = [0.0, 0.0, 0.0]
        self.thrust_sp: list[float] = [0.0, 0.0, 0.0]  # normalized, NED (negative z = up)

    def _velocity_derivative(self, dt_s: float, vel: Vec3) -> None:
        """MulticopterPositionControl's BlockDerivative: (v - v_prev) / dt low-passed at
        MPC_VELD_LP (BlockLowPass: a = b / (1 + b), b = 2 pi fc dt)."""
        prev = self._prev_vel
        self._prev_vel = vel
        if prev is None or not dt_s > 0.0:
            return
        b = 2.0 * math.pi * self.veld_lp_hz * dt_s
        a = b / (1.0 + b) if self.veld_lp_hz > 0.0 else 1.0
        for i in range(3):
            raw = (vel[i] - prev[i]) / dt_s
            self.vel_dot[i] += a * (raw - self.vel_dot[i])

    def track(self, dt_s: float, pos: Vec3, vel: Vec3, q: Quat, target: PositionTarget,
              speed_up: float, speed_down: float, integrate: bool) -> tuple[Quat, float, float]:
        """One step for a valid target: (attitude setpoint, thrust N, yaw-rate feed-forward)."""
        self._velocity_derivative(dt_s, vel)
        g = ONE_G
        # _positionControl
        pos_sp = _nan(target.pos)
        vel_sp = _nan(target.vel)
        vel_pos = [(pos_sp[i] - pos[i]) * self.k_pos[i] for i in range(3)]
        _add_if_not_nan(vel_sp, vel_pos)
        vel_pos = [v if math.isfinite(v) else 0.0 for v in vel_pos]
        vxy = constrain_xy((vel_pos[0], vel_pos[1]),
                           (vel_sp[0] - vel_pos[0], vel_sp[1] - vel_pos[1]), self.vxy_max)
        vel_sp[0], vel_sp[1] = vxy
        vel_sp[2] = max(-speed_up, min(speed_down, vel_sp[2])) if math.isfinite(vel_sp[2]) \
            else NAN
        self.vel_sp = vel_sp
        # _velocityControl
        ii = self.integral
        ii[2] = max(-g, min(g, ii[2]))
        err = [vel_sp[i] - vel[i] for i in range(3)]
        acc_pid = [err[i] * self.k_vel[i] + ii[i] - self.vel_dot[i] * self.k_vel_d[i]
                   for i in range(3)]
        acc_sp = _nan(target.acc)
        _add_if_not_nan(acc_sp, acc_pid)
        self.acc_sp = acc_sp
        thr = self._acceleration_control(acc_sp)
        if (thr[2] >= -self.thr_min and err[2] >= 0.0) or (thr[2] <= -self.thr_max
                                                           and err[2] <= 0.0):
            err[2] = 0.0
        xy_norm = math.hypot(thr[0], thr[1])
        tmax2 = self.thr_max * self.thr_max
        allocated = min(xy_norm, self.thr_xy_margin)
        thr[2] = max(thr[2], -math.sqrt(max(0.0, tmax2 - allocated * allocated)))
        rest = tmax2 - thr[2] * thr[2]
        txy_max = math.sqrt(rest) if rest > 0.0 else 0.0
        if xy_norm > txy_max:
            thr[0], thr[1] = thr[0] / xy_norm * txy_max, thr[1] / xy_norm * txy_max
        k = g / self.hover
        prod = (thr[0] * k, thr[1] * k)
        if acc_sp[0] ** 2 + acc_sp[1] ** 2 > prod[0] ** 2 + prod[1] ** 2:
            arw = 2.0 / self.k_vel[0]
            err[0] -= arw * (acc_sp[0] - prod[0])
            err[1] -= arw * (acc_sp[1] - prod[1])
        if integrate:
            for i in range(3):
                if math.isfinite(err[i]):
                    ii[i] += err[i] * self.k_vel_i[i] * dt_s
        self.thrust_sp = thr
        yaw = target.yaw if target.yaw is not None else yaw_of(q)
        yaw_rate = target.yaw_rate if target.yaw_rate is not None else 0.0
        q_sp = bodyz_to_attitude([-thr[0], -thr[1], -thr[2]], yaw)
        t_norm = math.sqrt(thr[0] ** 2 + thr[1] ** 2 + thr[2] ** 2)
        return q_sp, t_norm * self.thrust_max_n, yaw_rate

    def _acceleration_control(self, acc_sp: list[float]) -> list[float]:
        body_z = [-acc_sp[0], -acc_sp[1], ONE_G]
        n = math.sqrt(body_z[0] ** 2 + body_z[1] ** 2 + body_z[2] ** 2)
        body_z = limit_tilt([body_z[0] / n, body_z[1] / n, body_z[2] / n], self.tilt_max)
        h = self.hover
        thrust_ned_z = acc_sp[2] * (h / ONE_G) - h
        collective = min(thrust_ned_z / body_z[2], -self.thr_min)
        return [body_z[0] * collective, body_z[1] * collective, body_z[2] * collective]

    def update(self, dt_s: float, pos: Vec3, vel: Vec3, pos_sp: tuple, vz_up: float,
               vz_down: float, yaw_sp: float, integrate: bool = True) -> tuple[Quat, float]:
        """The autopilot's own modes (onboard_control.PositionControl's interface): hold
        `pos_sp`; a None z descends at `vz_down`; climbs limited to `vz_up`."""
        z = pos_sp[2]
        target = PositionTarget(pos=(pos_sp[0], pos_sp[1], z),
                                vel=(None, None, vz_down if z is None else None), yaw=yaw_sp)
        q = (math.cos(yaw_sp / 2.0), 0.0, 0.0, math.sin(yaw_sp / 2.0))
        q_sp, thrust_n, _ = self.track(dt_s, pos, vel, q, target, vz_up, vz_down, integrate)
        return q_sp, thrust_n


# SET_POSITION_TARGET_LOCAL_NED: coordinate frames PX4 v1.16 takes, and type_mask bits
# (POSITION_TARGET_TYPEMASK: a set bit ignores the field).
FRAME_LOCAL_NED, FRAME_BODY_NED = 1, 8
TM_POS, TM_VEL, TM_ACC = (1, 2, 4), (8, 16, 32), (64, 128, 256)
TM_FORCE, TM_YAW, TM_YAW_RATE = 512, 1024, 2048


def position_target(frame: int, type_mask: int, pos: Vec3, vel: Vec3, acc: Vec3, yaw: float,
                    yaw_rate: float, q: Quat) -> PositionTarget | str:
    """The trajectory setpoint of a SET_POSITION_TARGET_LOCAL_NED as PX4 v1.16's mavlink
    receiver builds it (handle_message_set_position_target_local_ned), or why it is refused.
    MAV_FRAME_LOCAL_NED: each field given unless its bit is set. MAV_FRAME_BODY_NED: no
    position; velocity and acceleration (all three, or none if any bit is set) rotated from
    the body axes by the attitude estimate `q`. FORCE_SET with an acceleration: refused (PX4:
    "force not supported"); nothing given: refused ("invalid"); a setpoint PositionControl
    cannot fly (an axis with nothing, x and y not both given): refused here, where PX4 would
    take it as an offboard signal and fly its position controller's failsafe instead."""

    def pick(v: Vec3, bits: tuple[int, int, int]) -> Opt3:
        return tuple(None if type_mask & b else float(v[i]) for i, b in enumerate(bits))  # type: ignore[return-value]

    if frame == FRAME_LOCAL_NED:
        p, v, a = pick(pos, TM_POS), pick(vel, TM_VEL), pick(acc, TM_ACC)
    elif frame == FRAME_BODY_NED:
        p = NONE3

        def body(x: Vec3, bits: tuple[int, int, int]) -> Opt3:
            if any(type_mask & b for b in bits):
                return NONE3
            return qm.rotate(q, (float(x[0]), float(x[1]), float(x[2])))

        v, a = body(vel, TM_VEL), body(acc, TM_ACC)
    else:
        return f"coordinate frame {frame} unsupported"
    y = None if type_mask & TM_YAW else float(yaw)
    yr = None if type_mask & TM_YAW_RATE else float(yaw_rate)
    given = [x for x in (*p, *v, *a, y, yr) if x is not None]
    if not all(map(math.isfinite, given)):
        return "non-finite field"
    if all(x is None for x in (*p, *v, *a)):
        return "missing position, velocity or acceleration"
    if type_mask & TM_FORCE and any(x is not None for x in a):
        return "force not supported"
    target = PositionTarget(p, v, a, y, yr)
    if not target.valid():
        return "an axis without setpoint, or x and y not given together"
    return target
