"""The offboard session: from first contact to streaming setpoints in offboard mode, and out.

A state machine that does no I/O and reads no clock: every method takes `now_s` (a monotonic
time in seconds) and returns the messages to send, so the runner drives it from its loop and
tests drive it with scripted vehicle messages and fake time.

    WAIT_VEHICLE -> CONFIGURE -> PRESTREAM -> REQUEST_MODE <-> ARMING -> ACTIVE
                                                     any -> FAILSTOP | STOPPING -> STOPPED

Its rules, state by state, are in docs/design.md §9 (and the stacks' differences in
profiles.py): one HEARTBEAT a second; telemetry asked at `rate_hz` in CONFIGURE, with the
profile's setpoint parameters checked (param_check.py); a >= 1 s stream before the mode
request; mode and arm confirmed by HEARTBEAT only, commands resent and bounded
(commands.py); the profile's arming delay waited out before ACTIVE; only the latest fresh
tick answered, once; fail-stop on stale or slow telemetry, a long round trip, an invalid
command, a lost HEARTBEAT, a refused request, a mode drop or a disarm (and a LAND where the
stack only hovers when the stream stops); stop() lands and waits for touchdown and disarm."""

from __future__ import annotations

import math
from collections import deque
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
from ude_offboard.link.commands import AckOutcome, CommandKind, CommandQueue, PendingCommand
from ude_offboard.link.connection import mavlink
from ude_offboard.link.landing import LandingWatch
from ude_offboard.link.link_health import RateMeter, RoundTrip, slow_messages
from ude_offboard.link.param_check import ParamCheck
from ude_offboard.link.profiles import Output, VehicleProfile
from ude_offboard.link.session_config import SessionConfig
from ude_offboard.link.session_events import (
    EV_ARMED,
    EV_COMMAND,
    EV_FAILSTOP,
    EV_MODE,
    EV_MODE_DROP,
    EV_STATE,
    EV_STATUSTEXT,
    EV_STOP,
    EV_TELEMETRY,
    EV_VEHICLE,
    FAULT_EVENTS,
    STREAMING_STATES,
    EventKind,
    SessionEvent,
    SessionState,
)

__all__ = ["FAULT_EVENTS", "EventKind", "OffboardSession", "SessionConfig", "SessionEvent",
           "SessionState"]


_LANDED_STATES = (mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR,
                  mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_LANDING)
PX4_WITHOUT_ACTUATOR_TARGET = (1, 14, 0)  # PX4 dropped SET_ACTUATOR_CONTROL_TARGET here
_STREAM_GAP_S = 0.5  # PX4 wants > 2 Hz: a longer gap does not count as streaming


class OffboardSession:
    """See the module docstring. Feed every received message to on_message(), answer each
    completed tick with setpoint(), call tick() every loop iteration, send what they return."""

    def __init__(self, profile: VehicleProfile, vehicle: VehicleParams,
                 config: SessionConfig | None = None) -> None:
        self.profile = profile
        self.vehicle = vehicle
        self.config = config = config or SessionConfig()
        if config.output == Output.ACTUATOR and not profile.supports_actuator_output:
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
        self.vehicle_landed_state = 0             # its MAV_LANDED_STATE (0: none heard)
        self.setpoints_sent = 0
        self._last_hb_rx: float | None = None
        self._next_hb_tx = -math.inf
        self._state_since = 0.0
        self.commands = CommandQueue(config.retry_s, config.max_attempts,
                                     config.confirm_timeout_s, config.source_system,
                                     config.source_component)
        self._meters: dict[str, RateMeter] = {}
        self._latest: TelemetrySample | None = None
        self._latest_rx = -math.inf
        self._last_usable_rx: float | None = None  # the last new tick (vehicle time moved)
        self._tick_times: deque[float] = deque()  # session times of the new ticks, one window
        self._streaming_since: float | None = None
        self.round_trip = RoundTrip(config.timesync_period_s)
        self.new_ticks = 0
        self.ignored_messages = 0                 # from systems other than the vehicle
        self.vehicle_version: tuple[int, int, int] | None = None  # AUTOPILOT_VERSION
        self.landing = LandingWatch(config.land_timeout_s)  # after our stop (landing.py)
        self._answered_seq = -1
        self._prestream_start: tuple[float, float] | None = None  # (now_s, vehicle t_s)
        self._last_setpoint_s = -math.inf
        self._confirmed: set[str] = set()     # "mode" / "arm" reached before ACTIVE
        self._armed_by_us = False
        self.param_check: ParamCheck | None = None
        self._armed_at_t: float | None = None  # vehicle time of our confirmed arm
        self._delay_reported = False
        self.arming_delay_s = (profile.arming_delay_s if config.arming_delay_s is None
                               else config.arming_delay_s)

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
            self.ignored_messages += 1  # another system: it cannot change anything here
            return None
        if kind == "COMMAND_ACK":
            self._on_ack(msg, now_s)
            return None
        if kind == "STATUSTEXT":
            self._event(now_s, EV_STATUSTEXT, f"[{msg.severity}] {msg.text}")
            return None
        if kind == "AUTOPILOT_VERSION":
            self._on_version(msg, now_s)
            return None
        if kind == "PARAM_VALUE":
            if self.param_check is not None:
                self.param_check.on_value(msg)
            return None
        if kind == "EXTENDED_SYS_STATE":
            if msg.landed_state in _LANDED_STATES:
                self.vehicle_in_air = msg.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND
                self.vehicle_landed_state = int(msg.landed_state)
            return None
        if self._meters:
            meter = self._meters.get(kind)
            if meter is not None:  # vehicle time: lockstep runs faster than the wall clock
                t = msg.time_boot_ms * 1e-3 if hasattr(msg, "time_boot_ms") \
                    else msg.time_usec * 1e-6
                meter.add(t)
        if kind == "TIMESYNC":
            self.round_trip.on_timesync(msg, now_s)
            return None
        sample = self.assembler.feed(msg)
        if sample is not None:
            self._latest = sample
            self._latest_rx = now_s
            if sample.new_tick:
                # Only a tick whose vehicle time advanced counts as fresh: repeats of a frozen
                # clock are not telemetry.
                self._last_usable_rx = now_s
                self.new_ticks += 1
                self._tick_times.append(now_s)
                self.tick_rate_hz(now_s)  # drops the ticks older than the window
        return sample

    def tick_rate_hz(self, now_s: float) -> float:
        """New telemetry ticks per second over the last rate_window_s (session clock)."""
        times, since = self._tick_times, now_s - self.config.rate_window_s
        while times and times[0] < since:  # sorted: the session clock never runs back
            times.popleft()
        return len(times) / self.config.rate_window_s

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
        if self.config.output == Output.ATTITUDE:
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
            out.append(self.heartbeat())
            self._next_hb_tx = now_s + self.config.heartbeat_period_s
        if st is SessionState.WAIT_VEHICLE or st is SessionState.FAILSTOP:
            return out
        cfg = self.config
        if self._last_hb_rx is not None and now_s - self._last_hb_rx > cfg.vehicle_timeout_s:
            text = f"no vehicle HEARTBEAT for {now_s - self._last_hb_rx:.1f} s"
            self._event(now_s, EV_VEHICLE, text)
            if st is SessionState.STOPPING:
                self._finish_stop(now_s, self.landing.fail(text))
            else:
                self._failstop(now_s, text)
            return out
        if st is SessionState.STOPPING and self.landing.started:
            events, end = self.landing.update(now_s, self.vehicle_landed_state,
                                              self.vehicle_armed)
            for text in events:
                self._event(now_s, EV_STOP, text)
            if end is not None:
                self._finish_stop(now_s, end)
            return out
        if st in STREAMING_STATES:
            if st is SessionState.PRESTREAM and (s := self._latest) is not None and s.new_tick:
                out += self.setpoint(self.idle_command(s), s, now_s)  # it brought PRESTREAM (§9)
            last = self._last_usable_rx
            if last is None or now_s - last > cfg.stale_s:
                self._failstop(now_s, "telemetry stale: no new tick (vehicle time advancing) "
                               f"for {now_s - (last if last is not None else now_s):.3f} s")
                return out
            if self._streaming_since is None:
                self._streaming_since = now_s
            rate = self.tick_rate_hz(now_s)
            if now_s - self._streaming_since >= cfg.rate_window_s and rate < cfg.min_rate_hz:
                self._failstop(now_s, f"telemetry at {rate:.1f} Hz over the last "
                               f"{cfg.rate_window_s:g} s, below the minimum "
                               f"{cfg.min_rate_hz:g} Hz")
                return out
            rtt = self.round_trip.rtt_s
            if rtt is not None and rtt > cfg.max_rtt_s:
                self._failstop(now_s, f"round trip {rtt * 1e3:.0f} ms (TIMESYNC) over "
                               f"the bound {cfg.max_rtt_s * 1e3:.0f} ms")
                return out
            ts = self.round_trip.request(now_s)
            if ts is not None:
                out.append(ts)
        elif st is SessionState.CONFIGURE and now_s - self._state_since > cfg.configure_timeout_s:
            self._failstop(now_s, f"no usable telemetry within {cfg.configure_timeout_s:g} s "
                           f"(latest flags: {self._latest_flags()})")
            return out
        self._service_commands(now_s, out)
        if st is SessionState.CONFIGURE and self.param_check is not None:
            assert self.vehicle_id is not None
            out += self.param_check.messages(now_s, self.vehicle_id)
        self._advance(now_s)
        self._service_commands(now_s, out)  # a request the advance just queued goes out now
        return out

    def abort(self, now_s: float, why: str) -> list[Any]:
        """A fault that the vehicle must not be left to sort out on its own (a geofence
        breach): a fail-stop (`failure` set, reported as such) that also lands."""
        if self.done:
            return []
        self.failure = why
        self._event(now_s, EV_FAILSTOP, why)
        return self.stop(now_s)

    def stop(self, now_s: float) -> list[Any]:
        """Clean exit: stop streaming; land if configured and the vehicle is armed."""
        st = self.state
        if st in (SessionState.STOPPED, SessionState.STOPPING):
            return []
        self.commands.clear()
        if self.config.stop_action == "land" and self.vehicle_armed and (
                st is SessionState.ACTIVE or (self._armed_by_us and st in STREAMING_STATES)):
            self._event(now_s, EV_STOP, "stop requested: streaming stopped, landing")
            self._set_state(now_s, SessionState.STOPPING)
            self.commands.push(self.profile.land_command(), CommandKind.LAND)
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
        """What to stream before ACTIVE: level at the current heading, no rates or torque, no
        thrust on the ground or m g in the air: arming and offboard start unwound."""
        yaw = to_euler_zyx(sample.meas.q_wxyz)[2]
        thrust = self.vehicle.hover_thrust_n if self.airborne else 0.0
        return Command(thrust_n=thrust, q_m_wxyz=from_euler_zyx(0.0, 0.0, yaw), valid=True)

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
        self.commands.clear()
        self._event(now_s, EV_FAILSTOP, why)
        # Only while the vehicle is still in our mode: after a mode drop the pilot (or the
        # stack's failsafe) owns it.
        if self.profile.failstop_lands and self.vehicle_armed and self.vehicle_in_offboard \
                and self.state is not SessionState.STOPPING:
            self._event(now_s, EV_STOP, f"{self.profile.name} hovers armed when the stream "
                        "stops: landing")
            self._set_state(now_s, SessionState.STOPPING)
            self.commands.push(self.profile.land_command(), CommandKind.LAND)
            return
        self._set_state(now_s, SessionState.FAILSTOP)

    def _latest_flags(self) -> str:
        s = self._latest
        return "no telemetry" if s is None else (",".join(sorted(s.flags)) or "none")

    def heartbeat(self) -> Any:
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
            self.ignored_messages += 1
            return
        self._last_hb_rx = now_s
        armed = self.profile.armed(msg.base_mode)
        in_off = self.profile.in_offboard(msg.custom_mode, msg.base_mode)
        mode = self.profile.mode_name(msg.custom_mode)
        if mode != self.vehicle_mode:
            self._event(now_s, EV_MODE, f"{self.vehicle_mode or '?'} -> {mode}")
        if armed != self.vehicle_armed:
            self._event(now_s, EV_ARMED, "armed" if armed else "disarmed")
            if armed and self._armed_by_us and self._latest is not None and \
                    self._armed_at_t is None:
                self._armed_at_t = self._latest.t_s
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
        elif st is SessionState.STOPPING and not in_off and not self.landing.started:
            self._landing(now_s, f"vehicle in {mode}")
        self._advance(now_s)

    def _is_autopilot(self, msg: Any, src: tuple[int, int]) -> bool:
        t = self.config.target_system
        return (src[1] == self.profile.vehicle_component and (t == 0 or src[0] == t)
                and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                and msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER))

    def _enter_configure(self, now_s: float) -> None:
        self._set_state(now_s, SessionState.CONFIGURE)
        # The flight stack's version first: PX4 >= 1.14 ignores SET_ACTUATOR_CONTROL_TARGET,
        # and the actuator path must be refused before arming, with the reason.
        self.commands.push(self.profile.message_request_command("AUTOPILOT_VERSION"),
                           CommandKind.REQUEST, message="AUTOPILOT_VERSION")
        if self.config.request_rates:
            for name in self.profile.telemetry:
                if name in ATTITUDE_SOURCES:
                    name = self.config.attitude_source
                spec = self.profile.message_interval_command(name, self.config.rate_hz)
                self.commands.push(spec, CommandKind.INTERVAL, message=name)
                self._meters[name] = RateMeter()
        rules = self.profile.attitude_param_rules
        if rules and self.config.output == Output.ATTITUDE:
            self.param_check = ParamCheck(rules, self.config.set_params, self.config.retry_s,
                                          self.config.max_attempts)

    def _on_version(self, msg: Any, now_s: float) -> None:
        v = int(msg.flight_sw_version)
        self.vehicle_version = ((v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF)
        text = ".".join(str(x) for x in self.vehicle_version)
        if self.commands.finish(CommandKind.REQUEST) is not None or self.state in (
                SessionState.CONFIGURE, SessionState.PRESTREAM):
            self._event(now_s, EV_VEHICLE, f"flight stack version {text}")
        if (self.config.output == Output.ACTUATOR and self.profile.name == "px4"
                and self.vehicle_version >= PX4_WITHOUT_ACTUATOR_TARGET
                and self.state not in (SessionState.FAILSTOP, SessionState.STOPPED)):
            self._failstop(now_s, f"PX4 {text} ignores SET_ACTUATOR_CONTROL_TARGET (removed in "
                           "v1.14): fly with --output attitude")

    def _on_ack(self, msg: Any, now_s: float) -> None:
        ack = self.commands.on_ack(msg, now_s)
        if ack is None:
            return
        p = ack.command
        if ack.new_result:
            self._event(now_s, EV_COMMAND, f"{p.spec.name}: {ack.result_name} "
                        f"(attempt {p.attempts})")
        if (p.kind == CommandKind.ARM and ack.outcome is AckOutcome.WAITING
                and self._armed_at_t is None and self._latest is not None):
            self._armed_at_t = self._latest.t_s  # the stack's arming delay counts from here
        if ack.outcome is AckOutcome.DONE:
            self._resolve(now_s)
        elif ack.outcome is AckOutcome.FAILED:
            self._fail_command(now_s, p, ack.result_name)

    def _service_commands(self, now_s: float, out: list[Any]) -> None:
        if not self.commands.busy:
            return
        vid = self.vehicle_id
        assert vid is not None
        done = self.commands.service(now_s, vid)
        if done.failed is not None:
            self._fail_command(now_s, done.failed, done.why)
        elif done.sent is not None:
            out.append(done.sent)
            if done.first_attempt:
                self._event(now_s, EV_COMMAND, f"{self.commands.pending.spec.name}: sent")

    def _resolve(self, now_s: float) -> None:
        """The pending command is done; the next queued one goes out on the next service."""
        p = self.commands.finish()
        if p is not None and p.kind == CommandKind.LAND and not self.landing.started:
            self._landing(now_s, "land accepted")

    def _fail_command(self, now_s: float, p: PendingCommand, why: str) -> None:
        self._event(now_s, EV_COMMAND, f"{p.spec.name}: {why} after {p.attempts} attempt(s)")
        if p.kind in (CommandKind.INTERVAL, CommandKind.REQUEST):
            return  # not fatal: the rate check reports what arrives; a version is optional
        if p.kind == CommandKind.LAND:
            if not self.landing.started:
                self._finish_stop(now_s, self.landing.fail(f"land {why}"))
            return
        self._failstop(now_s, f"{p.spec.name} {why}")

    def _landing(self, now_s: float, why: str) -> None:
        """The vehicle is landing on our stop: wait (bounded) for touchdown and disarm."""
        self.commands.clear()
        self.landing.start(now_s)
        self._event(now_s, EV_STOP, f"{why}: waiting for touchdown and disarm")

    def _finish_stop(self, now_s: float, why: str) -> None:
        if self.state is SessionState.STOPPING:
            self.commands.clear()
            self._event(now_s, EV_STOP, why)
            self._set_state(now_s, SessionState.STOPPED)

    def _advance(self, now_s: float) -> None:
        """Move forward when the current state's goal is met."""
        st = self.state
        cfg = self.config
        if st is SessionState.CONFIGURE:
            p = self.commands.pending
            if p is not None and p.kind == CommandKind.INTERVAL:
                meter = self._meters.get(p.message)
                if meter is not None and \
                        meter.rate_hz() >= cfg.rate_tolerance * cfg.rate_hz:
                    self._event(now_s, EV_COMMAND, f"{p.spec.name}: arriving at rate")
                    self._resolve(now_s)
            if self.commands.busy or not self._params_ready(now_s):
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
                for text in slow_messages(self._meters, cfg.rate_hz, cfg.rate_tolerance):
                    self._event(now_s, EV_TELEMETRY, text)  # after >= 1 s of samples
                self._meters.clear()
                self._next_step(now_s)
        elif st is SessionState.REQUEST_MODE:
            if self.vehicle_in_offboard:
                self._command_done(now_s, CommandKind.MODE)
                self._next_step(now_s)
        elif st is SessionState.ARMING:
            if self.vehicle_armed:
                self._command_done(now_s, CommandKind.ARM)
                self._next_step(now_s)

    def _command_done(self, now_s: float, kind: CommandKind) -> None:
        p = self.commands.finish(kind)
        if p is not None:
            self._event(now_s, EV_COMMAND, f"{p.spec.name}: confirmed by HEARTBEAT")

    def _next_step(self, now_s: float) -> None:
        """From PRESTREAM / REQUEST_MODE / ARMING to whatever is still missing."""
        steps = ("mode", "arm") if self.arm_order == "mode_then_arm" else ("arm", "mode")
        for step in steps:
            if step == "mode" and not self.vehicle_in_offboard:
                if self.state is not SessionState.REQUEST_MODE:
                    self._set_state(now_s, SessionState.REQUEST_MODE)
                    self.commands.push(self.profile.set_offboard_command(), CommandKind.MODE)
                return
            if step == "arm" and not self.vehicle_armed:
                if self.state is not SessionState.ARMING:
                    self._set_state(now_s, SessionState.ARMING)
                    self.commands.push(self.profile.arm_command(True), CommandKind.ARM)
                    self._armed_by_us = True
                return
            self._confirmed.add(step)
        if self._in_arming_delay(now_s):
            return
        self._set_state(now_s, SessionState.ACTIVE)

    def _params_ready(self, now_s: float) -> bool:
        pc = self.param_check
        if pc is None or not pc.done or pc.failure is not None:
            if pc is not None and pc.failure is not None:
                self._failstop(now_s, f"refused before arming: {pc.failure}")
            return pc is None
        checked = ", ".join(f"{n} = {v:g}" for n, v in sorted(pc.values.items()))
        changed = f" (set: {'; '.join(pc.changed)})" if pc.changed else ""
        self._event(now_s, EV_VEHICLE, f"setpoint parameters: {checked}{changed}")
        self.param_check = None
        return True

    def _in_arming_delay(self, now_s: float) -> bool:
        """Our arm is confirmed but the motors still idle: keep streaming the idle setpoint."""
        t0, latest = self._armed_at_t, self._latest
        if t0 is None or self.arming_delay_s <= 0 or latest is None:
            return False
        if latest.t_s - t0 < self.arming_delay_s:
            if not self._delay_reported:
                self._delay_reported = True
                self._event(now_s, EV_STATE, f"arming delay: motors idle for "
                            f"{self.arming_delay_s:g} s, the mission starts after it")
            return True
        self._armed_at_t = None
        return False
