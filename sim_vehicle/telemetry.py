"""What the vehicle tells its peers: every outgoing message, built with pymavlink's generated
classes from the autopilot's and the plant's state, and the stream rates that decide which
of them a tick sends.

Rates follow PX4 (docs/px4-compat.md): HEARTBEAT 1 Hz, SYS_STATUS 2 Hz, ... and the
per-tick trio HIGHRES_IMU, LOCAL_POSITION_NED, ATTITUDE_QUATERNION (last, the message a
lockstep companion answers), all stamped with the same vehicle time. SET_MESSAGE_INTERVAL
changes a rate, 0 restores the profile's default and -1 turns a stream off. Two profiles:
"sim" sends the trio every tick; "px4" starts at the rates PX4 v1.16 SITL used on its
offboard link before any SET_MESSAGE_INTERVAL (measured), so a companion must ask for more.
"ardupilot" is "sim" without EXTENDED_SYS_STATE, which ArduCopter never sent (measured;
docs/px4-compat.md §14). No stream goes out faster than SIM_TLM_MAX_HZ (the flight stack's
achievable rate: PX4 SITL's onboard link delivered about 125 Hz when asked for 200;
docs/px4-compat.md §4). No message carries wall-clock time.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.autopilot import Autopilot
from sim_vehicle.onboard_control import yaw_of
from sim_vehicle.plant import Plant
from ude_offboard.control import quaternion as qm

Message = mavlink2.MAVLink_message

# PX4 SITL's default home (Zurich), the fixed origin of GLOBAL_POSITION_INT.
ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M = 47.397742, 8.545594, 488.0
EARTH_RADIUS_M = 6371000.0
MAG_NED_GAUSS = (0.21, 0.015, 0.43)  # the earth's field at the origin
VEHICLE_UID = 0x4D414D424F53494D  # "MAMBOSIM"
# SYS_STATUS: these subsystems are present, enabled and healthy.
SENSORS = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
           | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
           | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink2.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink2.MAV_SYS_STATUS_GEOFENCE
           | mavlink2.MAV_SYS_STATUS_AHRS | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
           | mavlink2.MAV_SYS_STATUS_PREARM_CHECK)

HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
HIGHRES_IMU = mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU
LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ATTITUDE_QUATERNION = mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
TICK_MESSAGES = (HIGHRES_IMU, LOCAL_POSITION_NED, ATTITUDE_QUATERNION)  # in this order

# message id -> default interval in microseconds (0: off unless requested). None: per tick.
# Within a tick, streams go out in this order, then the tick messages.
DEFAULT_INTERVALS_US: dict[int, int | None] = {
    HEARTBEAT: 1_000_000,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 500_000,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: 1_000_000,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: 100_000,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 100_000,
    mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 20_000,
    mavlink2.MAVLINK_MSG_ID_VFR_HUD: 250_000,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: 20_000,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: 2_000_000,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 200_000,
    # The simulator's truth, as PX4 SITL's HIL_STATE_QUATERNION stream (its *_groundtruth
    # topics): off unless asked, for logs that compare the estimate with the truth.
    mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 0,
    HIGHRES_IMU: None,
    LOCAL_POSITION_NED: None,
    ATTITUDE_QUATERNION: None,
}
PX4_ONBOARD_INTERVALS_US: dict[int, int | None] = {
    **DEFAULT_INTERVALS_US, ATTITUDE_QUATERNION: 20_000, HIGHRES_IMU: 20_000,
    LOCAL_POSITION_NED: 33_333}
EXTENDED_SYS_STATE = mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
ARDUPILOT_INTERVALS_US: dict[int, int | None] = {
    k: v for k, v in DEFAULT_INTERVALS_US.items() if k != EXTENDED_SYS_STATE}
TELEMETRY_PROFILES = {"sim": DEFAULT_INTERVALS_US, "px4": PX4_ONBOARD_INTERVALS_US,
                      "ardupilot": ARDUPILOT_INTERVALS_US}
NEVER_US = 1 << 62  # the next due time of no stream


class Streams:
    """The interval of every stream and when each is next due, in vehicle microseconds.
    An interval is None for "every tick" (tick messages only), -1 or 0 for off. `max_hz`
    (> 0) caps every stream's rate: an interval is at least 1e6 / max_hz."""

    def __init__(self, defaults: dict[int, int | None], period_us: int,
                 max_hz: float = 0.0) -> None:
        self._defaults = defaults
        self._period_us = period_us
        self._asked: dict[int, int | None] = dict(defaults)  # before the cap
        self._intervals: dict[int, int | None] = dict(defaults)
        self._next_due: dict[int, int] = dict.fromkeys(defaults, 0)
        self._min_us = 0
        self.set_max_hz(max_hz)

    def set_max_hz(self, max_hz: float) -> None:
        """The most any stream is sent at (0: no cap beyond one per control tick)."""
        self._min_us = round(1e6 / max_hz) if max_hz > 0.0 else 0
        for mid, iv in self._asked.items():
            self._intervals[mid] = self._capped(iv)
        self._changed()

    def _capped(self, iv: int | None) -> int | None:
        if self._min_us <= self._period_us:
            return iv
        if iv is None:  # every tick is faster than the cap: the cap's interval instead
            return self._min_us
        return max(iv, self._min_us) if iv > 0 else iv

    def known(self, mid: int) -> bool:
        return mid in self._intervals

    def due(self, t_us: int) -> tuple[int, ...]:
        """The messages tick `t_us` sends, in order: the due streams, then the tick messages;
        each stream's next due time advances by its interval."""
        if t_us < self._next_stream_us:  # most ticks: only the per-tick messages
            return self._every_tick
        out: list[int] = []
        tick_ids: list[int] = []
        next_due = self._next_due
        earliest = NEVER_US
        for mid, iv in self._intervals.items():
            if iv is None:
                tick_ids.append(mid)
                continue
            if iv <= 0:
                continue
            at = next_due[mid]
            if t_us >= at:
                nxt = at + iv
                at = next_due[mid] = nxt if nxt > t_us else t_us + iv
                (tick_ids if mid in TICK_MESSAGES else out).append(mid)
            if at < earliest:
                earliest = at
        out.extend(mid for mid in TICK_MESSAGES if mid in tick_ids)
        self._next_stream_us = earliest  # what `_changed` would note: only due times moved
        return tuple(out)

    def _changed(self) -> None:
        """Note the earliest time a stream is due and what every tick sends."""
        self._every_tick = tuple(m for m in TICK_MESSAGES if self._intervals[m] is None)
        self._next_stream_us = min((self._next_due[m] for m, iv in self._intervals.items()
                                    if iv is not None and iv > 0), default=NEVER_US)

    def set_interval(self, mid: int, interval_us: float, t_us: int) -> None:
        """SET_MESSAGE_INTERVAL for a known `mid`: 0 = the default, < 0 = off; an interval
        of a control period or less is every tick (tick messages) or every period."""
        if interval_us == 0:
            iv = self._defaults[mid]
        elif interval_us < 0:
            iv = -1
        else:
            iv = int(interval_us)
            if iv <= self._period_us:
                iv = None if mid in TICK_MESSAGES else self._period_us
        self._asked[mid] = iv
        iv = self._intervals[mid] = self._capped(iv)
        if iv is not None and iv > 0:
            self._next_due[mid] = t_us
        self._changed()

    def interval_message(self, mid: int) -> Message:
        """MESSAGE_INTERVAL for `mid` (-1: off)."""
        iv = self._intervals.get(mid, -1)
        wire = self._period_us if iv is None else (iv if iv > 0 else -1)
        return mavlink2.MAVLink_message_interval_message(mid, wire)


def statustext(severity: int, text: str) -> Message:
    return mavlink2.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0)


def _ms(t_us: int) -> int:
    return (t_us // 1000) & 0xFFFFFFFF


def _latlon(x: float, y: float) -> tuple[int, int]:
    lat = ORIGIN_LAT_DEG + math.degrees(x / EARTH_RADIUS_M)
    lon = ORIGIN_LON_DEG + math.degrees(
        y / (EARTH_RADIUS_M * math.cos(math.radians(ORIGIN_LAT_DEG))))
    return round(lat * 1e7), round(lon * 1e7)


class Telemetry:
    """Builds each message the vehicle sends about itself at vehicle time `t_us`.

    The per-tick messages and the 50 Hz streams (ATTITUDE_TARGET, SERVO_OUTPUT_RAW) are
    pymavlink message objects of this Telemetry's own, refilled by every call: what a call
    returns is good until the next call for the same message (the endpoint packs it at
    once), so a tick does not build its messages anew."""

    def __init__(self, autopilot: Autopilot, plant: Plant) -> None:
        """AUTOPILOT_VERSION reports the autopilot's flight stack (flight_stack.py)."""
        self._ap = autopilot
        self._plant = plant
        self._imu = mavlink2.MAVLink_highres_imu_message(
            0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 25.0, 0x1FFF, 0)
        self._lpos = mavlink2.MAVLink_local_position_ned_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._attq = mavlink2.MAVLink_attitude_quaternion_message(
            0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0))
        self._att_target = mavlink2.MAVLink_attitude_target_message(
            0, 0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0)
        self._servo = mavlink2.MAVLink_servo_output_raw_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        self._builders: dict[int, Callable[[int], Message]] = {
            HEARTBEAT: self.heartbeat,
            mavlink2.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            ATTITUDE_QUATERNION: self.attitude_quaternion,
            LOCAL_POSITION_NED: self.local_position,
            mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position,
            mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            mavlink2.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: self.attitude_target,
            HIGHRES_IMU: self.highres_imu,
            mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            mavlink2.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: self.hil_state_quaternion,
        }
        if autopilot.stack.ardupilot:  # never sent by ArduCopter, not even on request
            del self._builders[EXTENDED_SYS_STATE]

    def message(self, mid: int, t_us: int) -> Message | None:
        """Message `mid` now, or None for one the vehicle does not send."""
        build = self._builders.get(mid)
        return None if build is None else build(t_us)

    def heartbeat(self, t_us: int) -> Message:
        a = self._ap
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | a.mode_flags
        if a.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink2.MAV_STATE_ACTIVE if a.armed else mavlink2.MAV_STATE_STANDBY
        if a.failsafe:
            status = mavlink2.MAV_STATE_CRITICAL
        return mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, a.stack.mav_autopilot, base, a.custom_mode,
            status, 3)

    def sys_status(self, t_us: int) -> Message:
        return mavlink2.MAVLink_sys_status_message(
            SENSORS, SENSORS, SENSORS, 100, 4000, -1, 100, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def gps_raw_int(self, t_us: int) -> Message:
        s = self._plant.sensors()
        lat, lon = _latlon(s.pos_ned_m[0], s.pos_ned_m[1])
        vel = math.hypot(s.vel_ned_m_s[0], s.vel_ned_m_s[1])
        cog = math.degrees(math.atan2(s.vel_ned_m_s[1], s.vel_ned_m_s[0])) % 360.0
        return mavlink2.MAVLink_gps_raw_int_message(
            t_us, 3, lat, lon, round((ORIGIN_ALT_M - s.pos_ned_m[2]) * 1000), 50, 80,
            min(round(vel * 100), 65534), min(round(cog * 100), 35999), 12)

    def attitude(self, t_us: int) -> Message:
        s = self._plant.sensors()
        r, p, y = qm.to_euler_zyx(s.q_wxyz)
        w = s.omega_frd_rad_s
        return mavlink2.MAVLink_attitude_message(_ms(t_us), r, p, y, w[0], w[1], w[2])

    def attitude_quaternion(self, t_us: int) -> Message:
        s = self._plant.sensors()
        m = self._attq
        m.time_boot_ms = _ms(t_us)
        m.q1, m.q2, m.q3, m.q4 = s.q_wxyz
        m.rollspeed, m.pitchspeed, m.yawspeed = s.omega_frd_rad_s
        return m

    def local_position(self, t_us: int) -> Message:
        s = self._plant.sensors()
        m = self._lpos
        m.time_boot_ms = _ms(t_us)
        m.x, m.y, m.z = s.pos_ned_m
        m.vx, m.vy, m.vz = s.vel_ned_m_s
        return m

    def global_position(self, t_us: int) -> Message:
        s = self._plant.sensors()
        p, v = s.pos_ned_m, s.vel_ned_m_s
        lat, lon = _latlon(p[0], p[1])
        hdg = math.degrees(yaw_of(s.q_wxyz)) % 360.0

        def cm(x: float) -> int:
            return max(-32767, min(32767, round(x * 100)))

        return mavlink2.MAVLink_global_position_int_message(
            _ms(t_us), lat, lon, round((ORIGIN_ALT_M - p[2]) * 1000), round(-p[2] * 1000),
            cm(v[0]), cm(v[1]), cm(v[2]), min(round(hdg * 100), 35999))

    def servo_output_raw(self, t_us: int) -> Message:
        armed = self._ap.armed
        m = self._servo
        m.time_usec = t_us & 0xFFFFFFFF
        m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw = (
            [max(0, min(65535, round(1000 + 1000 * x))) for x in self._plant.motor_outputs]
            if armed else (900, 900, 900, 900))
        return m

    def vfr_hud(self, t_us: int) -> Message:
        s = self._plant.sensors()
        a = self._ap
        v = s.vel_ned_m_s
        hdg = round(math.degrees(yaw_of(s.q_wxyz))) % 360
        thr = round(100 * a.target_thrust_norm) if a.armed else 0
        return mavlink2.MAVLink_vfr_hud_message(
            math.hypot(v[0], v[1]), math.hypot(v[0], v[1]), hdg, max(0, min(100, thr)),
            ORIGIN_ALT_M - s.pos_ned_m[2], -v[2])

    def attitude_target(self, t_us: int) -> Message:
        a = self._ap
        m = self._att_target
        m.time_boot_ms = _ms(t_us)
        m.type_mask = a.sp_type_mask if a.offboard_active else 0
        m.q = a.target_q
        m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate = a.target_rates
        m.thrust = a.target_thrust_norm
        return m

    def highres_imu(self, t_us: int) -> Message:
        s = self._plant.sensors()
        m = self._imu
        m.time_usec = t_us
        m.xacc, m.yacc, m.zacc = s.accel_frd_m_s2
        m.xgyro, m.ygyro, m.zgyro = s.omega_frd_rad_s
        m.xmag, m.ymag, m.zmag = qm.rotate_inverse(s.q_wxyz, MAG_NED_GAUSS)
        alt = ORIGIN_ALT_M - s.pos_ned_m[2]
        m.abs_pressure = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        m.pressure_alt = alt
        return m

    def home_position(self, t_us: int) -> Message:
        return mavlink2.MAVLink_home_position_message(
            round(ORIGIN_LAT_DEG * 1e7), round(ORIGIN_LON_DEG * 1e7), round(ORIGIN_ALT_M * 1000),
            0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, t_us)

    def extended_sys_state(self, t_us: int) -> Message:
        return mavlink2.MAVLink_extended_sys_state_message(0, self._ap.landed_state)

    def hil_state_quaternion(self, t_us: int) -> Message:
        """The truth (not the estimate the other messages carry): attitude, body rates,
        position from the origin, velocity (cm/s), specific force (mG)."""
        p = self._plant
        tr = p.truth
        lat, lon = _latlon(tr.pos_ned_m[0], tr.pos_ned_m[1])
        a = qm.rotate_inverse(tr.q_wxyz, p.acceleration_ned())
        g = p.vehicle.gravity_m_s2
        f = qm.rotate_inverse(tr.q_wxyz, (0.0, 0.0, -g))
        mg = [max(-32767, min(32767, round((a[i] + f[i]) / 9.80665 * 1000))) for i in range(3)]
        cm = [max(-32767, min(32767, round(v * 100))) for v in tr.vel_ned_m_s]
        w = tr.omega_frd_rad_s
        return mavlink2.MAVLink_hil_state_quaternion_message(
            t_us, tr.q_wxyz, w[0], w[1], w[2], lat, lon,
            round((ORIGIN_ALT_M - tr.pos_ned_m[2]) * 1000), cm[0], cm[1], cm[2], 0, 0,
            mg[0], mg[1], mg[2])

    def autopilot_version(self, t_us: int) -> Message:
        return mavlink2.MAVLink_autopilot_version_message(
            self._ap.stack.capabilities, self._ap.stack.flight_sw_version, 0, 0, 0, [0] * 8,
            [0] * 8, [0] * 8, 0, 0, VEHICLE_UID, [0] * 18)
