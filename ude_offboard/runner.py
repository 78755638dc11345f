"""The one place that wires link + control + log into the control loop.

One control step per telemetry tick (200 Hz on the Mambo): the session assembles a
`TelemetrySample` from the vehicle's messages, the mission gives the reference at the
vehicle's time, the cascade computes the command and the session turns it into a
setpoint (or refuses to: fail-stop). Every frame both ways, the controller state, the
poses and the session's events go to the MCAP log.

Time: the mission clock is the vehicle's clock (`TelemetrySample.t_s`) from the moment
the session became ACTIVE (armed and in OFFBOARD): references never depend on the wall
clock. Wall time (`time.monotonic`) only drives the session's heartbeats, retries and
staleness checks. The cascade is reset when the session becomes ACTIVE, so nothing
integrates while the vehicle sits on the ground.

`/ude/state` records (one per control step; report.py reads them):
  t_s, t_mission_s, active, stage, stage_name, valid, sent, latency_s (receive of the
  tick-completing frame to send of the setpoint), pos_ned_m, vel_ned_m_s, q_wxyz,
  omega_frd_rad_s, accel_frd_m_s2, pos_ref_ned_m, vel_ref_ned_m_s, yaw_ref_rad,
  q_r_wxyz, q_m_wxyz, omega_m_frd_rad_s, thrust_n, torque_frd_nm, controller (Cascade.state).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ude_offboard import __version__
from ude_offboard.config import load_params
from ude_offboard.control import Cascade, Command, Measurement, Reference
from ude_offboard.control.missions import CsvTrajectory, Hover, Lissajous, Mission
from ude_offboard.control.params import ControllerParams, params_to_dict
from ude_offboard.control.sequence import FlightPlan
from ude_offboard.errors import ConfigError
from ude_offboard.link import Link, OffboardSession, SessionConfig, get_profile
from ude_offboard.log import FlightLogWriter
from ude_offboard.paths import default_config_path

MISSIONS = ("hover", "lissajous", "toss", "trajectory")
LOCKSTEP_STALE_S = 0.5  # wall-clock staleness bound against a lockstep simulated vehicle
SILENT_LINK_S = 10.0  # the link went silent for this long (wall clock): give up
MAX_CLOCK_LEAP_S = 5.0  # a vehicle timestamp further ahead than this is not believed


@dataclass(frozen=True)
class FlightSpec:
    """What to fly and how: everything the CLI's flight options resolve to."""

    connect: str
    output: str = "actuator"
    mission: str = "lissajous"
    trajectory_csv: str | None = None
    duration_s: float = 60.0
    config_path: str | None = None
    preset: str = "default"
    controller: str | None = None
    profile: str = "px4"
    log_path: str | None = None
    rate_hz: float = 200.0
    stale_s: float = 0.1
    setup_timeout_s: float = 30.0
    arm_order: str | None = None  # None: the profile's ("mode_then_arm" for PX4)

    def __post_init__(self) -> None:
        if self.output not in ("attitude", "actuator"):
            raise ConfigError("output", "attitude or actuator", self.output)
        if self.mission not in MISSIONS:
            raise ConfigError("mission", " | ".join(MISSIONS), self.mission)
        if self.mission == "trajectory" and not self.trajectory_csv:
            raise ConfigError("trajectory", "a CSV file for --mission trajectory", None)
        for key, value in (("duration", self.duration_s), ("setup-timeout", self.setup_timeout_s)):
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise ConfigError(key, "a number of seconds > 0", value)


def build_mission(spec: FlightSpec, params: ControllerParams, csv_text: str | None = None
                  ) -> tuple[Mission, float]:
    """The mission and the total plan time to fly (take-off and ramp included).

    `csv_text` is the trajectory file's content when it is already at hand (replay keeps
    it in the log's metadata); otherwise the file named in the spec is read."""
    if spec.mission == "toss":
        from ude_offboard.control.toss_recovery import TossRecovery

        return TossRecovery(params.toss, params.vehicle), spec.duration_s
    if spec.mission == "hover":
        plan = FlightPlan(Hover((0.0, 0.0, -1.0)), ramp_s=0.0)
    elif spec.mission == "lissajous":
        plan = FlightPlan(Lissajous())
    else:
        path = Path(spec.trajectory_csv or "")
        text = csv_text if csv_text is not None else read_trajectory(path)
        plan = FlightPlan(CsvTrajectory.from_text(text, source=str(path)), ramp_s=0.0)
    return plan, plan.mission_start_s + spec.duration_s


def read_trajectory(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError("trajectory", "a readable CSV file", f"{path}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError("trajectory", "a UTF-8 text CSV file", f"{path}: binary data") from None


def control_step(mission: Mission, cascade: Cascade, t_m: float, dt_s: float,
                 meas: Measurement) -> tuple[Reference, Command]:
    """One controlled step: the mission's reference at mission time t_m, then the cascade
    (the runner and replay --rerun share it, so a rerun is the same computation)."""
    ref = mission.reference(t_m, meas)
    if getattr(mission, "motors_enabled", True):
        return ref, cascade.update(dt_s, meas, ref)
    # Waiting for the launch (toss stage 1): motors off, nothing integrates; the first
    # controlled step starts the reference model at the measured attitude.
    cascade.reset()
    return ref, Command(thrust_n=0.0, q_ref_wxyz=meas.q_wxyz, valid=True)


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


class Runner:
    """Fly one mission over an open Link; `run()` returns when done, failed or stopped."""

    def __init__(self, spec: FlightSpec, params: ControllerParams, link: Link,
                 log: FlightLogWriter | None = None,
                 status: Callable[[str], None] | None = None,
                 session_clock: str = "wall") -> None:
        if session_clock not in ("wall", "vehicle"):
            raise ConfigError("session_clock", "wall or vehicle", session_clock)
        self.session_clock = session_clock
        self._vehicle_t_s = 0.0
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
                          arm_order=spec.arm_order),
        )
        self.stop_requested = threading.Event()
        self.result = FlightResult(log_path=spec.log_path)
        self._rx_ns: dict[int, int] = {}
        self._t_active: float | None = None
        self._last_status = 0.0
        self._sent_times: deque[float] = deque(maxlen=400)
        link.hook = self._on_frame

    # -- logging -------------------------------------------------------------------
    def _on_frame(self, direction: str, t_ns: int, raw: bytes, msg: Any) -> None:
        if direction == "rx" and msg is not None:
            self._rx_ns[id(msg)] = t_ns
        if self.log is not None:
            self.log.write_frame(direction, t_ns, raw, msg)

    def _events(self) -> None:
        for ev in self.session.pop_events():
            rec = {"t_s": ev.t_s, "kind": ev.kind, "text": ev.text}
            self.result.events.append(rec)
            if self.log is not None:
                self.log.write_event(time.time_ns(), ev.kind, ev.text, t_s=ev.t_s)
            if self.status is not None:
                self.status(f"[{ev.kind}] {ev.text}")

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
                self._advance_vehicle_clock(msg)
                now = self._now(wall)
                sample = self.session.on_message(msg, now)
                if sample is not None:
                    self._step(sample, msg, now)
            if self.session.vehicle_id is not None:
                self.result.vehicle_seen = True
            self._send(self.session.tick(self._now(time.monotonic())))
            self._events()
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
        return self.result

    def _now(self, wall: float) -> float:
        return self._vehicle_t_s if self.session_clock == "vehicle" else wall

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
        for m in out:
            self.link.send(m)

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
        active = session.active and self._t_active is not None
        t_m = sample.t_s - self._t_active if active else 0.0
        ref = None
        if active:
            ref, cmd = control_step(self.mission, self.cascade, t_m, sample.dt_s, meas)
            self.result.active_steps += 1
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
        if active and not self.stop_requested.is_set() and t_m >= self.plan_s:
            self.result.completed = True
            self.result.reason = "mission complete"
            self.stop_requested.set()
        self._log_step(sample, meas, ref, cmd, active, t_m, bool(out), latency)
        self._print_status(sample, meas, ref, active, now)

    def _log_step(self, sample: Any, meas: Measurement, ref: Any, cmd: Command, active: bool,
                  t_m: float, sent: bool, latency: float) -> None:
        if self.log is None:
            return
        st = self.cascade.state
        pos_ref = ref.pos_ned_m if ref is not None else meas.pos_ned_m
        rec = {
            "t_s": sample.t_s,
            "t_mission_s": t_m,
            "active": active,
            "stage": getattr(self.mission, "stage", 0) if active else -1,
            "stage_name": getattr(self.mission, "stage_name", "") if active else "setup",
            "valid": cmd.valid,
            "sent": sent,
            "latency_s": latency,
            "pos_ned_m": list(meas.pos_ned_m),
            "vel_ned_m_s": list(meas.vel_ned_m_s),
            "q_wxyz": list(meas.q_wxyz),
            "omega_frd_rad_s": list(meas.omega_frd_rad_s),
            "accel_frd_m_s2": list(meas.accel_frd_m_s2),
            "pos_ref_ned_m": list(pos_ref),
            "vel_ref_ned_m_s": list(ref.vel_ned_m_s) if ref is not None else [0.0, 0.0, 0.0],
            "yaw_ref_rad": ref.yaw_rad if ref is not None else 0.0,
            "q_r_wxyz": list(st.q_r_wxyz),
            "q_m_wxyz": list(cmd.q_ref_wxyz),
            "omega_m_frd_rad_s": list(cmd.omega_ref_frd_rad_s),
            "thrust_n": cmd.thrust_n,
            "torque_frd_nm": list(cmd.torque_frd_nm),
            "controller": st.as_dict(),
        }
        t_ns = time.time_ns()
        pub = round(sample.t_s * 1e9)
        self.log.write_state(t_ns, rec, publish_time_ns=pub)
        self.log.write_pose(t_ns, "actual", meas.pos_ned_m, meas.q_wxyz)
        if active:
            self.log.write_pose(t_ns, "reference", pos_ref, cmd.q_ref_wxyz)

    def _print_status(self, sample: Any, meas: Measurement, ref: Any, active: bool,
                      now: float) -> None:
        wall = time.monotonic()  # a status line a wall second, whatever the session's clock
        if self.status is None or wall - self._last_status < 1.0:
            return
        self._last_status = wall
        if ref is not None:
            e = [r - p for r, p in zip(ref.pos_ned_m, meas.pos_ned_m, strict=True)]
            err = f"|e| {math.sqrt(sum(x * x for x in e)) * 1000:7.1f} mm"
        else:
            err = "|e|       - mm"
        stage = getattr(self.mission, "stage_name", "") if active else self.session.state.name
        rate = 0.0
        recent = [t for t in self._sent_times if t > sample.t_s - 1.0]
        if len(recent) > 1:
            rate = (len(recent) - 1) / max(recent[-1] - recent[0], 1e-9)
        self.status(f"t {sample.t_s:7.2f} s  stage {stage:<10} {err}  setpoints {rate:5.1f} Hz")


def resolve_params(config_path: str | None, preset: str, controller: str | None
                   ) -> ControllerParams:
    return load_params(config_path or default_config_path(), preset=preset, controller=controller)


def log_metadata(spec: FlightSpec, params: ControllerParams, extra: dict | None = None
                 ) -> dict[str, Any]:
    return {
        "config": params_to_dict(params),
        "flight": {k: v for k, v in spec.__dict__.items()},
        "software": {"package": "ude-offboard", "version": __version__,
                     "command_line": " ".join(sys.argv)},
        **(extra or {}),
    }


def fly(spec: FlightSpec, params: ControllerParams | None = None,
        status: Callable[[str], None] | None = None, extra_metadata: dict | None = None,
        stop_event: threading.Event | None = None,
        on_link_open: Callable[[Link], None] | None = None,
        session_clock: str = "wall") -> FlightResult:
    """Open the link and the log, fly the mission, close both (also on Ctrl-C).

    `on_link_open` runs once the link is listening (the demo starts its vehicle there)."""
    params = params or resolve_params(spec.config_path, spec.preset, spec.controller)
    build_mission(spec, params)  # a bad mission fails here, before any log is (over)written
    log = None
    if spec.log_path:
        meta = log_metadata(spec, params, extra_metadata)
        if spec.mission == "trajectory":
            meta["trajectory"] = read_trajectory(Path(spec.trajectory_csv or ""))
        log = FlightLogWriter(spec.log_path, json_metadata=meta)
    try:
        with Link(spec.connect) as link:
            runner = Runner(spec, params, link, log, status, session_clock=session_clock)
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
                deadline = time.monotonic() + 2.0
                while not runner.session.done and time.monotonic() < deadline:
                    for m in link.recv(timeout_s=0.02):
                        runner.session.on_message(m, time.monotonic())
                    runner._send(runner.session.tick(time.monotonic()))
                return runner.result
    finally:
        if log is not None:
            log.close()


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def spec_from_args(args: Any, connect: str) -> FlightSpec:
    return FlightSpec(
        connect=connect, output=args.output, mission=args.mission,
        trajectory_csv=args.trajectory, duration_s=args.duration, config_path=args.config,
        preset=args.preset, controller=args.controller,
        profile=getattr(args, "profile", "px4"), log_path=args.log,
        arm_order=getattr(args, "arm_order", None),
        setup_timeout_s=getattr(args, "setup_timeout", 30.0),
    )


def fly_simulated(spec_args: dict[str, Any], scenario: Any, seed: int = 0,
                  lockstep: bool = True, status: Callable[[str], None] | None = None,
                  params: ControllerParams | None = None,
                  extra_metadata: dict[str, Any] | None = None) -> FlightResult:
    """Fly against the bundled simulated vehicle on loopback UDP (the vehicle in a thread).

    `spec_args` are FlightSpec fields other than `connect`; `scenario` is a bundled
    scenario's name, a TOML path or a sim_vehicle.scenario.Scenario."""
    from sim_vehicle.endpoint import SimVehicle
    from ude_offboard.paths import scenario_path

    port = _free_udp_port()
    if lockstep:
        # The vehicle's clock waits for our setpoints, so a stall of this process (a busy
        # machine) is not a dead link: loosen the wall-clock staleness bound and let the
        # vehicle wait as long before it advances on its own.
        spec_args = {"stale_s": LOCKSTEP_STALE_S, **spec_args}
    spec = FlightSpec(connect=f"udpin:127.0.0.1:{port}", **spec_args)
    params = params or resolve_params(spec.config_path, spec.preset, spec.controller)
    sim_holder: list[Any] = []

    def start_vehicle(_: Link) -> None:
        sc = str(scenario_path(scenario)) if isinstance(scenario, str) else scenario
        sim = SimVehicle(f"udpout:127.0.0.1:{port}", scenario=sc,
                         vehicle=params.vehicle, lockstep=lockstep, seed=seed,
                         lockstep_timeout_s=LOCKSTEP_STALE_S)
        sim.start()
        sim_holder.append(sim)

    described = scenario if isinstance(scenario, str) else scenario.as_dict()
    # In lockstep the session runs on the vehicle's clock: a seed then fixes the whole
    # flight, whatever the machine's speed (set-up, activation time, every command).
    clock = "vehicle" if lockstep else "wall"
    extra = {"simulation": {"scenario": described, "seed": seed, "lockstep": lockstep,
                            "session_clock": clock}, **(extra_metadata or {})}
    try:
        return fly(spec, params, status=status, extra_metadata=extra,
                   on_link_open=start_vehicle, session_clock=clock)
    finally:
        for sim in sim_holder:
            sim.stop()


def demo_main(args: Any) -> int:
    from ude_offboard.report import format_report
    from ude_offboard.report_cli import report_from_log

    log_path = args.log or "demo.mcap"
    spec = spec_from_args(args, "")
    spec_args = {k: v for k, v in spec.__dict__.items() if k not in ("connect", "stale_s")}
    spec_args["log_path"] = log_path
    scenario = args.scenario or "case2_wind"
    mode = "realtime" if args.realtime else "lockstep"
    print(f"demo: {spec.mission} mission, {spec.output} output, scenario {scenario}, "
          f"{mode} clock, logging to {log_path}")
    t0 = time.monotonic()
    res = fly_simulated(spec_args, scenario, seed=args.seed, lockstep=not args.realtime,
                        status=print)
    wall = time.monotonic() - t0
    print(f"flight finished: {res.reason} ({res.active_steps} controlled steps, "
          f"{wall:.1f} s wall)")
    rep = report_from_log(log_path)
    print(format_report(rep))
    return 0 if res.completed and rep.samples > 0 else 1


def fly_main(args: Any) -> int:
    """`ude-offboard fly`: Ctrl-C (or SIGTERM) stops cleanly: streaming stops, the vehicle is
    told to land, the log is finished; that counts as success (exit 0) once the vehicle
    acknowledged the stop."""
    import signal

    spec = spec_from_args(args, args.connect)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)

    live = sys.stdout.isatty()

    def status(line: str) -> None:
        # On a terminal the periodic status rewrites one line; events get lines of their own.
        if live and not line.startswith("["):
            print("\r" + line.ljust(100), end="", flush=True)
        else:
            print(("\n" if live else "") + line, flush=True)

    res = fly(spec, status=status, stop_event=stop)
    if live:
        print()
    print(f"flight finished: {res.reason}", flush=True)
    if not res.vehicle_seen:
        return 3  # a link error: nothing usable ever came from the vehicle
    if spec.log_path:
        from ude_offboard.report import format_report
        from ude_offboard.report_cli import report_from_log

        print(format_report(report_from_log(spec.log_path)))
    return 0 if res.completed or (stop.is_set() and res.stopped_cleanly) else 1
