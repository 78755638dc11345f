"""A PX4-like autopilot for the simulated Mambo: modes, arming, offboard rules, controllers.

Pure: no sockets, no clocks. The endpoint feeds it decoded setpoints and commands with the
vehicle time and calls `update()` once per control tick with the plant's sensor sample; it
returns the collective thrust and body torque that the plant's mixer realizes. The plant is
the paper's rigid body (eqs (1)-(4)); the onboard attitude loop stands in for PX4's
`mc_att_control` (quaternion P to rate setpoints, rate PID with feed-forward), or, with
`SIM_ATT_CTRL = 1`, the paper's attitude UDE (eqs (15)-(31)) from the control core.

PX4 behaviour reproduced (see PX4_COMPAT.md; v1.16 measurements where the docs disagree):
- custom_mode = main << 16 | sub << 24; boots in AUTO.LOITER (Hold), as PX4 without RC.
- Arming: refused in OFFBOARD until the offboard signal is present (one accepted setpoint
  within COM_OF_LOSS_T is enough, as measured); refused in manual modes (no RC). Disarm in
  the air is refused unless param2 = 21196 (force).
- DO_SET_MODE OFFBOARD on the ground is accepted with no stream (measured v1.16). In the air
  it needs a stream: accepted setpoints with no gap > 0.5 s (> 2 Hz) for at least
  SIM_OF_STREAM_T seconds (default 1 s, the documented rule; 0 reproduces v1.16's code,
  which only needs the signal present).
- Offboard loss: no accepted setpoint for COM_OF_LOSS_T while OFFBOARD is the selected mode
  trips the failsafe COM_OBL_RC_ACT (PX4 numbering: 4 Land (default here; PX4's default
  0 = Position is not available without RC), 5 Hold, 7 Disarm). OFFBOARD resumes by itself
  when setpoints come back (measured), unless the vehicle was disarmed.
- SET_ATTITUDE_TARGET type_mask: 1/2/4 ignore body roll/pitch/yaw rate, 32 thrust_body,
  64 ignore throttle (keep the last thrust), 128 ignore attitude. Attitude has priority and
  rates are feed-forward; with the attitude ignored, rates are flown alone if the roll and
  pitch rate bits are clear; with neither, the message is no setpoint (as PX4's
  offboard_control_mode with no flag set).
- SET_ACTUATOR_CONTROL_TARGET group 0: accepted here (PX4 >= 1.14 ignores it).
- Land detector on ground contact; auto-disarm COM_DISARM_LAND after landing and
  COM_DISARM_PRFLT after arming without taking off.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from sim_vehicle.sensors import SensorSample
from ude_offboard.control import quaternion as qm
from ude_offboard.control.attitude_ude import AttitudeUde
from ude_offboard.control.params import AttitudeUdeParams, VehicleParams
from ude_offboard.control.quaternion import IDENTITY, Quat
from ude_offboard.control.vec import ZERO3, Vec3, cross, dot, norm

# PX4 main modes and AUTO sub modes (px4_custom_mode.h).
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1, 2, 3, 4, 5, 6, 7)
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

MODE_NAMES: dict[tuple[int, int], str] = {
    (MAIN_MANUAL, 0): "MANUAL",
    (MAIN_ALTCTL, 0): "ALTCTL",
    (MAIN_POSCTL, 0): "POSCTL",
    (MAIN_ACRO, 0): "ACRO",
    (MAIN_OFFBOARD, 0): "OFFBOARD",
    (MAIN_STABILIZED, 0): "STABILIZED",
    (MAIN_AUTO, SUB_READY): "AUTO.READY",
    (MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_AUTO, SUB_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_MISSION): "AUTO.MISSION",
    (MAIN_AUTO, SUB_RTL): "AUTO.RTL",
    (MAIN_AUTO, SUB_LAND): "AUTO.LAND",
}
OFFBOARD = (MAIN_OFFBOARD, 0)
LOITER = (MAIN_AUTO, SUB_LOITER)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
LAND = (MAIN_AUTO, SUB_LAND)
RTL = (MAIN_AUTO, SUB_RTL)
POSCTL = (MAIN_POSCTL, 0)
ALTCTL = (MAIN_ALTCTL, 0)

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6
FORCE_DISARM_MAGIC = 21196.0

# COM_OBL_RC_ACT values (PX4 numbering) that the simulator implements.
OBL_LAND, OBL_HOLD, OBL_DISARM = 4, 5, 7
# SET_ATTITUDE_TARGET type_mask bits.
TM_ROLL_RATE, TM_PITCH_RATE, TM_YAW_RATE = 1, 2, 4
TM_THRUST_BODY, TM_THROTTLE, TM_ATTITUDE = 32, 64, 128

QUAT_NORM_TOL = 1e-3  # |norm(q) - 1| beyond this rejects the setpoint
STREAM_MAX_GAP_S = 0.5  # "> 2 Hz": consecutive setpoints no further apart than this

PARAM_REAL32, PARAM_INT32 = 9, 6


def custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def decode_custom_mode(value: int) -> tuple[int, int]:
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


def mode_name(main: int, sub: int) -> str:
    return MODE_NAMES.get((main, sub), f"MODE({main},{sub})")


@dataclass(frozen=True)
class ParamSpec:
    default: float
    kind: int  # PARAM_REAL32 or PARAM_INT32
    lo: float
    hi: float
    allowed: tuple[int, ...] = ()


def param_specs(vehicle: VehicleParams) -> dict[str, ParamSpec]:
    """The parameter set (PX4 names where PX4 has one; SIM_* are the simulator's own)."""
    hover = vehicle.hover_thrust_n / vehicle.thrust_max_n
    return {
        "COM_OF_LOSS_T": ParamSpec(1.0, PARAM_REAL32, 0.0, 60.0),
        "COM_OBL_RC_ACT": ParamSpec(OBL_LAND, PARAM_INT32, 0, 7, (OBL_LAND, OBL_HOLD, OBL_DISARM)),
        "COM_DISARM_LAND": ParamSpec(2.0, PARAM_REAL32, -1.0, 20.0),
        "COM_DISARM_PRFLT": ParamSpec(10.0, PARAM_REAL32, -1.0, 60.0),
        "MIS_TAKEOFF_ALT": ParamSpec(1.0, PARAM_REAL32, 0.1, 20.0),
        "MPC_THR_HOVER": ParamSpec(round(hover, 4), PARAM_REAL32, 0.05, 0.95),
        "MPC_TKO_SPEED": ParamSpec(1.0, PARAM_REAL32, 0.1, 5.0),
        "MPC_LAND_SPEED": ParamSpec(0.5, PARAM_REAL32, 0.1, 0.95),
        "MPC_XY_VEL_MAX": ParamSpec(2.0, PARAM_REAL32, 0.1, 10.0),
        "MPC_TILTMAX_AIR": ParamSpec(35.0, PARAM_REAL32, 5.0, 70.0),
        "MC_ROLL_P": ParamSpec(18.0, PARAM_REAL32, 0.0, 40.0),
        "MC_PITCH_P": ParamSpec(18.0, PARAM_REAL32, 0.0, 40.0),
        "MC_YAW_P": ParamSpec(8.0, PARAM_REAL32, 0.0, 20.0),
        "MC_YAW_WEIGHT": ParamSpec(0.4, PARAM_REAL32, 0.0, 1.0),
        # Rate loop as closed-loop bandwidths (1/s); torque = J * (K (w_sp - w) + I int) + w x Jw.
        "SIM_RATE_K_RP": ParamSpec(60.0, PARAM_REAL32, 0.0, 200.0),
        "SIM_RATE_K_Y": ParamSpec(20.0, PARAM_REAL32, 0.0, 200.0),
        "SIM_RATE_I": ParamSpec(300.0, PARAM_REAL32, 0.0, 2000.0),
        "SIM_OF_STREAM_T": ParamSpec(1.0, PARAM_REAL32, 0.0, 10.0),
        # 0: PX4-style attitude loop; 1: the paper's attitude UDE onboard.
        "SIM_ATT_CTRL": ParamSpec(0, PARAM_INT32, 0, 1, (0, 1)),
    }


def param_to_wire(kind: int, value: float) -> float:
    """PX4 encodes integer parameters bytewise: the int32 bits carried in the float field."""
    if kind == PARAM_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def param_from_wire(kind: int, value: float) -> float:
    if kind == PARAM_INT32:
        if not math.isfinite(value):
            return value
        as_int = struct.unpack("<i", struct.pack("<f", value))[0]
        # Clients that send the plain float (e.g. 5.0) instead of the bits: accept that too.
        if value == int(value) and abs(value) < 1000 and not (-1000 < as_int < 1000):
            return float(int(value))
        return float(as_int)
    return float(value)


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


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
        self.rate_sp: Vec3 = ZERO3
        self._prev_ff: Vec3 | None = None

    def reset(self) -> None:
        self.integral = ZERO3
        self.rate_sp = ZERO3
        self._prev_ff = None

    def configure(self, p: dict[str, float]) -> None:
        self.yaw_w = _clamp(p["MC_YAW_WEIGHT"], 0.0, 1.0)
        self.k_att = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
        self.k_rate = (p["SIM_RATE_K_RP"], p["SIM_RATE_K_RP"], p["SIM_RATE_K_Y"])
        self.k_i = p["SIM_RATE_I"]

    def attitude_to_rates(self, q: Quat, qd: Quat) -> Vec3:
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
            w = _clamp(q_mix[0], -1.0, 1.0)
            z = _clamp(q_mix[3], -1.0, 1.0)
            yw = self.yaw_w
            full = qm.multiply(qd_red, (math.cos(yw * math.acos(w)), 0.0, 0.0,
                                        math.sin(yw * math.asin(z))))
        qe = qm.multiply(qm.conjugate(q), full)
        s = 2.0 if qe[0] >= 0.0 else -2.0
        ky = self.k_att[2] / self.yaw_w if self.yaw_w > 1e-4 else self.k_att[2]
        return (s * qe[1] * self.k_att[0], s * qe[2] * self.k_att[1], s * qe[3] * ky)

    def rates_to_torque(self, dt_s: float, omega: Vec3, rate_sp: Vec3, integrate: bool,
                        rate_ff: Vec3 = ZERO3) -> Vec3:
        """Rate PI with feed-forward: the angular acceleration of the feed-forward rates
        (finite difference between ticks, as the setpoint arrives at the control rate) is
        applied through J, and the gyroscopic term w x Jw is compensated."""
        prev = self._prev_ff
        self._prev_ff = rate_ff
        if prev is None or dt_s <= 0.0:
            dff = ZERO3
        else:
            lim = 200.0
            dff = tuple(_clamp((rate_ff[i] - prev[i]) / dt_s, -lim, lim) for i in range(3))
        rate_sp = tuple(_clamp(rate_sp[i], -self.rate_max[i], self.rate_max[i])
                        for i in range(3))
        self.rate_sp = rate_sp  # type: ignore[assignment]
        j = self.j
        e = (rate_sp[0] - omega[0], rate_sp[1] - omega[1], rate_sp[2] - omega[2])
        jw = (j[0] * omega[0], j[1] * omega[1], j[2] * omega[2])
        gyro = cross(omega, jw)
        ii = list(self.integral)
        out = []
        for i in range(3):
            t = j[i] * (self.k_rate[i] * e[i] + ii[i] + dff[i]) + gyro[i]
            tc = _clamp(t, -self.torque_max[i], self.torque_max[i])
            out.append(tc)
            # Integrate only while unsaturated in the error's direction, and less at large
            # errors (PX4's i_factor), so a big slew does not wind the integral up.
            if integrate and (tc == t or (t > tc) != (e[i] > 0.0)):
                f = max(0.0, 1.0 - (e[i] / 1.0) ** 2)
                lim = 2.0 * self.k_rate[i]
                ii[i] = _clamp(ii[i] + f * self.k_i * e[i] * dt_s, -lim, lim)
        self.integral = (ii[0], ii[1], ii[2])
        return (out[0], out[1], out[2])


class PositionControl:
    """PD/PI cascade for the autopilot's own modes: position P -> velocity PI -> acceleration
    -> thrust vector -> attitude and collective thrust (PX4 mc_pos_control in miniature)."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.m = vehicle.mass_kg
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
        vsp[2] = _clamp(vsp[2], -vz_up, vz_down)
        e = (vsp[0] - vel[0], vsp[1] - vel[1], vsp[2] - vel[2])
        ii = self.integral
        if integrate:
            ii = tuple(_clamp(ii[i] + self.k_vel_i[i] * e[i] * dt_s, -3.0, 3.0)
                       for i in range(3))  # type: ignore[assignment]
            self.integral = ii
        acc = [self.k_vel[i] * e[i] + ii[i] for i in range(3)]
        # Hover thrust from MPC_THR_HOVER, as PX4 scales its acceleration command.
        hover_n = self.hover_norm * self.thrust_max
        az = _clamp(acc[2], -0.8 * self.g, 0.8 * self.g)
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


@dataclass
class SetpointResult:
    accepted: bool
    reason: str = ""


@dataclass
class Events:
    """STATUSTEXT-worthy events produced since the last drain: (severity, text)."""

    items: list[tuple[int, str]] = field(default_factory=list)

    def add(self, severity: int, text: str) -> None:
        self.items.append((severity, text))

    def drain(self) -> list[tuple[int, str]]:
        out, self.items = self.items, []
        return out


@dataclass(frozen=True)
class Output:
    thrust_n: float
    torque_frd_nm: Vec3
    direct: bool  # True: thrust/torque came straight from an actuator setpoint


class Autopilot:
    """The flight-stack state machine plus controllers. Times are vehicle seconds."""

    def __init__(self, vehicle: VehicleParams | None = None,
                 params: dict[str, float] | None = None) -> None:
        self.vehicle = vehicle or VehicleParams()
        self.specs = param_specs(self.vehicle)
        self.params: dict[str, float] = {k: float(s.default) for k, s in self.specs.items()}
        self.events = Events()
        self.att = AttitudeControl(self.vehicle)
        self.pos = PositionControl(self.vehicle)
        self._ude = None
        self._ude_prev_rates: Vec3 | None = None
        for k, v in (params or {}).items():
            if not self.set_param(k, float(v)):
                raise ValueError(f"parameter {k}: expected a known name and an allowed value, "
                                 f"found {v!r}")
        self.armed = False
        self.intended: tuple[int, int] = LOITER  # the mode the user selected
        self.nav: tuple[int, int] = LOITER  # the mode actually flying (failsafe may differ)
        self.failsafe = False
        self.landed = True
        self.has_flown = False
        self._landed_since: float = 0.0
        self._armed_at: float = 0.0
        self.t_s = 0.0
        # Offboard signal.
        self.last_sp_t: float | None = None
        self.stream_start_t: float | None = None
        self.sp_kind = ""  # "attitude", "rates", "actuator"
        self.sp_q: Quat = IDENTITY
        self.sp_rates: Vec3 = ZERO3
        self.sp_thrust_norm = 0.0
        self.sp_controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.sp_type_mask = 0
        # Autopilot-mode targets.
        self.hold_pos: Vec3 = ZERO3
        self.hold_yaw = 0.0
        self.takeoff_z = -1.0
        self.home: Vec3 = ZERO3
        # Last tracked attitude target (for ATTITUDE_TARGET).
        self.target_q: Quat = IDENTITY
        self.target_rates: Vec3 = ZERO3
        self.target_thrust_norm = 0.0
        self._last_meas = None
        self._held = False
        self.setpoints_accepted = 0
        self.setpoints_rejected = 0

    # ---- parameters -------------------------------------------------------------------
    def set_param(self, name: str, value: float) -> bool:
        spec = self.specs.get(name)
        if spec is None or not math.isfinite(value) or not spec.lo <= value <= spec.hi:
            return False
        if spec.kind == PARAM_INT32:
            if value != int(value) or (spec.allowed and int(value) not in spec.allowed):
                return False
        if name == "SIM_ATT_CTRL" and int(value) == 1 and not self._load_ude():
            return False
        self.params[name] = float(value)
        self.att.configure(self.params)
        self.pos.hover_norm = self.params["MPC_THR_HOVER"]
        self.pos.tilt_max = math.radians(self.params["MPC_TILTMAX_AIR"])
        self.pos.vxy_max = self.params["MPC_XY_VEL_MAX"]
        return True

    def _load_ude(self) -> bool:
        """The onboard UDE uses the control core's defaults (the paper's Table I gains)."""
        self._ude = AttitudeUde(AttitudeUdeParams(), self.vehicle)
        self._ude_prev_rates = None
        return True

    # ---- state ---------------------------------------------------------------------------
    @property
    def main_mode(self) -> int:
        return self.nav[0]

    @property
    def sub_mode(self) -> int:
        return self.nav[1]

    @property
    def custom_mode(self) -> int:
        return custom_mode(*self.nav)

    @property
    def mode_name(self) -> str:
        return mode_name(*self.nav)

    @property
    def landed_state(self) -> int:
        if self.landed:
            return LANDED_ON_GROUND
        if self.nav == TAKEOFF:
            return LANDED_TAKEOFF
        if self.nav == LAND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    def offboard_signal(self, t_s: float) -> bool:
        # 1 ns of slack: vehicle times are multiples of the period, their float differences
        # are not exact, and the loss must not depend on rounding.
        return (self.last_sp_t is not None
                and t_s - self.last_sp_t <= self.params["COM_OF_LOSS_T"] + 1e-9)

    def offboard_stream_ok(self, t_s: float) -> bool:
        if not self.offboard_signal(t_s) or self.stream_start_t is None:
            return False
        if self.last_sp_t is not None and t_s - self.last_sp_t > STREAM_MAX_GAP_S:
            return False
        return t_s - self.stream_start_t >= self.params["SIM_OF_STREAM_T"]

    # ---- setpoints -----------------------------------------------------------------------
    def _note_setpoint(self, t_s: float) -> None:
        if self.last_sp_t is None or t_s - self.last_sp_t > STREAM_MAX_GAP_S:
            self.stream_start_t = t_s
        self.last_sp_t = t_s
        self.setpoints_accepted += 1

    def _reject(self, reason: str) -> SetpointResult:
        self.setpoints_rejected += 1
        return SetpointResult(False, reason)

    def on_attitude_target(self, t_s: float, type_mask: int, q: tuple, rates: tuple,
                           thrust: float, thrust_body: tuple | None = None) -> SetpointResult:
        use_att = not type_mask & TM_ATTITUDE
        use_rates = not type_mask & TM_ROLL_RATE and not type_mask & TM_PITCH_RATE
        if not use_att and not use_rates:
            return self._reject("no attitude and no rates")
        if use_att:
            if not _finite(q):
                return self._reject("non-finite quaternion")
            n = math.sqrt(sum(c * c for c in q))
            if abs(n - 1.0) > QUAT_NORM_TOL:
                return self._reject(f"quaternion norm {n:.4g}")
        rr = [0.0 if type_mask & bit else float(rates[i])
              for i, bit in enumerate((TM_ROLL_RATE, TM_PITCH_RATE, TM_YAW_RATE))]
        if not _finite(rr):
            return self._reject("non-finite body rate")
        thrust_norm = self.sp_thrust_norm
        if not type_mask & TM_THROTTLE:
            if type_mask & TM_THRUST_BODY:
                tb = tuple(thrust_body or (0.0, 0.0, 0.0))
                if not _finite(tb):
                    return self._reject("non-finite thrust_body")
                if not (-1.0 <= tb[2] <= 0.0 and abs(tb[0]) <= 1.0 and abs(tb[1]) <= 1.0):
                    return self._reject("thrust_body out of range")
                thrust_norm = -tb[2]
            else:
                if not math.isfinite(thrust):
                    return self._reject("non-finite thrust")
                if not 0.0 <= thrust <= 1.0:
                    return self._reject("thrust out of range")
                thrust_norm = thrust
        if use_att:
            self.sp_kind = "attitude"
            self.sp_q = qm.normalize(tuple(float(c) for c in q))  # type: ignore[arg-type]
        else:
            self.sp_kind = "rates"
        self.sp_rates = (rr[0], rr[1], rr[2])
        self.sp_thrust_norm = thrust_norm
        self.sp_type_mask = type_mask
        self._note_setpoint(t_s)
        return SetpointResult(True)

    def on_actuator_target(self, t_s: float, group: int, controls: tuple) -> SetpointResult:
        if group != 0:
            return self._reject(f"actuator group {group}")
        c = tuple(float(x) for x in controls[:4])
        if not _finite(c):
            return self._reject("non-finite actuator control")
        if any(abs(x) > 1.0 for x in c[:3]) or not 0.0 <= c[3] <= 1.0:
            return self._reject("actuator control out of range")
        self.sp_kind = "actuator"
        self.sp_controls = c  # type: ignore[assignment]
        self._note_setpoint(t_s)
        return SetpointResult(True)

    # ---- commands ------------------------------------------------------------------------
    def arm(self, t_s: float, arm: bool, force: bool = False) -> int:
        if arm:
            if self.armed:
                return ACCEPTED
            if self.intended == OFFBOARD and not self.offboard_signal(t_s):
                self.events.add(SEV_CRITICAL, "Arming denied: offboard signal lost")
                return TEMPORARILY_REJECTED
            if self.intended[0] in (MAIN_MANUAL, MAIN_STABILIZED, MAIN_ACRO):
                self.events.add(SEV_CRITICAL, "Arming denied: manual control lost")
                return TEMPORARILY_REJECTED
            self.armed = True
            self.has_flown = False
            self._armed_at = t_s
            self.att.reset()
            self.pos.reset()
            self._enter_nav(self.intended, t_s)
            self.events.add(SEV_INFO, "Armed by external command")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self.events.add(SEV_CRITICAL, "Disarming denied: not landed")
            return DENIED
        self._disarm("external command")
        return ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.failsafe = False
        self.nav = self.intended
        if self.nav in (TAKEOFF, LAND, RTL):
            self.intended = self.nav = LOITER
        self.events.add(SEV_INFO, f"Disarmed by {why}")

    def set_mode(self, t_s: float, main: int, sub: int) -> int:
        target = (main, sub if main == MAIN_AUTO else 0)
        if target not in MODE_NAMES:
            return DENIED
        if target[0] in (MAIN_MANUAL, MAIN_STABILIZED, MAIN_ACRO):
            self.events.add(SEV_CRITICAL, "Switching to mode denied: no manual control")
            return TEMPORARILY_REJECTED
        if target in ((MAIN_AUTO, SUB_MISSION), (MAIN_AUTO, SUB_READY)):
            self.events.add(SEV_CRITICAL, "Switching to mode denied: no valid mission")
            return TEMPORARILY_REJECTED
        in_air = self.armed and not self.landed
        if target == OFFBOARD and in_air and not self.offboard_stream_ok(t_s):
            self.events.add(SEV_CRITICAL, "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        if target == TAKEOFF:
            self.takeoff_z = -self.params["MIS_TAKEOFF_ALT"]
        self.intended = target
        self.failsafe = False
        self._enter_nav(target, t_s)
        return ACCEPTED

    def takeoff(self, t_s: float, rel_alt_m: float | None) -> int:
        alt = rel_alt_m if rel_alt_m is not None and math.isfinite(rel_alt_m) and rel_alt_m > 0.0 \
            else self.params["MIS_TAKEOFF_ALT"]
        self.takeoff_z = self.home[2] - alt
        self.intended = TAKEOFF
        self.failsafe = False
        self._enter_nav(TAKEOFF, t_s)
        return ACCEPTED

    def land(self, t_s: float) -> int:
        self.intended = LAND
        self.failsafe = False
        self._enter_nav(LAND, t_s)
        return ACCEPTED

    def _enter_nav(self, mode: tuple[int, int], t_s: float) -> None:
        if mode != self.nav:
            self.events.add(SEV_INFO, f"Mode: {mode_name(*mode)}")
        prev = self.nav
        self.nav = mode
        m = self._last_meas
        if m is not None and (mode in (LOITER, POSCTL, ALTCTL, LAND, RTL) or prev != mode):
            self.hold_pos = m.pos_ned_m
            self.hold_yaw = yaw_of(m.q_wxyz)
        if mode in (TAKEOFF, LAND) and self.landed:
            self.pos.reset()

    # ---- the control tick ----------------------------------------------------------------
    def start_in_air(self) -> None:
        """A scenario that begins airborne: armed and holding, as if it had taken off."""
        self.armed = True
        self.landed = False
        self.has_flown = True
        self.intended = self.nav = LOITER

    def update(self, t_s: float, dt_s: float, meas: SensorSample, on_ground: bool,
               held: bool = False) -> Output:
        """One control period. `meas` has pos_ned_m, vel_ned_m_s, q_wxyz, omega_frd_rad_s;
        `on_ground` is the land detector's input (ground contact); `held` (in the hand
        before a toss) freezes the controllers' integrators."""
        self.t_s = t_s
        self._held = held
        first = self._last_meas is None
        self._last_meas = meas
        if first:
            self.hold_pos = meas.pos_ned_m
            self.hold_yaw = yaw_of(meas.q_wxyz)
        self._land_detector(t_s, on_ground)
        self._offboard_rules(t_s)
        self._auto_disarm(t_s)
        if not self.armed:
            self.att.reset()
            self.pos.reset()
            self.target_thrust_norm = 0.0
            return Output(0.0, ZERO3, False)
        return self._control(t_s, dt_s, meas)

    def _land_detector(self, t_s: float, on_ground: bool) -> None:
        if on_ground and not self.landed:
            self.landed = True
            self._landed_since = t_s
            self.events.add(SEV_INFO, "Landing detected")
        elif not on_ground and self.landed:
            self.landed = False
            if self.armed:
                self.has_flown = True
                self.events.add(SEV_INFO, "Takeoff detected")

    def _offboard_rules(self, t_s: float) -> None:
        if self.intended != OFFBOARD or not self.armed:
            return
        if not self.failsafe and not self.offboard_signal(t_s):
            self.failsafe = True
            act = int(self.params["COM_OBL_RC_ACT"])
            self.events.add(SEV_CRITICAL, "Failsafe activated: no offboard")
            if act == OBL_DISARM:
                self._disarm("failsafe")
                return
            self._enter_nav(LOITER if act == OBL_HOLD else LAND, t_s)
        elif self.failsafe and self.offboard_signal(t_s):
            self.failsafe = False
            self.events.add(SEV_INFO, "Failsafe cleared: offboard resumed")
            self._enter_nav(OFFBOARD, t_s)

    def _auto_disarm(self, t_s: float) -> None:
        if not self.armed or not self.landed:
            return
        since = max(self._landed_since, self._armed_at)
        if self.has_flown or self.nav == LAND:
            limit = self.params["COM_DISARM_LAND"]
        else:
            limit = self.params["COM_DISARM_PRFLT"]
            if self.nav == TAKEOFF:
                return
        if limit > 0.0 and t_s - since >= limit:
            self._disarm("auto disarm")

    def _control(self, t_s: float, dt_s: float, meas: SensorSample) -> Output:
        q, w = meas.q_wxyz, meas.omega_frd_rad_s
        nav = self.nav
        airborne_ctl = not self.landed and not self._held
        if nav == OFFBOARD:
            if self.sp_kind == "actuator":
                c = self.sp_controls
                tm = self.vehicle.torque_max_nm
                self.target_thrust_norm = c[3]
                return Output(c[3] * self.vehicle.thrust_max_n,
                              (c[0] * tm[0], c[1] * tm[1], c[2] * tm[2]), True)
            thrust_n = self.sp_thrust_norm * self.vehicle.thrust_max_n
            if self.sp_kind == "attitude":
                rate_sp = self.att.attitude_to_rates(q, self.sp_q)
                rate_sp = (rate_sp[0] + self.sp_rates[0], rate_sp[1] + self.sp_rates[1],
                           rate_sp[2] + self.sp_rates[2])
                self.target_q = self.sp_q
            elif self.sp_kind == "rates":
                rate_sp = self.sp_rates
                self.target_q = q
            else:  # armed in OFFBOARD on the ground before any setpoint kind: idle
                return Output(0.0, ZERO3, False)
            self.target_rates = self.sp_rates
            self.target_thrust_norm = self.sp_thrust_norm
            if self._ude is not None and self.params["SIM_ATT_CTRL"] == 1 \
                    and self.sp_kind == "attitude":
                return Output(thrust_n, self._ude_torque(dt_s, q, w), False)
            return Output(thrust_n, self.att.rates_to_torque(dt_s, w, rate_sp, airborne_ctl,
                                                             self.sp_rates), False)

        # Autopilot modes: position control.
        vz_up = self.params["MPC_TKO_SPEED"]
        vz_down = self.params["MPC_LAND_SPEED"]
        hp = self.hold_pos
        if nav == TAKEOFF:
            sp: tuple = (hp[0], hp[1], self.takeoff_z)
            if abs(meas.pos_ned_m[2] - self.takeoff_z) < 0.1:
                self.intended = LOITER
                self._enter_nav(LOITER, t_s)
                self.hold_pos = (hp[0], hp[1], self.takeoff_z)
        elif nav == LAND:
            sp = (hp[0], hp[1], None)
        elif nav == RTL:
            h = self.home
            sp = (h[0], h[1], min(hp[2], h[2] - 1.0))
            if math.hypot(meas.pos_ned_m[0] - h[0], meas.pos_ned_m[1] - h[1]) < 0.2:
                self._enter_nav(LAND, t_s)
                self.hold_pos = (h[0], h[1], meas.pos_ned_m[2])
        else:  # LOITER, POSCTL, ALTCTL: hold where we are
            sp = hp
        if self.landed and nav != TAKEOFF:
            # On the ground in a hold or land mode: motors at idle (no lift).
            self.pos.reset()
            self.att.reset()
            self.target_q = q
            self.target_thrust_norm = 0.0
            return Output(0.0, ZERO3, False)
        q_sp, thrust_n = self.pos.update(dt_s, meas.pos_ned_m, meas.vel_ned_m_s, sp, vz_up,
                                         vz_down, self.hold_yaw, integrate=airborne_ctl)
        self.target_q = q_sp
        self.target_rates = ZERO3
        self.target_thrust_norm = thrust_n / self.vehicle.thrust_max_n
        rate_sp = self.att.attitude_to_rates(q, q_sp)
        return Output(thrust_n, self.att.rates_to_torque(dt_s, w, rate_sp, airborne_ctl), False)

    def _ude_torque(self, dt_s: float, q: Quat, w: Vec3) -> Vec3:
        """The paper's attitude UDE (eqs (15)-(31)) tracking (q_m, omega_m) = the setpoint's
        attitude and feed-forward rates; d(omega_m)/dt from their difference between ticks."""
        ude = self._ude
        if self.landed or self._held:
            ude.reset()  # type: ignore[union-attr]
            self._ude_prev_rates = None
        prev = self._ude_prev_rates
        r = self.sp_rates
        self._ude_prev_rates = r
        if prev is None or dt_s <= 0.0:
            dw: Vec3 = ZERO3
        else:
            dw = ((r[0] - prev[0]) / dt_s, (r[1] - prev[1]) / dt_s, (r[2] - prev[2]) / dt_s)
        tau = ude.update(dt_s, q, w, self.sp_q, r, dw)  # type: ignore[union-attr]
        tm = self.vehicle.torque_max_nm
        return tuple(_clamp(tau[i], -tm[i], tm[i]) for i in range(3))  # type: ignore[return-value]
