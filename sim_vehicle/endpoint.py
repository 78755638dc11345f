"""The simulated vehicle's MAVLink 2 endpoint over UDP, and its two clocks.

`SimVehicle` wires the plant (rigid body (1)-(4) + rotors + disturbances + sensors) to the
PX4-like `Autopilot` and speaks MAVLink as PX4 does (PX4_COMPAT.md): sysid 1 compid 1,
HEARTBEAT 1 Hz, telemetry streams at PX4-style rates honouring SET_MESSAGE_INTERVAL,
every COMMAND_LONG / COMMAND_INT answered with a COMMAND_ACK addressed to its sender,
the PARAM protocol, REQUEST_MESSAGE. Each control tick sends HIGHRES_IMU,
LOCAL_POSITION_NED and ATTITUDE_QUATERNION (last), all stamped with the same vehicle time;
the frames of one tick travel in one UDP datagram (PX4 also packs frames per datagram).

Clocks:
- realtime: ticks at the control rate on the wall clock (physics sub-steps inside Plant);
- lockstep: after tick k's telemetry the vehicle waits for the next accepted setpoint
  (SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET), then advances one control period;
  after `lockstep_timeout_s` of wall time without one it advances anyway, so a dead
  companion still trips the offboard-loss failsafe. A tick whose telemetry has no
  ATTITUDE_QUATERNION (its rate lowered by SET_MESSAGE_INTERVAL) does not wait. Only
  datagrams up to the one holding that setpoint are consumed in the tick, so with a fixed
  seed and a companion that answers every tick a run is deterministic (no wall-clock field
  in any message; MAVLink seq counts from 0).

Each datagram is parsed on its own (the parser state is reset before it): a datagram that
is not a whole number of valid frames is dropped and counted in `rx_malformed`, and cannot
spoil the next one. Connection strings in mavutil form: `udpout:HOST:PORT` (send there,
listen on an ephemeral port) and `udpin:HOST:PORT` / `udp:HOST:PORT` (listen there, send
to every peer that has sent us a valid frame).
"""

from __future__ import annotations

import math
import select
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import autopilot as ap
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import Scenario, load_scenario
from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import VehicleParams

SYSID, COMPID = 1, 1
_crc16 = getattr(mavlink2, "mcrf4xx", None)  # fastcrc's X.25 CRC, if installed
_SAT_STRUCT = struct.Struct("<I4fffffBBB3f")  # SET_ATTITUDE_TARGET + thrust_body extension
_SAT_CRC_EXTRA = bytes((mavlink2.MAVLink_set_attitude_target_message.crc_extra,))
# PX4 SITL's default home (Zurich), the fixed origin of GLOBAL_POSITION_INT.
ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M = 47.397742, 8.545594, 488.0
MAX_TAKEOFF_ALT_M = 100.0  # NAV_TAKEOFF above this (relative to the origin) is DENIED
EARTH_RADIUS_M = 6371000.0
PX4_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # v1.16.0 release
VEHICLE_UID = 0x4D414D424F53494D  # "MAMBOSIM"

SENSORS = (0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x400 | 0x800 | 0x1000 | 0x2000 | 0x4000 | 0x8000
           | 0x100000 | 0x200000 | 0x2000000 | 0x10000000)
CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

# message id -> default interval in microseconds (0: off unless requested). None: per tick.
DEFAULT_INTERVALS_US: dict[int, int | None] = {
    0: 1_000_000,  # HEARTBEAT
    1: 500_000,  # SYS_STATUS
    24: 1_000_000,  # GPS_RAW_INT
    30: 100_000,  # ATTITUDE
    33: 100_000,  # GLOBAL_POSITION_INT
    36: 20_000,  # SERVO_OUTPUT_RAW
    74: 250_000,  # VFR_HUD
    83: 20_000,  # ATTITUDE_TARGET
    242: 2_000_000,  # HOME_POSITION
    245: 200_000,  # EXTENDED_SYS_STATE
    105: None,  # HIGHRES_IMU
    32: None,  # LOCAL_POSITION_NED
    31: None,  # ATTITUDE_QUATERNION (last of the tick)
}
# The rates PX4 v1.16 SITL used on its offboard link before any SET_MESSAGE_INTERVAL
# (measured, PX4_COMPAT.md): a companion must ask for more. telemetry="px4" selects them.
PX4_ONBOARD_INTERVALS_US: dict[int, int | None] = {
    **DEFAULT_INTERVALS_US, 31: 20_000, 105: 20_000, 32: 33_333}
TELEMETRY_PROFILES = {"sim": DEFAULT_INTERVALS_US, "px4": PX4_ONBOARD_INTERVALS_US}
TICK_MESSAGES = (105, 32, 31)
MAX_DATAGRAM = 1400  # bytes: frames are packed into datagrams up to this size
MAX_DATAGRAMS_PER_WAKE = 500

COUNTER_NAMES = (
    "ticks", "rx_datagrams", "rx_frames", "rx_malformed", "rx_not_for_us", "rx_ignored",
    "setpoints_accepted", "setpoints_rejected", "commands", "commands_unsupported",
    "params_set", "tx_frames", "tx_bytes", "tx_errors", "lockstep_timeouts", "overruns",
    "statustext_suppressed", "rx_handler_errors", "setpoints_repeated",
)


@dataclass(frozen=True)
class ConnectSpec:
    kind: str  # "udpout" or "udpin"
    host: str
    port: int


def parse_connect(url: str) -> ConnectSpec:
    """mavutil-style `udpout:HOST:PORT`, `udpin:HOST:PORT` (`udp:` = udpin)."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udpin", "udp"):
        raise ValueError(f"connect: expected udpout:HOST:PORT or udpin:HOST:PORT, found {url!r}")
    try:
        port = int(parts[2])
    except ValueError:
        raise ValueError(f"connect: expected an integer port, found {parts[2]!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"connect: expected a port 0..65535, found {port}")
    return ConnectSpec("udpout" if parts[0] == "udpout" else "udpin", parts[1] or "0.0.0.0", port)


def _thrust_body_extension(m) -> tuple[float, float, float]:
    """SET_ATTITUDE_TARGET.thrust_body (a MAVLink 2 extension after the 39-byte base
    payload; pymavlink's definition predates it), zero when absent or trimmed."""
    buf = m.get_msgbuf()
    if len(buf) < 10 or buf[0] != mavlink2.PROTOCOL_MARKER_V2:
        return (0.0, 0.0, 0.0)
    payload = bytes(buf[10:10 + buf[1]]).ljust(51, b"\0")
    return struct.unpack_from("<3f", payload, 39)


@dataclass(frozen=True)
class VehicleSnapshot:
    """What a test or the CLI may read about the vehicle at the end of a tick (truth)."""

    t_s: float
    tick: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    omega_frd_rad_s: tuple[float, float, float]
    armed: bool
    mode: str
    main_mode: int
    sub_mode: int
    custom_mode: int
    intended_mode: str
    failsafe: bool
    landed: bool
    held: bool
    landed_state: int
    thrust_n: float
    setpoint_rate_hz: float
    saturated: bool


class SimVehicle:
    """A simulated Mambo behind a PX4-like MAVLink endpoint (see the module docstring).

    `params` overrides autopilot parameters by PX4 name (e.g. {"COM_OF_LOSS_T": 0.5}).
    `telemetry`: "sim" streams the per-tick messages every tick (200 Hz); "px4" starts at
    the rates PX4 v1.16 used on its offboard link (ATTITUDE_QUATERNION and HIGHRES_IMU
    50 Hz, LOCAL_POSITION_NED 30 Hz) until SET_MESSAGE_INTERVAL asks for more.
    Use as a context manager, or start()/stop(). `snapshot()` and `counters()` are
    thread-safe; so are `set_param()` and `wait_until()`.
    """

    def __init__(self, connect: str = "udpout:127.0.0.1:14540",
                 scenario: Scenario | str | Path | None = None,
                 vehicle: VehicleParams | None = None, lockstep: bool = False, seed: int = 0,
                 rate_hz: float = 200.0, lockstep_timeout_s: float = 0.02,
                 params: dict[str, float] | None = None,
                 on_tick: Callable[[VehicleSnapshot], None] | None = None,
                 telemetry: str = "sim") -> None:
        if isinstance(scenario, (str, Path)):
            scenario = load_scenario(scenario)
        self.scenario = scenario if scenario is not None else Scenario()
        self.vehicle = vehicle if vehicle is not None else VehicleParams()
        if not (isinstance(rate_hz, (int, float)) and 1.0 <= rate_hz <= 2000.0):
            raise ValueError(f"rate_hz: expected 1..2000, found {rate_hz!r}")
        if not lockstep_timeout_s > 0.0:
            raise ValueError(f"lockstep_timeout_s: expected > 0, found {lockstep_timeout_s!r}")
        if telemetry not in TELEMETRY_PROFILES:
            raise ValueError(f"telemetry: expected one of {sorted(TELEMETRY_PROFILES)}, "
                             f"found {telemetry!r}")
        self.spec = parse_connect(connect)
        self.lockstep = bool(lockstep)
        self.seed = int(seed)
        self.rate_hz = float(rate_hz)
        self.period_us = round(1e6 / self.rate_hz)
        self.dt_s = self.period_us * 1e-6
        self.lockstep_timeout_s = float(lockstep_timeout_s)
        self.on_tick = on_tick
        self.plant = Plant(self.vehicle, self.scenario, seed=self.seed)
        self.autopilot = Autopilot(self.vehicle, params)
        self._param_names = sorted(self.autopilot.specs)
        self._lock = threading.RLock()
        self._counters = dict.fromkeys(COUNTER_NAMES, 0)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self.tick = 0
        self.t_us = 0
        self._defaults = TELEMETRY_PROFILES[telemetry]
        self._intervals: dict[int, int | None] = dict(self._defaults)
        self._next_due: dict[int, int] = dict.fromkeys(DEFAULT_INTERVALS_US, 0)
        self._mav = mavlink2.MAVLink(None, SYSID, COMPID)
        self._mav.robust_parsing = False
        self._rx = mavlink2.MAVLink(None)
        self._peers: list[tuple[str, int]] = []
        self._tx: list[bytes] = []
        self._last_reject_text_t = -1e9
        self._rejects_since_text = 0
        self._sp_rate_hz = 0.0
        self._sp_count_at_s = 0
        self._sp_rate_mark_us = 0
        self._got_setpoint = False
        self._advanced_stamps: deque[int] = deque(maxlen=8)  # stamps that advanced a tick
        self._tick_marked = False
        self._output = ap.Output(0.0, (0.0, 0.0, 0.0), False)
        self._builder_map = self._builders()
        self._sock = self._open_socket()
        if not self.plant.landed and not self.plant.held:
            self.autopilot.start_in_air()
        self._snapshot = self._make_snapshot()

    # ---- public API ------------------------------------------------------------------
    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def start(self) -> SimVehicle:
        if self._thread is not None:
            raise RuntimeError("SimVehicle already started")
        self._thread = threading.Thread(target=self._run, name="sim-vehicle", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        try:
            self._sock.close()
        except OSError:
            pass

    def __enter__(self) -> SimVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def error(self) -> BaseException | None:
        """The exception that ended the loop thread, if any (it should never happen)."""
        return self._error

    def snapshot(self) -> VehicleSnapshot:
        """The state at the end of the last tick (built on demand, consistent)."""
        s = self._snapshot
        if s is None:
            with self._lock:
                s = self._snapshot
                if s is None:
                    s = self._snapshot = self._make_snapshot()
        return s

    def counters(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counters)

    def set_param(self, name: str, value: float) -> bool:
        with self._lock:
            return self.autopilot.set_param(name, float(value))

    def get_param(self, name: str) -> float:
        with self._lock:
            return self.autopilot.params[name]

    def wait_until(self, pred: Callable[[VehicleSnapshot], bool], timeout_s: float,
                   poll_s: float = 0.002) -> VehicleSnapshot | None:
        """Wall-clock wait until `pred(snapshot)`; the snapshot, or None on timeout."""
        end = time.monotonic() + timeout_s
        while True:
            s = self.snapshot()
            if pred(s):
                return s
            if time.monotonic() >= end or not self.running:
                return None
            time.sleep(poll_s)

    def run_for(self, sim_seconds: float, timeout_s: float | None = None) -> VehicleSnapshot:
        """Block until `sim_seconds` more of vehicle time have passed (thread must run)."""
        t_end = self.snapshot().t_s + sim_seconds
        limit = timeout_s if timeout_s is not None else 60.0 + 10.0 * sim_seconds
        s = self.wait_until(lambda s: s.t_s >= t_end - 1e-9, limit)
        if s is None:
            raise TimeoutError(f"vehicle time did not reach {t_end:.3f} s")
        return s

    def status_line(self) -> str:
        s = self.snapshot()
        c = self.counters()
        p = s.pos_ned_m
        return (f"t={s.t_s:7.2f}s {s.mode:<12} {'ARMED' if s.armed else 'disarmed':<8} "
                f"pos=({p[0]:+.2f},{p[1]:+.2f},{p[2]:+.2f}) sp={s.setpoint_rate_hz:5.1f}Hz "
                f"{'FAILSAFE ' if s.failsafe else ''}rx={c['rx_frames']} bad={c['rx_malformed']} "
                f"rej={c['setpoints_rejected']} tx={c['tx_frames']}")

    # ---- the loop ----------------------------------------------------------------------
    def _open_socket(self) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            try:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            except OSError:
                pass
            if self.spec.kind == "udpin":
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((self.spec.host, self.spec.port))
            else:
                s.bind(("127.0.0.1" if self.spec.host.startswith("127.") else "0.0.0.0", 0))
                self._peers = [(self.spec.host, self.spec.port)]
            s.setblocking(False)
        except OSError:
            s.close()
            raise
        return s

    def _run(self) -> None:
        try:
            if self.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        except BaseException as e:
            if not self._stop.is_set():
                self._error = e
                raise

    def _run_lockstep(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                self._send_tick_telemetry()
                self._got_setpoint = False
            if not self._tick_marked:
                # No ATTITUDE_QUATERNION this tick (its rate was lowered): nothing for the
                # companion to answer, so take what has arrived and move on.
                self._receive(0.0, stop_at_setpoint=True)
                with self._lock:
                    self._step()
                continue
            deadline = time.monotonic() + self.lockstep_timeout_s
            while not self._got_setpoint and not self._stop.is_set():
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    with self._lock:
                        self._counters["lockstep_timeouts"] += 1
                    break
                self._receive(remaining, stop_at_setpoint=True)
            with self._lock:
                self._step()

    def _run_realtime(self) -> None:
        next_wall = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                self._send_tick_telemetry()
            next_wall += self.dt_s
            while not self._stop.is_set():
                remaining = next_wall - time.monotonic()
                if remaining <= 0.0:
                    self._receive(0.0, stop_at_setpoint=False)
                    break
                self._receive(remaining, stop_at_setpoint=False)
            if time.monotonic() - next_wall > 0.25:
                next_wall = time.monotonic()
                with self._lock:
                    self._counters["overruns"] += 1
            with self._lock:
                self._step()

    def _receive(self, timeout_s: float, stop_at_setpoint: bool) -> None:
        """Wait up to timeout_s for datagrams and handle them; with stop_at_setpoint, return
        right after the datagram that carried an accepted setpoint."""
        try:  # in slices, so that stop() is noticed promptly
            r, _, _ = select.select([self._sock], [], [], min(max(timeout_s, 0.0), 0.05))
        except (OSError, ValueError):
            return
        if not r:
            return
        for _ in range(MAX_DATAGRAMS_PER_WAKE):  # a flood must not starve the clock
            if self._stop.is_set():
                return
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            with self._lock:
                self.handle_datagram(data, addr)
                if stop_at_setpoint and self._got_setpoint:
                    return

    def _step(self) -> None:
        s = self.plant.sensors()
        ap_ = self.autopilot
        out = ap_.update(self.t_us * 1e-6, self.dt_s, s, self.plant.landed, self.plant.held)
        if self.plant.awaiting_release_trigger and ap_.armed and ap_.mode_name == "OFFBOARD":
            self.plant.start_release_clock()
        self._output = out
        self._flush_events()
        self._flush()
        self.plant.step(self.dt_s, out.thrust_n, out.torque_frd_nm)
        self.tick += 1
        self.t_us = self.tick * self.period_us
        self._counters["ticks"] += 1
        if self.t_us - self._sp_rate_mark_us >= 1_000_000:
            n = ap_.setpoints_accepted
            self._sp_rate_hz = (n - self._sp_count_at_s) * 1e6 / (self.t_us - self._sp_rate_mark_us)
            self._sp_count_at_s = n
            self._sp_rate_mark_us = self.t_us
        self._snapshot = None
        if self.on_tick is not None:
            self.on_tick(self.snapshot())

    def _make_snapshot(self) -> VehicleSnapshot:
        ap_ = self.autopilot
        tr = self.plant.truth
        return VehicleSnapshot(
            t_s=self.t_us * 1e-6, tick=self.tick, pos_ned_m=tr.pos_ned_m,
            vel_ned_m_s=tr.vel_ned_m_s, q_wxyz=tr.q_wxyz, omega_frd_rad_s=tr.omega_frd_rad_s,
            armed=ap_.armed, mode=ap_.mode_name, main_mode=ap_.main_mode,
            sub_mode=ap_.sub_mode, custom_mode=ap_.custom_mode,
            intended_mode=ap.mode_name(*ap_.intended), failsafe=ap_.failsafe,
            landed=ap_.landed, held=self.plant.held, landed_state=ap_.landed_state,
            thrust_n=self._output.thrust_n, setpoint_rate_hz=self._sp_rate_hz,
            saturated=self.plant.saturated)

    # ---- sending -----------------------------------------------------------------------
    def _send(self, msg) -> None:
        """Queue one frame; `_flush()` sends the queue (PX4 also packs several frames into
        one UDP datagram)."""
        try:
            self._tx.append(msg.pack(self._mav))
        except Exception:  # a value that does not fit its field
            self._counters["tx_errors"] += 1

    def _send_fast(self, cls, values: tuple) -> None:
        """Queue a frame packed directly (the per-tick messages): byte-for-byte what
        `cls(*fields).pack(mav)` gives, MAVLink 2 with the payload's trailing zeros trimmed."""
        payload = cls.unpacker.pack(*values)
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:
            n -= 1
        mav = self._mav
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        mid = cls.id
        body = bytes((n, 0, 0, seq, SYSID, COMPID, mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16)) \
            + payload[:n]
        crc = _crc16(body + bytes((cls.crc_extra,)), 0xFFFF)
        self._tx.append(b"\xfd" + body + bytes((crc & 0xFF, crc >> 8)))

    def _flush(self) -> None:
        frames, self._tx = self._tx, []
        if not frames:
            return
        chunks: list[bytes] = []
        cur: list[bytes] = []
        size = 0
        for f in frames:
            if cur and size + len(f) > MAX_DATAGRAM:
                chunks.append(b"".join(cur))
                cur, size = [], 0
            cur.append(f)
            size += len(f)
        chunks.append(b"".join(cur))
        c = self._counters
        for peer in self._peers:
            for chunk in chunks:
                try:
                    self._sock.sendto(chunk, peer)
                except OSError:
                    c["tx_errors"] += 1
                    continue
                c["tx_bytes"] += len(chunk)
            c["tx_frames"] += len(frames)

    def _send_tick_telemetry(self) -> None:
        t = self.t_us
        due = self._next_due
        tick_ids = []
        for mid, iv in self._intervals.items():
            if iv is None:
                if mid in TICK_MESSAGES:
                    tick_ids.append(mid)
                continue
            if iv <= 0 or t < due[mid]:
                continue
            due[mid] = due[mid] + iv if due[mid] + iv > t else t + iv
            if mid not in TICK_MESSAGES:
                self._send_stream(mid)
            else:
                tick_ids.append(mid)
        for mid in TICK_MESSAGES:
            if mid in tick_ids:
                self._send_tick_message(mid)
        self._tick_marked = 31 in tick_ids
        self._flush()

    def _send_stream(self, mid: int) -> None:
        builder = self._builder_map.get(mid)
        if builder is not None:
            self._send(builder())

    def _builders(self) -> dict[int, Callable]:
        return {
            0: self._heartbeat, 1: self._sys_status, 24: self._gps_raw_int, 30: self._attitude,
            31: self._attitude_quaternion, 32: self._local_position, 33: self._global_position,
            36: self._servo_output_raw, 74: self._vfr_hud, 83: self._attitude_target,
            105: self._highres_imu, 148: self._autopilot_version, 242: self._home_position,
            245: self._extended_sys_state,
        }

    @property
    def _ms(self) -> int:
        return (self.t_us // 1000) & 0xFFFFFFFF

    def _heartbeat(self):
        a = self.autopilot
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if a.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        if a.nav[0] == ap.MAIN_AUTO:
            base |= mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
        elif a.nav[0] in (ap.MAIN_POSCTL, ap.MAIN_ALTCTL, ap.MAIN_OFFBOARD):
            base |= mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mavlink2.MAV_STATE_ACTIVE if a.armed else mavlink2.MAV_STATE_STANDBY
        if a.failsafe:
            status = mavlink2.MAV_STATE_CRITICAL
        return mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, base, a.custom_mode,
            status, 3)

    def _sys_status(self):
        return mavlink2.MAVLink_sys_status_message(
            SENSORS, SENSORS, SENSORS, 100, 4000, -1, 100, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def _sample(self):
        return self.plant.sensors()

    def _latlon(self, x: float, y: float) -> tuple[int, int]:
        lat = ORIGIN_LAT_DEG + math.degrees(x / EARTH_RADIUS_M)
        lon = ORIGIN_LON_DEG + math.degrees(
            y / (EARTH_RADIUS_M * math.cos(math.radians(ORIGIN_LAT_DEG))))
        return round(lat * 1e7), round(lon * 1e7)

    def _gps_raw_int(self):
        s = self._sample()
        lat, lon = self._latlon(s.pos_ned_m[0], s.pos_ned_m[1])
        vel = math.hypot(s.vel_ned_m_s[0], s.vel_ned_m_s[1])
        cog = math.degrees(math.atan2(s.vel_ned_m_s[1], s.vel_ned_m_s[0])) % 360.0
        return mavlink2.MAVLink_gps_raw_int_message(
            self.t_us, 3, lat, lon, round((ORIGIN_ALT_M - s.pos_ned_m[2]) * 1000), 50, 80,
            min(round(vel * 100), 65534), min(round(cog * 100), 35999), 12)

    def _attitude(self):
        s = self._sample()
        r, p, y = qm.to_euler_zyx(s.q_wxyz)
        w = s.omega_frd_rad_s
        return mavlink2.MAVLink_attitude_message(self._ms, r, p, y, w[0], w[1], w[2])

    def _attitude_quaternion(self):
        s = self._sample()
        q, w = s.q_wxyz, s.omega_frd_rad_s
        return mavlink2.MAVLink_attitude_quaternion_message(
            self._ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2], (0.0, 0.0, 0.0, 0.0))

    def _local_position(self):
        s = self._sample()
        p, v = s.pos_ned_m, s.vel_ned_m_s
        return mavlink2.MAVLink_local_position_ned_message(
            self._ms, p[0], p[1], p[2], v[0], v[1], v[2])

    def _send_tick_message(self, mid: int) -> None:
        """The per-tick trio, packed directly when the fast CRC is available."""
        if _crc16 is None:
            self._send_stream(mid)
            return
        s = self.plant.sensors()
        if mid == 31:
            q, w = s.q_wxyz, s.omega_frd_rad_s
            self._send_fast(mavlink2.MAVLink_attitude_quaternion_message,
                            (self._ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2],
                             0.0, 0.0, 0.0, 0.0))
        elif mid == 32:
            p, v = s.pos_ned_m, s.vel_ned_m_s
            self._send_fast(mavlink2.MAVLink_local_position_ned_message,
                            (self._ms, p[0], p[1], p[2], v[0], v[1], v[2]))
        else:
            self._send_fast(mavlink2.MAVLink_highres_imu_message, self._highres_imu_fields())

    def _global_position(self):
        s = self._sample()
        p, v = s.pos_ned_m, s.vel_ned_m_s
        lat, lon = self._latlon(p[0], p[1])
        hdg = math.degrees(ap.yaw_of(s.q_wxyz)) % 360.0

        def cm(x: float) -> int:
            return max(-32767, min(32767, round(x * 100)))

        return mavlink2.MAVLink_global_position_int_message(
            self._ms, lat, lon, round((ORIGIN_ALT_M - p[2]) * 1000), round(-p[2] * 1000),
            cm(v[0]), cm(v[1]), cm(v[2]), min(round(hdg * 100), 35999))

    def _servo_output_raw(self):
        m = self.plant.motor_outputs
        pwm = [max(0, min(65535, round(1000 + 1000 * x))) if self.autopilot.armed else 900
               for x in m]
        return mavlink2.MAVLink_servo_output_raw_message(
            self.t_us & 0xFFFFFFFF, 0, pwm[0], pwm[1], pwm[2], pwm[3], 0, 0, 0, 0)

    def _vfr_hud(self):
        s = self._sample()
        v = s.vel_ned_m_s
        hdg = round(math.degrees(ap.yaw_of(s.q_wxyz))) % 360
        thr = round(100 * self.autopilot.target_thrust_norm) if self.autopilot.armed else 0
        return mavlink2.MAVLink_vfr_hud_message(
            math.hypot(v[0], v[1]), math.hypot(v[0], v[1]), hdg, max(0, min(100, thr)),
            ORIGIN_ALT_M - s.pos_ned_m[2], -v[2])

    def _attitude_target(self):
        a = self.autopilot
        q, r = a.target_q, a.target_rates
        return mavlink2.MAVLink_attitude_target_message(
            self._ms, a.sp_type_mask if a.nav == ap.OFFBOARD else 0, q, r[0], r[1], r[2],
            a.target_thrust_norm)

    def _highres_imu_fields(self) -> tuple:
        s = self._sample()
        f, w = s.accel_frd_m_s2, s.omega_frd_rad_s
        mag = qm.rotate_inverse(s.q_wxyz, (0.21, 0.015, 0.43))  # gauss, NED field at the origin
        alt = ORIGIN_ALT_M - s.pos_ned_m[2]
        press = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return (self.t_us, f[0], f[1], f[2], w[0], w[1], w[2], mag[0], mag[1], mag[2], press,
                0.0, alt, 25.0, 0x1FFF, 0)

    def _highres_imu(self):
        return mavlink2.MAVLink_highres_imu_message(*self._highres_imu_fields())

    def _home_position(self):
        return mavlink2.MAVLink_home_position_message(
            round(ORIGIN_LAT_DEG * 1e7), round(ORIGIN_LON_DEG * 1e7), round(ORIGIN_ALT_M * 1000),
            0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, self.t_us)

    def _extended_sys_state(self):
        return mavlink2.MAVLink_extended_sys_state_message(0, self.autopilot.landed_state)

    def _autopilot_version(self):
        return mavlink2.MAVLink_autopilot_version_message(
            CAPABILITIES, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, VEHICLE_UID,
            [0] * 18)

    def _statustext(self, severity: int, text: str) -> None:
        self._send(mavlink2.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    def _flush_events(self) -> None:
        for sev, text in self.autopilot.events.drain():
            self._statustext(sev, text)

    # ---- receiving ---------------------------------------------------------------------
    def handle_datagram(self, data: bytes, addr: tuple[str, int] | None = None) -> None:
        """Parse one datagram on a fresh parser state and act on every frame in it."""
        if _crc16 is not None and self._fast_setpoint(data, addr):
            return
        c = self._counters
        c["rx_datagrams"] += 1
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink2.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        try:
            msgs = rx.parse_buffer(data)
            leftover = rx.buf_len()
        except Exception:
            c["rx_malformed"] += 1
            return
        if not msgs or leftover or any(isinstance(m, mavlink2.MAVLink_unknown) for m in msgs):
            # Unknown ids cannot be checked (no CRC extra): dropped like garbage.
            c["rx_malformed"] += 1
            return
        if addr is not None and self.spec.kind == "udpin" and addr not in self._peers:
            self._peers.append(addr)
            del self._peers[:-8]
        for m in msgs:
            c["rx_frames"] += 1
            try:
                self._handle(m)
            except Exception:  # a field no handler anticipated: drop the message, keep flying
                c["rx_handler_errors"] += 1
        self._flush_events()
        self._flush()

    def _fast_setpoint(self, data: bytes, addr) -> bool:
        """The hot path of lockstep: a datagram that is exactly one unsigned MAVLink 2
        SET_ATTITUDE_TARGET frame with a good CRC is decoded with struct (the same fields,
        checks and counters as the general path); anything else returns False."""
        n = len(data) - 12
        if n < 1 or n > 51 or data[0] != 0xFD or data[1] != n or data[2] != 0 \
                or data[7] != 82 or data[8] != 0 or data[9] != 0:
            return False
        if _crc16(data[1:-2] + _SAT_CRC_EXTRA, 0xFFFF) != data[-2] | (data[-1] << 8):
            return False
        payload = data[10:-2].ljust(51, b"\0")
        (stamp_ms, q0, q1, q2, q3, rr, pr, yr, thrust, ts, tc, mask, tb0, tb1, tb2) = \
            _SAT_STRUCT.unpack(payload)
        c = self._counters
        c["rx_datagrams"] += 1
        c["rx_frames"] += 1
        if addr is not None and self.spec.kind == "udpin" and addr not in self._peers:
            self._peers.append(addr)
            del self._peers[:-8]
        if ts not in (0, SYSID) or tc not in (0, COMPID):
            c["rx_not_for_us"] += 1
        else:
            self._setpoint_result(self.autopilot.on_attitude_target(
                self._t_s(), mask, (q0, q1, q2, q3), (rr, pr, yr), thrust, (tb0, tb1, tb2)),
                stamp_ms)
        self._flush_events()
        self._flush()
        return True

    def _for_us(self, m, comp: bool = True) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        if ts not in (0, SYSID) or (comp and tc not in (0, COMPID)):
            self._counters["rx_not_for_us"] += 1
            return False
        return True

    def _handle(self, m) -> None:
        mid = m.get_msgId()
        h = self._handlers.get(mid)
        if h is None:
            self._counters["rx_ignored"] += 1
            return
        h(self, m)

    def _t_s(self) -> float:
        return self.t_us * 1e-6

    def _on_attitude_target(self, m) -> None:
        if not self._for_us(m):
            return
        tb = getattr(m, "thrust_body", None)
        if tb is None:
            tb = _thrust_body_extension(m)
        r = self.autopilot.on_attitude_target(
            self._t_s(), m.type_mask, tuple(m.q), (m.body_roll_rate, m.body_pitch_rate,
                                                   m.body_yaw_rate), m.thrust, tb)
        self._setpoint_result(r, m.time_boot_ms)

    def _on_actuator_target(self, m) -> None:
        if not self._for_us(m):
            return
        r = self.autopilot.on_actuator_target(self._t_s(), m.group_mlx, tuple(m.controls))
        self._setpoint_result(r, m.time_usec // 1000)

    def _setpoint_result(self, r: ap.SetpointResult, stamp_ms: int = 0) -> None:
        """Count the setpoint; in lockstep an accepted one advances the tick unless it is a
        copy of one that already did (same non-zero time stamp: a duplicating router, a
        resend), so copies keep offboard alive but cannot run the vehicle ahead."""
        c = self._counters
        if r.accepted:
            c["setpoints_accepted"] += 1
            if stamp_ms == 0 or stamp_ms not in self._advanced_stamps:
                self._got_setpoint = True
                if stamp_ms:
                    self._advanced_stamps.append(stamp_ms)
            else:
                c["setpoints_repeated"] += 1
            return
        c["setpoints_rejected"] += 1
        self._rejects_since_text += 1
        t = self._t_s()
        if t - self._last_reject_text_t >= 1.0:
            self._statustext(ap.SEV_WARNING,
                             f"Offboard setpoint rejected: {r.reason} ({self._rejects_since_text})")
            self._last_reject_text_t = t
            self._rejects_since_text = 0
        else:
            c["statustext_suppressed"] += 1

    def _ack(self, m, command: int, result: int) -> None:
        self._send(mavlink2.MAVLink_command_ack_message(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def _on_command_long(self, m) -> None:
        if not self._for_us(m):
            return
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command_answered(m, m.command, p)

    def _on_command_int(self, m) -> None:
        if not self._for_us(m):
            return
        p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        self._command_answered(m, m.command, p)

    def _command_answered(self, m, cmd: int, p: tuple) -> None:
        """Every command gets its COMMAND_ACK, even one whose fields no check foresaw."""
        try:
            self._command(m, cmd, p)
        except Exception:
            self._counters["rx_handler_errors"] += 1
            self._ack(m, cmd, mavlink2.MAV_RESULT_FAILED)

    def _command(self, m, cmd: int, p: tuple) -> None:
        c = self._counters
        c["commands"] += 1
        a = self.autopilot
        t = self._t_s()
        after = None
        if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                result = ap.DENIED
            else:
                result = a.arm(t, p[0] == 1.0, force=p[1] == ap.FORCE_DISARM_MAGIC)
        elif cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            if not all(math.isfinite(v) for v in p[:3]) or not (
                    int(p[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                result = ap.DENIED
            else:
                result = a.set_mode(t, int(p[1]), int(p[2]))
        elif cmd == mavlink2.MAV_CMD_NAV_TAKEOFF:
            rel = None
            if math.isfinite(p[6]):
                rel = p[6] - ORIGIN_ALT_M
            if rel is not None and not 0.0 < rel <= MAX_TAKEOFF_ALT_M:
                result = ap.DENIED  # below the origin, or beyond any sane indoor flight
            else:
                result = a.takeoff(t, rel)
        elif cmd == mavlink2.MAV_CMD_NAV_LAND:
            result = a.land(t)
        elif cmd == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = a.set_mode(t, ap.MAIN_AUTO, ap.SUB_RTL)
        elif cmd == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            result, after = self._set_interval(p[0], p[1])
        elif cmd == mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL:
            result, after = self._get_interval(p[0])
        elif cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            result, after = self._request_message(p[0])
        elif cmd == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, after = ap.ACCEPTED, self._autopilot_version()
        elif cmd == mavlink2.MAV_CMD_GET_HOME_POSITION:
            result, after = ap.ACCEPTED, self._home_position()
        else:
            result = ap.UNSUPPORTED
            c["commands_unsupported"] += 1
        self._ack(m, cmd, result)
        if after is not None:
            self._send(after)
        self._flush_events()

    def _set_interval(self, msg_id: float, interval_us: float):
        if not math.isfinite(msg_id) or int(msg_id) not in DEFAULT_INTERVALS_US \
                or not math.isfinite(interval_us):
            return ap.UNSUPPORTED, None
        mid = int(msg_id)
        if interval_us == 0:
            iv = self._defaults[mid]
        elif interval_us < 0:
            iv = -1
        else:
            iv = int(interval_us)
            if iv <= self.period_us:
                iv = None if mid in TICK_MESSAGES else self.period_us
        self._intervals[mid] = iv
        if iv is not None and iv > 0:
            self._next_due[mid] = self.t_us
        return ap.ACCEPTED, self._interval_message(mid)

    def _interval_message(self, mid: int):
        iv = self._intervals.get(mid, -1)
        wire = self.period_us if iv is None else (iv if iv > 0 else -1)
        return mavlink2.MAVLink_message_interval_message(mid, wire)

    def _get_interval(self, msg_id: float):
        if not math.isfinite(msg_id) or int(msg_id) not in DEFAULT_INTERVALS_US:
            return ap.UNSUPPORTED, None
        return ap.ACCEPTED, self._interval_message(int(msg_id))

    def _request_message(self, msg_id: float):
        if not math.isfinite(msg_id):
            return ap.DENIED, None
        mid = int(msg_id)
        b = self._builder_map.get(mid)
        if b is None:
            return ap.UNSUPPORTED, None
        return ap.ACCEPTED, b()

    def _param_value(self, name: str):
        a = self.autopilot
        spec = a.specs[name]
        return mavlink2.MAVLink_param_value_message(
            name.encode(), ap.param_to_wire(spec.kind, a.params[name]), spec.kind,
            len(self._param_names), self._param_names.index(name))

    def _on_param_request_list(self, m) -> None:
        if not self._for_us(m):
            return
        for name in self._param_names:
            self._send(self._param_value(name))

    def _on_param_request_read(self, m) -> None:
        if not self._for_us(m):
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if m.param_index >= 0:
            if m.param_index >= len(self._param_names):
                return
            name = self._param_names[m.param_index]
        if name in self.autopilot.specs:
            self._send(self._param_value(name))

    def _on_param_set(self, m) -> None:
        if not self._for_us(m):
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        spec = self.autopilot.specs.get(name)
        if spec is None:
            return
        value = ap.param_from_wire(spec.kind, m.param_value)
        if self.autopilot.set_param(name, value):
            self._counters["params_set"] += 1
        else:
            self._statustext(ap.SEV_WARNING, f"Param {name}: value {value:g} rejected")
        self._send(self._param_value(name))  # the (possibly unchanged) current value

    def _on_mission_request_list(self, m) -> None:
        if not self._for_us(m):
            return
        self._send(mavlink2.MAVLink_mission_count_message(
            m.get_srcSystem(), m.get_srcComponent(), 0, getattr(m, "mission_type", 0)))

    def _on_timesync(self, m) -> None:
        if m.tc1 != 0:
            return
        ts = getattr(m, "target_system", 0)
        if ts not in (0, SYSID):
            self._counters["rx_not_for_us"] += 1
            return
        fields = {"tc1": self.t_us * 1000, "ts1": m.ts1}
        cls = mavlink2.MAVLink_timesync_message
        if "target_system" in cls.fieldnames:  # newer definitions address the answer
            fields.update(target_system=m.get_srcSystem(), target_component=m.get_srcComponent())
        self._send(cls(**fields))

    def _on_set_mode(self, m) -> None:
        # The deprecated SET_MODE (legacy ground stations): PX4 treats it as DO_SET_MODE,
        # without a COMMAND_ACK (the message has no command to acknowledge).
        if m.target_system not in (0, SYSID):
            self._counters["rx_not_for_us"] += 1
            return
        if m.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._counters["commands"] += 1
            self.autopilot.set_mode(self._t_s(), (m.custom_mode >> 16) & 0xFF,
                                    (m.custom_mode >> 24) & 0xFF)

    def _on_ping(self, m) -> None:
        # A request has target 0/0; the answer echoes time_usec and seq to the sender.
        if m.target_system != 0 or m.target_component != 0:
            return
        self._send(mavlink2.MAVLink_ping_message(m.time_usec, m.seq, m.get_srcSystem(),
                                                 m.get_srcComponent()))

    def _on_heartbeat(self, m) -> None:
        pass

    _handlers: ClassVar[dict[int, Callable]] = {
        mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _on_attitude_target,
        mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: _on_actuator_target,
        mavlink2.MAVLINK_MSG_ID_COMMAND_LONG: _on_command_long,
        mavlink2.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
        mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
        mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        mavlink2.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
        mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _on_mission_request_list,
        mavlink2.MAVLINK_MSG_ID_TIMESYNC: _on_timesync,
        mavlink2.MAVLINK_MSG_ID_PING: _on_ping,
        mavlink2.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
        mavlink2.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat,
    }
