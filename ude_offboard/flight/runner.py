"""The control loop: one control step per telemetry tick, and `fly()` around it.

One control step per telemetry tick (200 Hz on the Mambo): the session assembles a
`TelemetrySample` from the vehicle's messages, the mission gives the reference at the
vehicle's time, the cascade computes the command and the session turns it into a
setpoint (or refuses to: fail-stop). Every frame both ways, the controller state, the
poses and the session's events go to the MCAP log.

Time: the mission clock is the vehicle's clock (`TelemetrySample.t_s`) from the moment
the session became ACTIVE (armed and in OFFBOARD): references never depend on the wall
clock. Wall time (`time.monotonic`) only drives the session's heartbeats, retries and
staleness checks, unless the session runs on the vehicle's clock (`SessionClock.VEHICLE`,
lockstep simulation). The cascade is reset when the session becomes ACTIVE, so nothing
integrates while the vehicle sits on the ground.

`/ude/state` records (one per control step; analysis/report.py reads them):
  t_s, t_mission_s, active, stage, stage_name, valid, sent, latency_s (receive of the
  tick-completing frame to send of the setpoint), pos_ned_m, vel_ned_m_s, q_wxyz,
  omega_frd_rad_s, accel_frd_m_s2, pos_ref_ned_m, vel_ref_ned_m_s, yaw_ref_rad,
  q_r_wxyz, q_m_wxyz, omega_m_frd_rad_s, thrust_n, torque_frd_nm, controller (Cascade.state).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from ude_offboard.config import key_fingerprint, read_signing_key, resolve_params
from ude_offboard.control import Cascade, Command, Measurement
from ude_offboard.control.params import ControllerParams
from ude_offboard.errors import ConfigError
from ude_offboard.flight.event_levels import event_level
from ude_offboard.flight.planned_path import planned_path
from ude_offboard.flight.spec import (
    FlightSpec,
    build_mission,
    control_step,
    log_metadata,
    mission_abort,
    mission_origin,
    start_mission,
)
from ude_offboard.flight.status_line import StatusLine, format_times
from ude_offboard.flight.verdict import (
    VERDICT_EVENT,
    Verdict,
    VerdictRules,
    VerdictTracker,
)
from ude_offboard.link import Link, OffboardSession, SessionConfig, get_profile
from ude_offboard.link.connection import parse_connection
from ude_offboard.link.serial_budget import check_serial_budget
from ude_offboard.link.session_events import EventKind, SessionState
from ude_offboard.log import FlightLogWriter

SILENT_LINK_S = 10.0  # the link went silent for this long (wall clock): give up
MAX_CLOCK_LEAP_S = 5.0  # a vehicle timestamp further ahead than this is not believed
STOP_HANDSHAKE_S = 2.0  # after Ctrl-C: how long to finish the stop handshake
_ZERO3 = (0.0, 0.0, 0.0)


class SessionClock(StrEnum):
    WALL = "wall"  # real vehicles: the session's timeouts run on the wall clock
    VEHICLE = "vehicle"  # lockstep simulation: the latest vehicle time received


@dataclass
class FlightResult:
    log_path: str | None
    steps: int = 0
    active_steps: int = 0
    invalid_steps: int = 0
    unusable_samples: int = 0
    vehicle_seen: bool = False  # any telemetry tick arrived (False: a link problem)
    events: list[dict] = field(default_factory=list)
    completed: bool = False
    stopped_cleanly: bool = False  # the session ended STOPPED (not fail-stopped)
    reason: str = ""
    verdict: Verdict | None = None  # set when run() returns
    round_trip_s: float | None = None  # the last TIMESYNC round trip (None: no answer)

    @property
    def passed(self) -> bool:
        return self.verdict is not None and self.verdict.passed


class Runner:
    """Fly one mission over an open Link; `run()` returns when done, failed or stopped."""

    def __init__(self, spec: FlightSpec, params: ControllerParams, link: Link,
                 log: FlightLogWriter | None = None,
                 status: Callable[[str], None] | None = None,
                 session_clock: SessionClock = SessionClock.WALL,
                 external_events: Callable[[], list[tuple[float, str, str]]] | None = None
                 ) -> None:
        self.session_clock = SessionClock(session_clock)
        # Asked at every frame (the log's clock): a bool, not an enum comparison.
        self._on_vehicle_clock = self.session_clock == SessionClock.VEHICLE
        # Events seen outside the link, polled every loop (the simulated vehicle's touchdowns).
        self.external_events = external_events
        self._vehicle_t_s = 0.0
        self._log_unchecked = True  # the log is flushed once, before the vehicle arms
        # (ticks received, link frames sent) when the session began STOPPING (lockstep answers)
        self._landing_base: tuple[int, int] | None = None
        self.spec = spec
        self.params = params
        self.link = link
        self.log = log
        self.status = status
        self.cascade = Cascade(params)
        self.mission, self.plan_s = build_mission(spec, params)
        self.session = OffboardSession(
            get_profile(spec.profile), params.vehicle,
            SessionConfig(output=spec.output, rate_hz=spec.rate_hz, stale_s=spec.stale_s,
                          min_rate_hz=spec.min_rate_hz, max_rtt_s=spec.max_rtt_s,
                          arm_order=spec.arm_order, target_system=spec.vehicle_sysid,
                          set_params=spec.set_params, arming_delay_s=spec.arming_delay_s),
        )
        self.stop_requested = threading.Event()
        self.result = FlightResult(log_path=spec.log_path)
        self._rx_ns: dict[int, int] = {}
        self._t_active: float | None = None
        self._t_last_step = 0.0
        self._last_status = 0.0
        self._sent_times: deque[float] = deque(maxlen=400)
        self._rx_frames: deque[tuple[int, bytes, Any]] = deque()  # received, not yet logged
        self.verdict = VerdictTracker(VerdictRules(max_error_m=spec.max_error_m))
        self._log_base_ns = time.time_ns()
        link.hook = self._on_frame
        link.clock_ns = self.log_time_ns

    # -- logging -------------------------------------------------------------------
    def log_time_ns(self) -> int:
        """The log's clock: wall time against real vehicles; in lockstep simulation the
        vehicle's time (from the wall time at the start), so a log's time span is the
        simulated flight's, however fast it ran."""
        if self._on_vehicle_clock:
            return self._log_base_ns + round(self._vehicle_t_s * 1e9)
        return time.time_ns()

    def _on_frame(self, direction: str, t_ns: int, raw: bytes, msg: Any) -> None:
        if direction == "rx" and msg is not None:
            self._rx_ns[id(msg)] = time.time_ns()  # for the receive-to-send latency
            if self.log is not None:
                # Logged when the loop takes the message (_log_received): a batch's frames
                # after the flight's end are not part of it, however many a busy machine
                # let pile up, and the log holds one record per telemetry tick it holds.
                self._rx_frames.append((t_ns, raw, msg))
                return
        if self.log is not None:
            self.log.write_frame(direction, t_ns, raw, msg)

    def _log_received(self, upto: Any = None) -> None:
        """Log the received frames up to the one of `upto` (all of them with None).

        Without their messages: a received message is its frame decoded, and the background
        writer's child decodes the frame again, off this thread (reading and sending the
        messages' fields cost this thread ~8 us a tick, docs/design.md §6)."""
        frames, log = self._rx_frames, self.log
        while frames and log is not None:
            t_ns, raw, msg = frames.popleft()
            log.write_frame("rx", t_ns, raw)
            if msg is upto:
                return

    def _events(self) -> None:
        for ev in self.session.pop_events():
            self._event(ev.t_s, ev.kind, ev.text)

    def _event(self, t_s: float, kind: str, text: str) -> None:
        rec = {"t_s": t_s, "kind": kind, "text": text}
        self.result.events.append(rec)
        self.verdict.on_event(rec, active=self._t_active is not None)
        if self.log is not None:
            self.log.write_event(self.log_time_ns(), kind, text, level=event_level(kind, text),
                                 t_s=t_s)
        if self.status is not None:
            t_m = self._mission_time(self._vehicle_t_s)
            self.status(StatusLine(
                f"{format_times(t_m, self._vehicle_t_s)}  [{kind}] {text}", event=kind,
                t_s=self._vehicle_t_s, t_mission_s=t_m, plan_s=self.plan_s,
                stage=self._stage_name()))

    def _mission_time(self, t_s: float) -> float | None:
        return None if self._t_active is None else t_s - self._t_active

    def _stage_name(self) -> str:
        active = self._t_active is not None and self.session.active
        return self.mission.stage_name if active else self.session.state.name

    def _lock_peer(self, heartbeat: Any, now: float) -> None:
        """The vehicle is found: from now on only its address is heard and written to."""
        addr = self.link.source_address(heartbeat)
        if addr is not None:
            self.link.lock_peer(addr)
            self._event(now, EventKind.VEHICLE, f"locked to the vehicle at {addr[0]}:{addr[1]}")

    def _link_summary(self) -> None:
        c = self.link.counters
        s = self.session
        steps = self.result.active_steps
        span = (self._t_last_step - self._t_active) if self._t_active is not None else 0.0
        rate = f"{(steps - 1) / span:.1f} Hz" if steps > 1 and span > 0 else "-"
        rtt = self.result.round_trip_s = s.round_trip.rtt_s
        sg = self.link.signing_counters
        signing = (f"; signing: {sg['good']} good, {sg['bad_signature']} bad signatures, "
                   f"{sg['rejected']} unsigned or replayed rejected") if self.link.signed else ""
        self._event(self._vehicle_t_s, EventKind.TELEMETRY,
                    f"control loop: {steps} controlled steps at {rate} (vehicle time); "
                    f"dropped {c.rx_foreign} datagrams from other addresses, ignored "
                    f"{s.ignored_messages} messages from other systems, {c.rx_bad} bad frames"
                    + (f"; last round trip {rtt * 1e3:.1f} ms" if rtt is not None
                       else "; no TIMESYNC answer") + signing)

    def finish(self) -> FlightResult:
        """The verdict, into the result and the log (an event and a metadata record)."""
        self._link_summary()
        if self.session.landing.unconfirmed:
            self.verdict.fail(f"landing not confirmed: {self.session.landing.unconfirmed}")
        res = self.result
        finished = res.completed or (self.stop_requested.is_set() and res.stopped_cleanly
                                     and res.reason in ("stopped", "interrupted"))
        v = self.verdict.verdict(finished, why_not=res.reason or "the flight did not finish")
        res.verdict = v
        self._event(self._vehicle_t_s, VERDICT_EVENT, v.line())
        if self.log is not None:
            self.log.write_json_metadata(VERDICT_EVENT, v.as_dict())
        return res

    # -- the loop ------------------------------------------------------------------
    def run(self) -> FlightResult:
        """Until the session is done. The session's clock is the wall clock, or with
        `session_clock="vehicle"` the latest vehicle time received (lockstep simulation:
        then the run does not depend on how fast this machine is, and a seed fixes it).
        Either way the wall clock bounds the set-up and a silent link."""
        wall = time.monotonic()
        setup_deadline = wall + self.spec.setup_timeout_s
        last_rx = wall
        stopping_since: float | None = None
        while True:
            wall = time.monotonic()
            if self.stop_requested.is_set() and stopping_since is None:
                stopping_since = wall
                self.result.reason = self.result.reason or "stopped"
                self._send(self.session.stop(self._now(wall)))
            msgs = self.link.recv(timeout_s=0.02)
            wall = time.monotonic()
            if msgs:
                last_rx = wall
            for msg in msgs:
                self._log_received(msg)
                self._advance_vehicle_clock(msg)
                now = self._now(wall)
                known = self.session.vehicle_id is not None
                sample = self.session.on_message(msg, now)
                if not known and self.session.vehicle_id is not None:
                    self._lock_peer(msg, now)
                if sample is not None:
                    self._step(sample, msg, now)
                if self.session.done:
                    break  # what came after the end is not part of the flight
            if self.session.done:
                self._rx_frames.clear()
            self._log_received()
            if self.session.vehicle_id is not None:
                self.result.vehicle_seen = True
            self._send(self.session.tick(self._now(time.monotonic())))
            if self._on_vehicle_clock and self.session.state is SessionState.STOPPING:
                self._answer_landing_ticks()
            if self._log_unchecked and self.session.state is SessionState.ARMING:
                # A log that cannot be written (a full disk) stops the flight before the
                # vehicle arms: when flush returns, all given so far is in the file.
                self._log_unchecked = False
                if self.log is not None:
                    self.log.flush()
            self._events()
            if self.external_events is not None:
                for t_s, kind, text in self.external_events():
                    if not self.stop_requested.is_set():  # a landing after the stop is planned
                        self._event(t_s, kind, text)
            self._rx_ns.clear()
            if self.session.done:
                break
            if stopping_since is None and self._t_active is None and wall > setup_deadline:
                self.result.reason = (
                    f"vehicle not active after {self.spec.setup_timeout_s:g} s"
                    if self.result.vehicle_seen else
                    f"no vehicle heard on {self.spec.connect} in {self.spec.setup_timeout_s:g} s")
                self.stop_requested.set()
            if stopping_since is not None and not self.result.vehicle_seen:
                break  # nobody to tell
            if self.result.vehicle_seen and wall - last_rx > SILENT_LINK_S:
                self.result.reason = self.result.reason or (
                    f"nothing received from the vehicle for {SILENT_LINK_S:g} s")
                break
        self._events()
        self.result.stopped_cleanly = self.session.failure is None and self.session.done
        if self.session.failure and not self.result.reason:
            self.result.reason = f"fail-stop: {self.session.failure}"
        return self.finish()

    def _now(self, wall: float) -> float:
        return self._vehicle_t_s if self._on_vehicle_clock else wall

    def _advance_vehicle_clock(self, msg: Any) -> None:
        t_ms = getattr(msg, "time_boot_ms", None)
        t = t_ms * 1e-3 if t_ms is not None else None
        if t is None:
            t_us = getattr(msg, "time_usec", None)
            t = t_us * 1e-6 if t_us is not None else None
        vid = self.session.vehicle_id
        if t is None or vid is None or (msg.get_srcSystem(), msg.get_srcComponent()) != vid:
            return
        # Forward only, and not by leaps: one stray timestamp must not freeze the clock.
        if self._vehicle_t_s < t < self._vehicle_t_s + MAX_CLOCK_LEAP_S or self._vehicle_t_s == 0:
            self._vehicle_t_s = t

    def _send(self, out: list) -> None:
        if out and self._landing_base is None and self.session.state is SessionState.STOPPING:
            self._landing_base = (self.session.new_ticks, self.link.counters.tx_frames)
        for m in out:
            self.link.send(m)

    def _answer_landing_ticks(self) -> None:
        """Lockstep, the vehicle landing by itself after the stop: its tick ends at the next
        datagram (docs/design.md §10). One datagram a tick keeps the landing at the loop's
        pace with the vehicle never ahead: a heartbeat for a tick received since the stop
        that no datagram has answered (the LAND answered one before its telemetry came, a
        periodic heartbeat answers one)."""
        sent_now = self.link.counters.tx_frames
        if self._landing_base is None:
            self._landing_base = (self.session.new_ticks, sent_now)
        ticks, sent = self._landing_base
        if self.session.new_ticks - ticks > sent_now - sent:
            self._send([self.session.heartbeat()])

    def _step(self, sample: Any, msg: Any, now: float) -> None:
        if not sample.new_tick:
            # A tick with stale or inconsistent parts (a late position, a clock reset, a
            # corrupt quaternion) or a repeat of the last one: it neither drives the
            # controller nor the mission clock. Counted; replay skips it the same way.
            self.result.unusable_samples += 1
            return
        self.result.steps += 1
        meas: Measurement = sample.meas
        session = self.session
        if session.active and self._t_active is None:
            self._t_active = sample.t_s
            self.cascade.reset()
            start_mission(self.spec, self.mission, meas, session.airborne)
        active = session.active and self._t_active is not None
        t_m = sample.t_s - self._t_active if active else 0.0
        ref = None
        if active:
            ref, cmd = control_step(self.mission, self.cascade, t_m, sample.dt_s, meas)
            self.result.active_steps += 1
            self._t_last_step = sample.t_s
            if not cmd.valid:
                self.result.invalid_steps += 1
        else:
            cmd = session.idle_command(sample)
        out = session.setpoint(cmd, sample, now)
        self._send(out)
        sent_ns = time.time_ns()
        rx_ns = self._rx_ns.get(id(msg))
        # NaN, not None, when nothing was sent: the log's schema is derived from the first
        # record and keeps the field numeric for plotting tools.
        latency = (sent_ns - rx_ns) * 1e-9 if (out and rx_ns is not None) else math.nan
        if out:
            self._sent_times.append(sample.t_s)
        fence = self.params.geofence
        if active and fence is not None and not self.stop_requested.is_set():
            o, p = mission_origin(self.mission), meas.pos_ned_m
            why = fence.breach((p[0] - o[0], p[1] - o[1], p[2] - o[2]))
            if why is not None:
                self.result.reason = f"geofence: {why}"
                self.stop_requested.set()
                self._send(self.session.abort(now, f"geofence breach: {why}"))
        why = mission_abort(self.mission) if active else None
        if why is not None and not self.stop_requested.is_set():
            self.result.reason = f"aborted: {why}"
            self.stop_requested.set()
            self._send(self.session.abort(now, f"mission abort: {why}"))
        if active and not self.stop_requested.is_set() and t_m >= self.plan_s:
            self.result.completed = True
            self.result.reason = "mission complete"
            self.stop_requested.set()
        self._log_step(sample, meas, ref, cmd, active, t_m, bool(out), latency)
        self._print_status(sample, meas, ref, active, now)

    def _log_step(self, sample: Any, meas: Measurement, ref: Any, cmd: Command, active: bool,
                  t_m: float, sent: bool, latency: float) -> None:
        st = self.cascade.state
        pos_ref = ref.pos_ned_m if ref is not None else meas.pos_ned_m
        # The step's own vectors, not copies: the record is encoded at the call, and a tuple
        # is the JSON array a list would be.
        rec = {
            "t_s": sample.t_s,
            "t_mission_s": t_m,
            "active": active,
            "stage": self.mission.stage if active else -1,
            "stage_name": self.mission.stage_name if active else "setup",
            "valid": cmd.valid,
            "sent": sent,
            "latency_s": latency,
            "pos_ned_m": meas.pos_ned_m,
            "vel_ned_m_s": meas.vel_ned_m_s,
            "q_wxyz": meas.q_wxyz,
            "omega_frd_rad_s": meas.omega_frd_rad_s,
            "accel_frd_m_s2": meas.accel_frd_m_s2,
            "pos_ref_ned_m": pos_ref,
            "vel_ref_ned_m_s": ref.vel_ned_m_s if ref is not None else _ZERO3,
            "yaw_ref_rad": ref.yaw_rad if ref is not None else 0.0,
            "q_r_wxyz": st.q_r_wxyz,
            "q_m_wxyz": cmd.q_m_wxyz,
            "omega_m_frd_rad_s": cmd.omega_m_frd_rad_s,
            "thrust_n": cmd.thrust_n,
            "torque_frd_nm": cmd.torque_frd_nm,
            "controller": st.as_dict(),
            "landed_state": self.session.vehicle_landed_state,  # MAV_LANDED_STATE, 0: unknown
        }
        self.verdict.on_record(rec)
        if self.log is None:
            return
        t_ns = self.log_time_ns()
        pub = round(sample.t_s * 1e9)
        self.log.write_state(t_ns, rec, publish_time_ns=pub)
        self.log.write_pose(t_ns, "actual", meas.pos_ned_m, meas.q_wxyz)
        if active:
            self.log.write_pose(t_ns, "reference", pos_ref, cmd.q_m_wxyz)
            if t_m == 0.0:  # the first controlled step, its setpoint sent: the planned path
                self.log.write_path(t_ns, planned_path(self.mission, meas, self.plan_s))

    def _print_status(self, sample: Any, meas: Measurement, ref: Any, active: bool,
                      now: float) -> None:
        wall = time.monotonic()  # a status line a wall second, whatever the session's clock
        if self.status is None or wall - self._last_status < 1.0:
            return
        self._last_status = wall
        error_m = None
        if ref is not None:
            e = [r - p for r, p in zip(ref.pos_ned_m, meas.pos_ned_m, strict=True)]
            error_m = math.sqrt(sum(x * x for x in e))
        err = "|e|       - mm" if error_m is None else f"|e| {error_m * 1000:7.1f} mm"
        stage = self.mission.stage_name if active else self.session.state.name
        rate = 0.0
        recent = [t for t in self._sent_times if t > sample.t_s - 1.0]
        if len(recent) > 1:
            rate = (len(recent) - 1) / max(recent[-1] - recent[0], 1e-9)
        t_m = self._mission_time(sample.t_s)  # after the mission too: the landing
        self.status(StatusLine(
            f"{format_times(t_m, sample.t_s)}  stage {stage:<10} {err}  setpoints "
            f"{rate:5.1f} Hz", event="", t_s=sample.t_s, t_mission_s=t_m, plan_s=self.plan_s,
            stage=stage, error_m=error_m, setpoint_rate_hz=rate))


def fly(spec: FlightSpec, params: ControllerParams | None = None,
        status: Callable[[str], None] | None = None, extra_metadata: dict | None = None,
        stop_event: threading.Event | None = None,
        on_link_open: Callable[[Link], None] | None = None,
        session_clock: SessionClock = SessionClock.WALL,
        external_events: Callable[[], list[tuple[float, str, str]]] | None = None
        ) -> FlightResult:
    """Open the link and the log, fly the mission, close both (also on Ctrl-C).

    `on_link_open` runs once the link is listening (the demo starts its vehicle there)."""
    params = params or resolve_params(spec.config_path, spec.preset, spec.controller)
    build_mission(spec, params)  # a bad mission fails here, before any log is (over)written
    key = read_signing_key(spec.signing_key_file) if spec.signing_key_file else None
    conn = parse_connection(spec.connect)
    if conn.kind == "serial":  # a UART too slow for the rates asked is refused, with the sum
        why = check_serial_budget(conn.baud, get_profile(spec.profile).telemetry, spec.output,
                                  spec.rate_hz, signed=key is not None)
        if why is not None:
            raise ConfigError("connect", "a serial baud rate that carries the flight", why)
    extra = dict(extra_metadata or {})
    # The log says whether the flight was signed and by which key (a fingerprint), never
    # the key itself.
    extra["signing"] = {"signed": key is not None,
                        "key_fingerprint": key_fingerprint(key) if key else None}
    log = None
    if spec.log_path:  # the log's work in a child process, off this control thread
        from ude_offboard.log.writer_process import open_log_writer
        log = open_log_writer(spec.log_path, json_metadata=log_metadata(spec, params, extra))
    try:
        with Link(spec.connect) as link:
            if key is not None:
                link.setup_signing(key)
            runner = Runner(spec, params, link, log, status, session_clock=session_clock,
                            external_events=external_events)
            if on_link_open is not None:
                on_link_open(link)
            if stop_event is not None:
                threading.Thread(target=lambda: (stop_event.wait(), runner.stop_requested.set()),
                                 daemon=True).start()
            try:
                return runner.run()
            except KeyboardInterrupt:
                runner.stop_requested.set()
                runner.result.reason = "interrupted"
                # Finish the stop handshake (offboard stopped) briefly, then close the log.
                deadline = time.monotonic() + STOP_HANDSHAKE_S
                while not runner.session.done and time.monotonic() < deadline:
                    for m in link.recv(timeout_s=0.02):
                        runner.session.on_message(m, time.monotonic())
                    runner._log_received()
                    runner._send(runner.session.tick(time.monotonic()))
                runner._log_received()
                runner.result.stopped_cleanly = runner.session.failure is None \
                    and runner.session.done
                return runner.finish()
    finally:
        if log is not None:
            log.close()
