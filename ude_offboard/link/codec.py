"""MAVLink messages <-> the control core's types: the one place where units, frames and
normalization change (docs/design.md §1).

Telemetry. Per control tick the vehicle sends HIGHRES_IMU, LOCAL_POSITION_NED and
ATTITUDE_QUATERNION (last), stamped with one vehicle time. TelemetryAssembler keeps the latest
of each and completes a tick on ATTITUDE_QUATERNION: q1..q4 are (w, x, y, z) rotating body FRD
-> NED, the paper's q of eqs (1)-(4), so they pass unchanged, as do the FRD body rates (omega,
eq 3), the NED position and velocity (xi, v, eq 1-2) and the FRD specific force of HIGHRES_IMU.
A real PX4 sends LOCAL_POSITION_NED slower than the attitude: the latest one is used and its age
relative to the attitude timestamp is reported (and flagged past `position_max_age_s`).

Setpoints. `attitude_target` sends the reference model's q_m and omega_m (eq 14) with the
collective thrust F (eq 13) as F / thrust_max_n in 0..1; `actuator_target` sends the attitude
law's torque tau (eq 31) as tau / torque_max_nm per axis in -1..1 and the thrust in 0..1 on
actuator group 0. Both refuse to encode: they return None when the command is marked invalid or
any field is non-finite, so NaN never reaches the wire. Decoders turn setpoints back into SI
Commands (replay, tests); a clipped value decodes to its clipped magnitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ude_offboard.control.params import VehicleParams
from ude_offboard.control.quaternion import from_euler_zyx, qnorm
from ude_offboard.control.types import Command, Measurement
from ude_offboard.link.connection import mavlink
from ude_offboard.link.profiles import VehicleProfile

ATTITUDE_SOURCES = ("ATTITUDE_QUATERNION", "ATTITUDE")

# Sample flags. NO_POSITION, POSITION_STALE, NONFINITE, TIME_RESET, TIME_JUMP and NONUNIT
# make a sample unusable for control.
NO_POSITION = "no_position"          # no LOCAL_POSITION_NED yet
POSITION_STALE = "position_stale"    # the latest one is older than position_max_age_s
NONFINITE = "nonfinite"              # a received field is NaN/inf
TIME_RESET = "time_reset"            # the vehicle clock went backwards (reboot)
NO_IMU = "no_imu"                    # no HIGHRES_IMU yet (accel is the 1 g default)
IMU_STALE = "imu_stale"              # the latest one is older than imu_max_age_s
REPEAT = "repeat"                    # same attitude timestamp as the previous tick (dt_s = 0)
NONUNIT = "nonunit"                  # the attitude quaternion's norm is off by more than 0.1
TIME_JUMP = "time_jump"              # the vehicle clock leapt forward by more than MAX_GAP_S
UNUSABLE_FLAGS = frozenset({NO_POSITION, POSITION_STALE, NONFINITE, TIME_RESET, TIME_JUMP,
                            NONUNIT})
MAX_GAP_S = 1.0  # a longer gap between ticks is a dropout or a bad stamp: no control step on it
NONUNIT_TOLERANCE = 0.1  # estimators send unit quaternions; far off means a corrupt source

_UNIX_USEC = 10**15  # a HIGHRES_IMU time_usec past this is UNIX time, not time since boot


@dataclass(frozen=True, slots=True)
class TelemetrySample:
    """One completed telemetry tick. Times are the vehicle's (never the companion's clock)."""

    seq: int                         # tick counter of the assembler, from 0
    t_s: float                       # attitude time_boot_ms / 1000
    dt_s: float                      # since the previous tick (0.0 on the first and on a reset)
    time_boot_ms: int                # of the attitude message that completed the tick
    position_time_boot_ms: int | None
    imu_time_usec: int | None
    meas: Measurement
    position_age_s: float            # attitude time - position time (inf if none)
    imu_age_s: float                 # attitude time - IMU time (inf if none)
    flags: frozenset[str]

    @property
    def usable(self) -> bool:
        return not (self.flags & UNUSABLE_FLAGS)

    @property
    def new_tick(self) -> bool:
        """Usable and later than the previous tick: worth one control step (dt_s > 0)."""
        return self.usable and REPEAT not in self.flags


def _finite(*values: float) -> bool:
    return all(map(math.isfinite, values))


class TelemetryAssembler:
    """feed(msg) -> TelemetrySample when an attitude message completes a tick, else None.

    Feed it only the vehicle's messages (the session filters by system/component id).
    """

    def __init__(self, *, attitude_source: str = "ATTITUDE_QUATERNION",
                 position_max_age_s: float = 0.1, imu_max_age_s: float = 0.1) -> None:
        if attitude_source not in ATTITUDE_SOURCES:
            raise ValueError(f"attitude_source: expected one of {ATTITUDE_SOURCES}, "
                             f"found {attitude_source!r}")
        self.attitude_source = attitude_source
        self.position_max_age_s = float(position_max_age_s)
        self.imu_max_age_s = float(imu_max_age_s)
        # Each telemetry part's handler by message name: one look-up per message received.
        self._parts = {"LOCAL_POSITION_NED": self._position, "HIGHRES_IMU": self._imu,
                       attitude_source: self._attitude}
        self.reset()

    def reset(self) -> None:
        self._seq = 0
        self._last_ms: int | None = None
        self._pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._pos_ms: int | None = None
        self._accel: tuple[float, float, float] = (0.0, 0.0, -9.81)
        self._imu_us: int | None = None
        self._imu_fresh = False  # an IMU message arrived since the previous tick
        self._jump_ms: int | None = None  # a forward leap not yet confirmed by the next tick
        self.rejected = 0  # position/IMU parts with non-finite or far-future fields, dropped

    def feed(self, msg: Any) -> TelemetrySample | None:
        part = self._parts.get(msg.get_type())
        return None if part is None else part(msg)

    # A part that cannot be right (non-finite, or stamped far ahead of the attitude clock)
    # is dropped rather than let it spoil the next tick: the last good part stays and ages,
    # so a lasting fault still shows as a stale part.
    def _position(self, msg: Any) -> None:
        ms = int(msg.time_boot_ms)
        if not _finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz) or self._ahead(ms):
            self.rejected += 1
            return
        self._pos = (msg.x, msg.y, msg.z)
        self._vel = (msg.vx, msg.vy, msg.vz)
        self._pos_ms = ms

    def _imu(self, msg: Any) -> None:
        if not _finite(msg.xacc, msg.yacc, msg.zacc):
            self.rejected += 1
            return
        self._accel = (msg.xacc, msg.yacc, msg.zacc)
        self._imu_us = int(msg.time_usec)
        self._imu_fresh = True

    def _attitude(self, msg: Any) -> TelemetrySample:
        if self.attitude_source == "ATTITUDE_QUATERNION":
            q = (msg.q1, msg.q2, msg.q3, msg.q4)
        else:
            q = from_euler_zyx(msg.roll, msg.pitch, msg.yaw) \
                if _finite(msg.roll, msg.pitch, msg.yaw) else (math.nan,) * 4
        omega = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        return self._complete(int(msg.time_boot_ms), q, omega)

    def _ahead(self, ms: int) -> bool:
        return self._last_ms is not None and ms > self._last_ms + MAX_GAP_S * 1000

    def _complete(self, ms: int, q: tuple[float, float, float, float],
                  omega: tuple[float, float, float]) -> TelemetrySample:
        flags: set[str] = set()
        last = self._last_ms
        if last is None or ms < last:
            dt_s = 0.0
            if last is not None:
                flags.add(TIME_RESET)
        else:
            dt_s = (ms - last) * 1e-3
            if ms == last:
                flags.add(REPEAT)
            elif dt_s > MAX_GAP_S:
                flags.add(TIME_JUMP)
        if TIME_JUMP in flags and not (
                self._jump_ms is not None and 0 <= ms - self._jump_ms <= MAX_GAP_S * 1000):
            # Believe a leap only once the next tick continues from it (a real dropout);
            # a single stray stamp then leaves the clock where it was.
            self._jump_ms = ms
        else:
            self._jump_ms = None
            self._last_ms = ms

        if self._pos_ms is None:
            pos_age = math.inf
            flags.add(NO_POSITION)
        else:
            pos_age = (ms - self._pos_ms) * 1e-3
            if pos_age > self.position_max_age_s:
                flags.add(POSITION_STALE)

        if self._imu_us is None:
            imu_age = math.inf
            flags.add(NO_IMU)
        elif self._imu_us >= _UNIX_USEC:  # not on the boot clock: judge by arrival
            imu_age = 0.0 if self._imu_fresh else math.inf
        else:
            imu_age = ms * 1e-3 - self._imu_us * 1e-6
        if imu_age > self.imu_max_age_s and NO_IMU not in flags:
            flags.add(IMU_STALE)
        self._imu_fresh = False

        meas = Measurement(self._pos, self._vel, q, omega, self._accel)
        if not meas.is_finite():
            flags.add(NONFINITE)
        elif abs(qnorm(q) - 1.0) > NONUNIT_TOLERANCE:
            flags.add(NONUNIT)
        sample = TelemetrySample(
            seq=self._seq, t_s=ms * 1e-3, dt_s=dt_s, time_boot_ms=ms,
            position_time_boot_ms=self._pos_ms, imu_time_usec=self._imu_us, meas=meas,
            position_age_s=pos_age, imu_age_s=imu_age, flags=frozenset(flags))
        self._seq += 1
        return sample


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def normalized_thrust(thrust_n: float, vehicle: VehicleParams, profile: VehicleProfile) -> float:
    """F / thrust_max_n, clipped to the profile's wire range (0..1)."""
    lo, hi = profile.thrust_range
    return _clip(thrust_n / vehicle.thrust_max_n, lo, hi)


def normalized_torque(torque_frd_nm: tuple[float, float, float],
                      vehicle: VehicleParams) -> tuple[float, float, float]:
    """tau / torque_max_nm per axis, clipped to -1..1."""
    tmax = vehicle.torque_max_nm
    return (_clip(torque_frd_nm[0] / tmax[0], -1.0, 1.0),
            _clip(torque_frd_nm[1] / tmax[1], -1.0, 1.0),
            _clip(torque_frd_nm[2] / tmax[2], -1.0, 1.0))


def attitude_target(cmd: Command, vehicle: VehicleParams, profile: VehicleProfile,
                    time_boot_ms: int, *, target_system: int = 1,
                    target_component: int = 1) -> Any | None:
    """SET_ATTITUDE_TARGET: q = q_m (unit), body rates = omega_m, thrust = F / thrust_max_n.

    None (nothing to send) if `cmd.valid` is False or any field is non-finite.
    """
    q = cmd.q_m_wxyz
    w = cmd.omega_m_frd_rad_s
    if not (cmd.valid and _finite(cmd.thrust_n, *q, *w)):
        return None
    n = qnorm(q)
    if n < 1e-6:
        return None
    return mavlink.MAVLink_set_attitude_target_message(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component,
        profile.attitude_type_mask, [q[0] / n, q[1] / n, q[2] / n, q[3] / n],
        w[0], w[1], w[2], normalized_thrust(cmd.thrust_n, vehicle, profile))


def actuator_target(cmd: Command, vehicle: VehicleParams, profile: VehicleProfile,
                    time_usec: int, *, target_system: int = 1,
                    target_component: int = 1) -> Any | None:
    """SET_ACTUATOR_CONTROL_TARGET group 0: [tau_x, tau_y, tau_z] / torque_max_nm, F / thrust_max_n.

    None (nothing to send) if `cmd.valid` is False or any field is non-finite.
    """
    tau = cmd.torque_frd_nm
    if not (cmd.valid and _finite(cmd.thrust_n, *tau)):
        return None
    u = normalized_torque(tau, vehicle)
    controls = [u[0], u[1], u[2], normalized_thrust(cmd.thrust_n, vehicle, profile),
                0.0, 0.0, 0.0, 0.0]
    return mavlink.MAVLink_set_actuator_control_target_message(
        int(time_usec), 0, target_system, target_component, controls)


def decode_attitude_target(msg: Any, vehicle: VehicleParams) -> Command:
    """SET_ATTITUDE_TARGET -> Command(thrust_n, q_m_wxyz, omega_m_frd_rad_s), SI units."""
    return Command(
        thrust_n=msg.thrust * vehicle.thrust_max_n,
        q_m_wxyz=tuple(msg.q),
        omega_m_frd_rad_s=(msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
        valid=True)


def decode_actuator_target(msg: Any, vehicle: VehicleParams) -> Command:
    """SET_ACTUATOR_CONTROL_TARGET (group 0) -> Command(thrust_n, torque_frd_nm), SI units."""
    c = msg.controls
    tmax = vehicle.torque_max_nm
    return Command(
        thrust_n=c[3] * vehicle.thrust_max_n,
        torque_frd_nm=(c[0] * tmax[0], c[1] * tmax[1], c[2] * tmax[2]),
        valid=True)


def decode_setpoint(msg: Any, vehicle: VehicleParams) -> Command | None:
    """Either setpoint message -> Command; None for any other message."""
    kind = msg.get_type()
    if kind == "SET_ATTITUDE_TARGET":
        return decode_attitude_target(msg, vehicle)
    if kind == "SET_ACTUATOR_CONTROL_TARGET" and msg.group_mlx == 0:
        return decode_actuator_target(msg, vehicle)
    return None
