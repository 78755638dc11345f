"""A scripted PX4-like (or ArduPilot-like) vehicle for the link tests, and a driver that runs
an OffboardSession against it with fake time. No sockets here: every message still goes
through pymavlink pack/parse so headers (sysid, compid, seq) are real."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ude_offboard.link.codec import TelemetrySample
from ude_offboard.link.connection import mavlink
from ude_offboard.link.session import OffboardSession

PX4_POSCTL = 3 << 16
PX4_OFFBOARD = 6 << 16
PX4_AUTO_LAND = (4 << 16) | (6 << 24)
AP_STABILIZE = 0
AP_GUIDED_NOGPS = 20
AP_LAND = 9


class Wire:
    """Pack with one identity, parse back: what the other side would receive."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None)

    def __call__(self, msg: Any) -> Any:
        out = self.parser.parse_buffer(msg.pack(self.mav))
        assert out is not None and len(out) == 1
        self.mav.seq = (self.mav.seq + 1) % 256
        return out[0]


@dataclass
class FakeVehicle:
    """Minimal autopilot: HEARTBEAT, telemetry ticks, COMMAND_LONG answers, setpoint bookkeeping.

    Behaviour switches: ack (answer commands at all), mode_result / arm_result (force a
    MAV_RESULT), apply_mode / apply_arm (whether an accepted command takes effect),
    ack_intervals, needs_stream (OFFBOARD / arming rejected without a recent setpoint),
    loss_timeout_s (offboard-loss failsafe to POSCTL).
    """

    flavour: str = "px4"
    sysid: int = 1
    compid: int = 1
    ack: bool = True
    ack_intervals: bool = True
    mode_result: int | None = None
    arm_result: int | None = None
    apply_mode: bool = True
    apply_arm: bool = True
    needs_stream: bool = True
    loss_timeout_s: float = 1.0
    position_every: int = 1          # send LOCAL_POSITION_NED every n-th tick
    dt_s: float = 0.005
    armed: bool = False
    land_duration_s: float = 0.5  # LAND to disarm (None: never disarms)
    version: tuple[int, int, int] | None = None  # AUTOPILOT_VERSION's; None: unsupported
    land_started_s: float | None = None
    custom_mode: int = -1
    t_ms: int = 1000
    tick_count: int = 0
    commands: list[tuple[float, Any]] = field(default_factory=list)
    setpoints: list[tuple[float, Any]] = field(default_factory=list)
    intervals: dict[int, float] = field(default_factory=dict)
    # Parameters answered by PARAM_VALUE (None: ArduPilot's setpoint parameters as needed);
    # answer_params False: no PARAM_VALUE at all; take_sets False: PARAM_SET ignored.
    params: dict[str, float] | None = None
    answer_params: bool = True
    take_sets: bool = True

    def __post_init__(self) -> None:
        if self.params is None:
            self.params = {"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 0.0}
        self.wire = Wire(self.sysid, self.compid)
        if self.custom_mode < 0:
            self.custom_mode = PX4_POSCTL if self.flavour == "px4" else AP_STABILIZE

    @property
    def offboard_mode(self) -> int:
        return PX4_OFFBOARD if self.flavour == "px4" else AP_GUIDED_NOGPS

    @property
    def in_offboard(self) -> bool:
        return self.custom_mode == self.offboard_mode

    def heartbeat(self) -> Any:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        autopilot = mavlink.MAV_AUTOPILOT_PX4 if self.flavour == "px4" \
            else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        return self.wire(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, autopilot, base, self.custom_mode,
            mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY, 3))

    def telemetry(self, q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
                  pos: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> list[Any]:
        """One tick: HIGHRES_IMU, LOCAL_POSITION_NED, ATTITUDE_QUATERNION, one timestamp."""
        ms = self.t_ms
        out = [self.wire(mavlink.MAVLink_highres_imu_message(
            ms * 1000, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1013.0, 0.0, 0.0, 20.0,
            0x3F))]
        if self.tick_count % self.position_every == 0:
            out.append(self.wire(mavlink.MAVLink_local_position_ned_message(
                ms, pos[0], pos[1], pos[2], 0.0, 0.0, 0.0)))
        out.append(self.wire(mavlink.MAVLink_attitude_quaternion_message(
            ms, q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0])))
        self.t_ms += round(self.dt_s * 1000)
        self.tick_count += 1
        return out

    def streaming(self, now_s: float) -> bool:
        return bool(self.setpoints) and now_s - self.setpoints[-1][0] < 0.5

    def _ack(self, cmd: int, result: int) -> list[Any]:
        if not self.ack:
            return []
        return [self.wire(mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, 1, 191))]

    def handle(self, msg: Any, now_s: float) -> list[Any]:
        """A message from the companion -> the vehicle's replies."""
        kind = msg.get_type()
        accepted = mavlink.MAV_RESULT_ACCEPTED
        if kind in ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET"):
            self.setpoints.append((now_s, msg))
            return []
        if kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
            self.commands.append((now_s, msg))
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            if kind == "PARAM_SET" and self.take_sets and name in self.params:
                self.params[name] = float(msg.param_value)
            if not self.answer_params or name not in self.params:
                return []
            return [self.wire(mavlink.MAVLink_param_value_message(
                name.encode(), self.params[name], mavlink.MAV_PARAM_TYPE_INT32,
                len(self.params), list(self.params).index(name)))]
        if kind != "COMMAND_LONG":
            return []
        self.commands.append((now_s, msg))
        c = msg.command
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.intervals[int(msg.param1)] = msg.param2
            return self._ack(c, accepted) if self.ack_intervals else []
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if self.mode_result is not None:
                result = self.mode_result
            elif self.needs_stream and not self.streaming(now_s):
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                result = accepted
            if result == accepted and self.apply_mode:
                if self.flavour == "px4":
                    self.custom_mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)
                else:
                    self.custom_mode = int(msg.param2)
            return self._ack(c, result)
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if self.arm_result is not None:
                result = self.arm_result
            elif self.needs_stream and self.in_offboard and not self.streaming(now_s):
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                result = accepted
            if result == accepted and self.apply_arm:
                self.armed = msg.param1 == 1.0
            return self._ack(c, result)
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE and self.version is not None and \
                int(msg.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            major, minor, patch = self.version
            version = self.wire(mavlink.MAVLink_autopilot_version_message(
                0, (major << 24) | (minor << 16) | (patch << 8) | 255, 0, 0, 0, [0] * 8,
                [0] * 8, [0] * 8, 0, 0, 0))
            return [*self._ack(c, accepted), version]
        if c == mavlink.MAV_CMD_NAV_LAND:
            self.custom_mode = PX4_AUTO_LAND if self.flavour == "px4" else AP_LAND
            self.land_started_s = now_s
            return self._ack(c, accepted)
        return self._ack(c, mavlink.MAV_RESULT_UNSUPPORTED)

    def land_progress(self, now_s: float) -> None:
        """After LAND: on the ground and disarmed `land_duration_s` later (PX4 auto-disarms)."""
        if self.land_started_s is not None and self.armed and \
                now_s - self.land_started_s >= self.land_duration_s:
            self.armed = False

    def failsafe(self, now_s: float) -> None:
        """Offboard-loss: no setpoint for loss_timeout_s in OFFBOARD -> POSCTL."""
        if self.in_offboard and self.setpoints and \
                now_s - self.setpoints[-1][0] > self.loss_timeout_s:
            self.custom_mode = PX4_POSCTL if self.flavour == "px4" else AP_STABILIZE


def idle(session: OffboardSession, sample: TelemetrySample) -> Any:
    return session.idle_command(sample)


@dataclass
class Harness:
    """Drive a session against a FakeVehicle with fake time (one control period per step)."""

    session: OffboardSession
    vehicle: FakeVehicle
    now_s: float = 100.0
    telemetry_on: bool = True
    heartbeat_on: bool = True
    command_fn: Any = idle
    sent: list[tuple[float, Any]] = field(default_factory=list)
    samples: int = 0
    _next_hb: float = -math.inf
    _inbox: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.to_vehicle = Wire(1, 191)

    def step(self) -> None:
        now = self.now_s
        v = self.vehicle
        v.failsafe(now)
        v.land_progress(now)
        msgs = self._inbox
        self._inbox = []
        if self.heartbeat_on and now >= self._next_hb:
            msgs.append(v.heartbeat())
            self._next_hb = now + 1.0
        if self.telemetry_on:
            msgs.extend(v.telemetry())
        sample = None
        for m in msgs:
            s = self.session.on_message(m, now)
            if s is not None:
                sample = s
        out: list[Any] = []
        if sample is not None:
            self.samples += 1
            out += self.session.setpoint(self.command_fn(self.session, sample), sample, now)
        out += self.session.tick(now)
        self.deliver(out)
        self.now_s = round(now + v.dt_s, 9)

    def deliver(self, out: list[Any]) -> None:
        for m in out:
            wired = self.to_vehicle(m)
            self.sent.append((self.now_s, wired))
            self._inbox.extend(self.vehicle.handle(wired, self.now_s))

    def run(self, seconds: float) -> None:
        end = self.now_s + seconds
        while self.now_s < end:
            self.step()

    def run_until(self, pred: Any, max_s: float = 10.0) -> bool:
        end = self.now_s + max_s
        while self.now_s < end:
            if pred():
                return True
            self.step()
        return pred()

    def sent_of(self, kind: str, command: int | None = None) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.sent if m.get_type() == kind
                and (command is None or m.command == command)]
