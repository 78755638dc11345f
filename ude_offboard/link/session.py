"""The offboard session: from first contact to streaming setpoints in offboard mode, and out.

A state machine that does no I/O and reads no clock: every method takes `now_s` (a monotonic
time in seconds) and returns the messages to send, so the runner drives it from its loop and
tests drive it with scripted vehicle messages and fake time.

    WAIT_VEHICLE -> CONFIGURE -> PRESTREAM -> REQUEST_MODE <-> ARMING -> ACTIVE
                                                     any -> FAILSTOP | STOPPING -> STOPPED

Rules it enforces (PX4_COMPAT.md; the clients' conventions):
- a companion HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID) every second;
- the vehicle is the first HEARTBEAT from component 1 of an autopilot (or `target_system`);
- CONFIGURE asks for the profile's telemetry at `rate_hz` with SET_MESSAGE_INTERVAL, one
  request at a time (their ACKs are indistinguishable), each resolved by its ACK or by the
  message arriving at >= `rate_tolerance` of the rate; it ends once usable telemetry flows;
- setpoints stream for >= `prestream_s` (in both wall and vehicle time) before the mode request;
- the mode and arming requests are confirmed from the vehicle's HEARTBEAT (custom_mode,
  base_mode SAFETY_ARMED), never from the ACK alone; an unanswered command is resent every
  `retry_s`, up to `max_attempts` sends, and an ACCEPTED one not confirmed within
  `confirm_timeout_s` counts as unanswered;
- only the latest telemetry tick is answered, once, and only while it is fresh: there is no
  keep-alive that repeats an old setpoint;
- fail-stop: streaming stops for good (so the vehicle's own offboard-loss failsafe acts) when
  no usable telemetry arrived for `stale_s`, the controller's command is invalid, the vehicle's
  HEARTBEAT is lost, or a request is refused;
- in ACTIVE, a HEARTBEAT out of the offboard mode is a mode drop, and a disarmed one a disarm:
  both are reported and fail-stop (the pilot or the failsafe owns the vehicle now);
- stop(): streaming stops at once; with stop_action "land" and the vehicle armed, NAV_LAND is
  sent (and resent) until acknowledged or the HEARTBEAT leaves offboard; "none" leaves the
  vehicle to its offboard-loss failsafe.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from ude_offboard.control.params import VehicleParams
from ude_offboard.control.quaternion import from_euler_zyx, to_euler_zyx
from ude_offboard.control.types import Command
from ude_offboard.errors import ConfigError
from ude_offboard.link.codec import (
    ATTITUDE_SOURCES,
    TelemetryAssembler,
    TelemetrySample,
    actuator_target,
    attitude_target,
)
from ude_offboard.link.connection import (
    COMPANION_COMPONENT_ID,
    DEFAULT_SOURCE_SYSTEM,
    mavlink,
)
from ude_offboard.link.profiles import ARM_ORDERS, CommandSpec, VehicleProfile


class SessionState(enum.StrEnum):
    WAIT_VEHICLE = "WAIT_VEHICLE"
    CONFIGURE = "CONFIGURE"
    PRESTREAM = "PRESTREAM"
    REQUEST_MODE = "REQUEST_MODE"
    ARMING = "ARMING"
    ACTIVE = "ACTIVE"
    STOPPING = "STOPPING"
    STOPPED = "STOPPED"
    FAILSTOP = "FAILSTOP"


STREAMING_STATES = frozenset({SessionState.PRESTREAM, SessionState.REQUEST_MODE,
                              SessionState.ARMING, SessionState.ACTIVE})
OUTPUTS = ("attitude", "actuator")
STOP_ACTIONS = ("land", "none")

# Event kinds (SessionEvent.kind).
EV_STATE = "state"                  # a state change: text "OLD -> NEW"
EV_VEHICLE = "vehicle"              # the vehicle was found / profile mismatch / heartbeat lost
EV_COMMAND = "command"              # a command was sent, acknowledged, refused or timed out
EV_TELEMETRY = "telemetry"          # telemetry rate report, staleness
EV_MODE = "mode"                    # the vehicle's mode changed (from its HEARTBEAT)
EV_ARMED = "armed"                  # the vehicle's armed state changed
EV_MODE_DROP = "mode_drop"          # left the offboard mode while ACTIVE
EV_FAILSTOP = "failstop"            # streaming stopped for a fault: text says why
EV_STOP = "stop"                    # clean stop requested
EV_STATUSTEXT = "statustext"        # a STATUSTEXT from the vehicle

_RESULT_NAMES = {k: v.name.removeprefix("MAV_RESULT_")
                 for k, v in mavlink.enums["MAV_RESULT"].items()}
_LANDED_STATES = (mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR,
                  mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_LANDING)
_STREAM_GAP_S = 0.5  # PX4 wants > 2 Hz: a longer gap does not count as streaming


@dataclass(frozen=True, slots=True)
class SessionEvent:
    t_s: float   # the `now_s` at which it happened
    kind: str
    text: str


def _check(key: str, value: object, ok: bool, expected: str) -> None:
    if not ok:
        raise ConfigError("session." + key, expected, value)


def _num(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


@dataclass(frozen=True)
class SessionConfig:
    output: str = "attitude"            # "attitude" (SET_ATTITUDE_TARGET) | "actuator"
    rate_hz: float = 200.0              # telemetry rate to request (the control rate)
    arm_order: str | None = None        # "mode_then_arm" | "arm_then_mode"; None: profile's
    prestream_s: float = 1.0            # setpoint stream before the mode request (>= 1 s)
    stale_s: float = 0.1                # no usable telemetry for this long -> fail-stop
    retry_s: float = 0.5                # resend an unanswered command after this
    max_attempts: int = 5               # sends per command before giving up
    confirm_timeout_s: float = 3.0      # ACCEPTED but HEARTBEAT not showing it -> unanswered
    configure_timeout_s: float = 10.0   # usable telemetry must flow within this
    vehicle_timeout_s: float = 3.0      # vehicle HEARTBEAT silence -> lost
    heartbeat_period_s: float = 1.0
    rate_tolerance: float = 0.8         # a message at >= this x rate_hz counts as "at rate"
    request_rates: bool = True          # send SET_MESSAGE_INTERVAL in CONFIGURE
    attitude_source: str = "ATTITUDE_QUATERNION"  # or "ATTITUDE" (Euler) where AQ is missing
    position_max_age_s: float = 0.1     # LOCAL_POSITION_NED older than the attitude -> unusable
    stop_action: str = "land"           # "land" | "none"
    target_system: int = 0              # 0: the first autopilot that sends a HEARTBEAT
    source_system: int = DEFAULT_SOURCE_SYSTEM         # ours (must match the Link's)
    source_component: int = COMPANION_COMPONENT_ID

    def __post_init__(self) -> None:
        _check("output", self.output, self.output in OUTPUTS, f"one of {OUTPUTS}")
        _check("attitude_source", self.attitude_source, self.attitude_source in
               ATTITUDE_SOURCES, f"one of {ATTITUDE_SOURCES}")
        _check("arm_order", self.arm_order, self.arm_order is None or self.arm_order in
               ARM_ORDERS, f"one of {ARM_ORDERS}")
        _check("stop_action", self.stop_action, self.stop_action in STOP_ACTIONS,
               f"one of {STOP_ACTIONS}")
        _check("prestream_s", self.prestream_s, _num(self.prestream_s) and
               self.prestream_s >= 1.0, "a number >= 1.0 (PX4 needs a 1 s stream)")
        for key in ("rate_hz", "stale_s", "retry_s", "position_max_age_s", "confirm_timeout_s",
                    "configure_timeout_s", "vehicle_timeout_s", "heartbeat_period_s"):
            v = getattr(self, key)
            _check(key, v, _num(v) and v > 0, "a number > 0")
        _check("rate_tolerance", self.rate_tolerance, _num(self.rate_tolerance) and
               0 < self.rate_tolerance <= 1, "a number in (0, 1]")
        _check("max_attempts", self.max_attempts, isinstance(self.max_attempts, int) and
               not isinstance(self.max_attempts, bool) and self.max_attempts >= 1,
               "an integer >= 1")
        for key, lo in (("target_system", 0), ("source_system", 1), ("source_component", 1)):
            v = getattr(self, key)
            _check(key, v, isinstance(v, int) and not isinstance(v, bool) and lo <= v <= 255,
                   f"an integer {lo}..255")


@dataclass
class _Pending:
    spec: CommandSpec
    kind: str                      # "interval" | "mode" | "arm" | "land"
    message: str = ""              # for "interval": the message name
    attempts: int = 0
    sent_s: float = -math.inf
    accepted_s: float | None = None  # ACCEPTED or IN_PROGRESS: waiting for confirmation
    last_result: int | None = None


@dataclass
class _RateMeter:
    times: deque[float] = field(default_factory=lambda: deque(maxlen=40))

    def add(self, t: float) -> None:
        self.times.append(t)

    def rate_hz(self) -> float:
        if len(self.times) < 5 or self.times[-1] <= self.times[0]:
            return 0.0
        return (len(self.times) - 1) / (self.times[-1] - self.times[0])


class OffboardSession:
    """See the module docstring. Feed every received message to on_message(), answer each
    completed tick with setpoint(), call tick() every loop iteration, send what they return."""

    def __init__(self, profile: VehicleProfile, vehicle: VehicleParams,
                 config: SessionConfig | None = None) -> None:
        self.profile = profile
        self.vehicle = vehicle
        self.config = config = config or SessionConfig()
        if config.output == "actuator" and not profile.supports_actuator_output:
            raise ConfigError("session.output", f"'attitude' ({profile.name} does not accept "
                              "SET_ACTUATOR_CONTROL_TARGET)", config.output)
        self.arm_order = config.arm_order or profile.default_arm_order
        self.assembler = TelemetryAssembler(attitude_source=config.attitude_source,
                                            position_max_age_s=config.position_max_age_s)
        self.state = SessionState.WAIT_VEHICLE
        self.events: list[SessionEvent] = []
        self._popped = 0
        self.failure: str | None = None       # why FAILSTOP was entered
        self.vehicle_id: tuple[int, int] | None = None
        self.vehicle_armed = False
        self.vehicle_in_offboard = False
        self.vehicle_mode = ""
        self.vehicle_in_air: bool | None = None   # from EXTENDED_SYS_STATE, if sent
        self.setpoints_sent = 0
        self._last_hb_rx: float | None = None
        self._next_hb_tx = -math.inf
        self._state_since = 0.0
        self._pending: _Pending | None = None
        self._queue: list[_Pending] = []
        self._meters: dict[str, _RateMeter] = {}
        self._latest: TelemetrySample | None = None
        self._latest_rx = -math.inf
        self._last_usable_rx: float | None = None
        self._answered_seq = -1
        self._prestream_start: tuple[float, float] | None = None  # (now_s, vehicle t_s)
        self._last_setpoint_s = -math.inf
        self._confirmed: set[str] = set()     # "mode" / "arm" reached before ACTIVE
        self._armed_by_us = False

    # ---- public surface ----------------------------------------------------------------
    @property
    def active(self) -> bool:
        return self.state is SessionState.ACTIVE

    @property
    def streaming(self) -> bool:
        return self.state in STREAMING_STATES

    @property
    def done(self) -> bool:
        return self.state in (SessionState.STOPPED, SessionState.FAILSTOP)

    def pop_events(self) -> list[SessionEvent]:
        """Events since the last call (all of them stay in `events`)."""
        new = self.events[self._popped:]
        self._popped = len(self.events)
        return new

    def on_message(self, msg: Any, now_s: float) -> TelemetrySample | None:
        """Every received message. Returns the telemetry tick it completes, if any."""
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            self._on_heartbeat(msg, src, now_s)
            return None
        if src != self.vehicle_id:
            return None
        if kind == "COMMAND_ACK":
            self._on_ack(msg, now_s)
            return None
        if kind == "STATUSTEXT":
            self._event(now_s, EV_STATUSTEXT, f"[{msg.severity}] {msg.text}")
            return None
        if kind == "EXTENDED_SYS_STATE":
            if msg.landed_state in _LANDED_STATES:
                self.vehicle_in_air = msg.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND
            return None
        if self._meters:
            meter = self._meters.get(kind)
            if meter is not None:  # vehicle time: lockstep runs faster than the wall clock
                t = msg.time_boot_ms * 1e-3 if hasattr(msg, "time_boot_ms") \
                    else msg.time_usec * 1e-6
                meter.add(t)
        sample = self.assembler.feed(msg)
        if sample is not None:
            self._latest = sample
            self._latest_rx = now_s
            if sample.usable:
                self._last_usable_rx = now_s
        return sample

    def setpoint(self, cmd: Command, sample: TelemetrySample, now_s: float) -> list[Any]:
        """The setpoint answering `sample` (the latest tick), or [] when nothing may be sent.

        An invalid or non-finite command fail-stops the session.
        """
        if not self.streaming or sample is not self._latest or sample.seq == self._answered_seq:
            return []
        if not sample.usable or now_s - self._latest_rx > self.config.stale_s:
            return []
        vid = self.vehicle_id
        assert vid is not None
        if self.config.output == "attitude":
            msg = attitude_target(cmd, self.vehicle, self.profile, sample.time_boot_ms,
                                  target_system=vid[0], target_component=vid[1])
        else:
            msg = actuator_target(cmd, self.vehicle, self.profile, sample.time_boot_ms * 1000,
                                  target_system=vid[0], target_component=vid[1])
        if msg is None:
            self._failstop(now_s, f"invalid command at vehicle t={sample.t_s:.3f} s "
                           f"(valid={cmd.valid}, thrust_n={cmd.thrust_n!r})")
            return []
        self._answered_seq = sample.seq
        self._last_setpoint_s = now_s
        if self._prestream_start is None:
            self._prestream_start = (now_s, sample.t_s)
        self.setpoints_sent += 1
        if self.state is SessionState.PRESTREAM:
            self._advance(now_s)
        return [msg]

    def tick(self, now_s: float) -> list[Any]:
        """Heartbeat, command (re)sends, timeouts. Call every loop iteration."""
        out: list[Any] = []
        st = self.state
        if st is SessionState.STOPPED:
            return out
        if now_s >= self._next_hb_tx:
            out.append(self._heartbeat())
            self._next_hb_tx = now_s + self.config.heartbeat_period_s
        if st is SessionState.WAIT_VEHICLE or st is SessionState.FAILSTOP:
            return out
        cfg = self.config
        if self._last_hb_rx is not None and now_s - self._last_hb_rx > cfg.vehicle_timeout_s:
            text = f"no vehicle HEARTBEAT for {now_s - self._last_hb_rx:.1f} s"
            self._event(now_s, EV_VEHICLE, text)
            if st is SessionState.STOPPING:
                self._set_state(now_s, SessionState.STOPPED)
            else:
                self._failstop(now_s, text)
            return out
        if st in STREAMING_STATES:
            last = self._last_usable_rx
            if last is None or now_s - last > cfg.stale_s:
                self._failstop(now_s, "telemetry stale: no usable tick for "
                               f"{now_s - (last if last is not None else now_s):.3f} s")
                return out
        elif st is SessionState.CONFIGURE and now_s - self._state_since > cfg.configure_timeout_s:
            self._failstop(now_s, f"no usable telemetry within {cfg.configure_timeout_s:g} s "
                           f"(latest flags: {self._latest_flags()})")
            return out
        self._service_commands(now_s, out)
        self._advance(now_s)
        self._service_commands(now_s, out)  # a request the advance just queued goes out now
        return out

    def stop(self, now_s: float) -> list[Any]:
        """Clean exit: stop streaming; land if configured and the vehicle is armed."""
        st = self.state
        if st in (SessionState.STOPPED, SessionState.STOPPING):
            return []
        self._queue.clear()
        self._pending = None
        if self.config.stop_action == "land" and self.vehicle_armed and (
                st is SessionState.ACTIVE or (self._armed_by_us and st in STREAMING_STATES)):
            self._event(now_s, EV_STOP, "stop requested: streaming stopped, landing")
            self._set_state(now_s, SessionState.STOPPING)
            self._queue.append(_Pending(self.profile.land_command(), "land"))
            out: list[Any] = []
            self._service_commands(now_s, out)
            return out
        self._event(now_s, EV_STOP, "stop requested: streaming stopped")
        self._set_state(now_s, SessionState.STOPPED)
        return []

    @property
    def airborne(self) -> bool:
        """In the air: EXTENDED_SYS_STATE says so or, without it, the vehicle was armed
        before this session armed it (an air start)."""
        if self.vehicle_in_air is not None:
            return self.vehicle_in_air
        return self.vehicle_armed and not self._armed_by_us

    def idle_command(self, sample: TelemetrySample) -> Command:
        """What to stream before ACTIVE: level at the current heading, zero rates and torque,
        and zero thrust on the ground or the hover thrust m g in the air (an air start), so
        neither arming nor the switch to offboard starts with a wound-up controller."""
        yaw = to_euler_zyx(sample.meas.q_wxyz)[2]
        thrust = self.vehicle.hover_thrust_n if self.airborne else 0.0
        return Command(thrust_n=thrust, q_ref_wxyz=from_euler_zyx(0.0, 0.0, yaw), valid=True)

    # ---- internals ---------------------------------------------------------------------
    def _event(self, now_s: float, kind: str, text: str) -> None:
        self.events.append(SessionEvent(now_s, kind, text))

    def _set_state(self, now_s: float, new: SessionState) -> None:
        if new is not self.state:
            self._event(now_s, EV_STATE, f"{self.state} -> {new}")
            self.state = new
            self._state_since = now_s

    def _failstop(self, now_s: float, why: str) -> None:
        if self.state in (SessionState.FAILSTOP, SessionState.STOPPED):
            return
        self.failure = why
        self._queue.clear()
        self._pending = None
        self._event(now_s, EV_FAILSTOP, why)
        self._set_state(now_s, SessionState.FAILSTOP)

    def _latest_flags(self) -> str:
        s = self._latest
        return "no telemetry" if s is None else (",".join(sorted(s.flags)) or "none")

    def _heartbeat(self) -> Any:
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE, 3)

    def _on_heartbeat(self, msg: Any, src: tuple[int, int], now_s: float) -> None:
        if self.vehicle_id is None:
            if not self._is_autopilot(msg, src):
                return
            self.vehicle_id = src
            self._event(now_s, EV_VEHICLE,
                        f"vehicle sysid {src[0]} compid {src[1]}: autopilot {msg.autopilot}, "
                        f"type {msg.type}, mode {self.profile.mode_name(msg.custom_mode)}")
            if msg.autopilot != self.profile.autopilot:
                self._event(now_s, EV_VEHICLE, f"profile {self.profile.name} expects autopilot "
                            f"{self.profile.autopilot}, the vehicle reports {msg.autopilot}")
        elif src != self.vehicle_id:
            return
        self._last_hb_rx = now_s
        armed = self.profile.armed(msg.base_mode)
        in_off = self.profile.in_offboard(msg.custom_mode, msg.base_mode)
        mode = self.profile.mode_name(msg.custom_mode)
        if mode != self.vehicle_mode:
            self._event(now_s, EV_MODE, f"{self.vehicle_mode or '?'} -> {mode}")
        if armed != self.vehicle_armed:
            self._event(now_s, EV_ARMED, "armed" if armed else "disarmed")
        self.vehicle_armed, self.vehicle_in_offboard, self.vehicle_mode = armed, in_off, mode
        st = self.state
        if st is SessionState.WAIT_VEHICLE:
            self._enter_configure(now_s)
        elif st is SessionState.ACTIVE:
            if not in_off:
                self._event(now_s, EV_MODE_DROP, f"vehicle left {self.profile.offboard_mode_name}"
                            f" for {mode}")
                self._failstop(now_s, f"mode drop: {mode}")
            elif not armed:
                self._failstop(now_s, "vehicle disarmed while active")
        elif st is SessionState.REQUEST_MODE or st is SessionState.ARMING:
            if "mode" in self._confirmed and not in_off:
                self._event(now_s, EV_MODE_DROP, f"vehicle left "
                            f"{self.profile.offboard_mode_name} for {mode} before ACTIVE")
                self._failstop(now_s, f"mode drop: {mode}")
            elif "arm" in self._confirmed and not armed:
                self._failstop(now_s, "vehicle disarmed before ACTIVE")
        elif st is SessionState.STOPPING and not in_off:
            self._finish_stop(now_s, f"vehicle in {mode}")
        self._advance(now_s)

    def _is_autopilot(self, msg: Any, src: tuple[int, int]) -> bool:
        t = self.config.target_system
        return (src[1] == self.profile.vehicle_component and (t == 0 or src[0] == t)
                and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                and msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER))

    def _enter_configure(self, now_s: float) -> None:
        self._set_state(now_s, SessionState.CONFIGURE)
        if self.config.request_rates:
            for name in self.profile.telemetry:
                if name in ATTITUDE_SOURCES:
                    name = self.config.attitude_source
                spec = self.profile.message_interval_command(name, self.config.rate_hz)
                self._queue.append(_Pending(spec, "interval", message=name))
                self._meters[name] = _RateMeter()

    def _on_ack(self, msg: Any, now_s: float) -> None:
        p = self._pending
        if p is None or msg.command != p.spec.command:
            return
        ts, tc = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        if (ts and ts != self.config.source_system) or \
                (tc and tc != self.config.source_component):
            return
        result = int(msg.result)
        name = _RESULT_NAMES.get(result, str(result))
        if result != p.last_result:  # PX4 acks some commands twice
            self._event(now_s, EV_COMMAND, f"{p.spec.name}: {name} (attempt {p.attempts})")
        p.last_result = result
        if result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
            if p.accepted_s is None:  # no resend while confirming, up to confirm_timeout_s
                p.accepted_s = now_s
            if result == mavlink.MAV_RESULT_ACCEPTED and p.kind in ("interval", "land"):
                self._resolve(now_s)
        elif result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
            p.sent_s = now_s  # retry after retry_s, if attempts remain
        else:
            self._fail_command(now_s, p, name)

    def _service_commands(self, now_s: float, out: list[Any]) -> None:
        cfg = self.config
        p = self._pending
        if p is None:
            if not self._queue:
                return
            p = self._pending = self._queue.pop(0)
        if p.accepted_s is not None:
            if now_s - p.accepted_s < cfg.confirm_timeout_s:
                return
            due = True  # accepted but never confirmed: unanswered
        else:
            due = now_s - p.sent_s >= cfg.retry_s
        if not due:
            return
        if p.attempts >= cfg.max_attempts:
            self._fail_command(now_s, p, "unanswered" if p.accepted_s is None
                               else "accepted but not confirmed by the HEARTBEAT")
            return
        p.attempts += 1
        p.sent_s = now_s
        p.accepted_s = None
        p.last_result = None
        vid = self.vehicle_id
        assert vid is not None
        out.append(mavlink.MAVLink_command_long_message(
            vid[0], vid[1], p.spec.command, p.attempts - 1, *p.spec.params))
        if p.attempts == 1:
            self._event(now_s, EV_COMMAND, f"{p.spec.name}: sent")

    def _resolve(self, now_s: float) -> None:
        """The pending command is done; the next queued one goes out on the next service."""
        p = self._pending
        self._pending = None
        if p is not None and p.kind == "land":
            self._finish_stop(now_s, "land accepted")

    def _fail_command(self, now_s: float, p: _Pending, why: str) -> None:
        self._event(now_s, EV_COMMAND, f"{p.spec.name}: {why} after {p.attempts} attempt(s)")
        self._pending = None
        if p.kind == "interval":
            return  # not fatal: the rate check below reports what actually arrives
        if p.kind == "land":
            self._finish_stop(now_s, f"land {why}")
            return
        self._failstop(now_s, f"{p.spec.name} {why}")

    def _finish_stop(self, now_s: float, why: str) -> None:
        if self.state is SessionState.STOPPING:
            self._pending = None
            self._event(now_s, EV_STOP, why)
            self._set_state(now_s, SessionState.STOPPED)

    def _advance(self, now_s: float) -> None:
        """Move forward when the current state's goal is met."""
        st = self.state
        cfg = self.config
        if st is SessionState.CONFIGURE:
            p = self._pending
            if p is not None and p.kind == "interval":
                meter = self._meters.get(p.message)
                if meter is not None and \
                        meter.rate_hz() >= cfg.rate_tolerance * cfg.rate_hz:
                    self._event(now_s, EV_COMMAND, f"{p.spec.name}: arriving at rate")
                    self._resolve(now_s)
            if self._pending is not None or self._queue:
                return
            last = self._last_usable_rx
            if last is None or now_s - last > cfg.stale_s:
                return
            self._set_state(now_s, SessionState.PRESTREAM)
        elif st is SessionState.PRESTREAM:
            start = self._prestream_start
            latest = self._latest
            if start is None or latest is None or now_s - self._last_setpoint_s > _STREAM_GAP_S:
                return
            if now_s - start[0] >= cfg.prestream_s and latest.t_s - start[1] >= cfg.prestream_s:
                self._report_rates(now_s)
                self._next_step(now_s)
        elif st is SessionState.REQUEST_MODE:
            if self.vehicle_in_offboard:
                self._command_done(now_s, "mode")
                self._next_step(now_s)
        elif st is SessionState.ARMING:
            if self.vehicle_armed:
                self._command_done(now_s, "arm")
                self._next_step(now_s)

    def _report_rates(self, now_s: float) -> None:
        """After the pre-stream (>= 1 s of samples): report messages below the requested rate."""
        cfg = self.config
        for name, meter in self._meters.items():
            rate = meter.rate_hz()
            if rate < cfg.rate_tolerance * cfg.rate_hz:
                self._event(now_s, EV_TELEMETRY, f"{name} at {rate:.0f} Hz (vehicle time), "
                            f"requested {cfg.rate_hz:g} Hz")
        self._meters.clear()

    def _command_done(self, now_s: float, kind: str) -> None:
        if self._pending is not None and self._pending.kind == kind:
            self._event(now_s, EV_COMMAND, f"{self._pending.spec.name}: confirmed by HEARTBEAT")
            self._pending = None

    def _next_step(self, now_s: float) -> None:
        """From PRESTREAM / REQUEST_MODE / ARMING to whatever is still missing."""
        steps = ("mode", "arm") if self.arm_order == "mode_then_arm" else ("arm", "mode")
        for step in steps:
            if step == "mode" and not self.vehicle_in_offboard:
                if self.state is not SessionState.REQUEST_MODE:
                    self._set_state(now_s, SessionState.REQUEST_MODE)
                    self._queue.append(_Pending(self.profile.set_offboard_command(), "mode"))
                return
            if step == "arm" and not self.vehicle_armed:
                if self.state is not SessionState.ARMING:
                    self._set_state(now_s, SessionState.ARMING)
                    self._queue.append(_Pending(self.profile.arm_command(True), "arm"))
                    self._armed_by_us = True
                return
            self._confirmed.add(step)
        self._set_state(now_s, SessionState.ACTIVE)
