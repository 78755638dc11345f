"""`SimVehicle`: the simulated Mambo behind a PX4-like MAVLink 2 endpoint on UDP.

It wires the parts (docs/design.md §5) and runs them on a thread: the plant (rigid body
(1)-(4), rotors, disturbances, sensors) and the PX4-like `Autopilot`; `UdpTransport`
(socket, peers, datagrams); pymavlink on both sides of the wire (wire.py); `Telemetry` and
`Streams` (what each tick sends); `SetpointIntake` (offboard setpoints); `GcsProtocol`
(commands, parameters, time sync, ...); and the realtime or lockstep clock (clocks.py).

A control tick: the due telemetry goes out in one flush (HIGHRES_IMU, LOCAL_POSITION_NED,
ATTITUDE_QUATERNION last, all stamped with the same vehicle time, packed into as few
datagrams as fit); datagrams are taken in as the clock allows, each parsed on its own and
answered right after it (one that is not whole valid frames is dropped and counted in
`rx_malformed`); then the autopilot and the plant advance one control period. With a fixed
seed, lockstep and a companion that answers every tick, a run is deterministic (and byte for
byte, unless signing: signatures carry wall-clock timestamps).

Before a datagram is parsed, a locked endpoint drops it unless it is from the peer
(`rx_foreign`); while signing, one the signature check refuses is counted as unsigned,
wrongly signed or replayed instead of malformed (signing.py, docs/px4-compat.md §13).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import autopilot as ap
from sim_vehicle.ardupilot import CopterAutopilot
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.clocks import Lockstep, Realtime
from sim_vehicle.flight_stack import FlightStack, flight_stack
from sim_vehicle.gcs_protocol import GcsProtocol
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import Scenario, load_scenario
from sim_vehicle.setpoints import SetpointIntake
from sim_vehicle.signing import Signing
from sim_vehicle.telemetry import (
    ATTITUDE_QUATERNION,
    TELEMETRY_PROFILES,
    Streams,
    Telemetry,
    statustext,
)
from sim_vehicle.transport import Address, Outbox, UdpTransport, parse_connect
from sim_vehicle.wire import DatagramParser, sender
from ude_offboard.config import bundled_params
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.vec import ZERO3

COUNTER_NAMES = (
    "ticks", "rx_datagrams", "rx_frames", "rx_malformed", "rx_not_for_us", "rx_ignored",
    "setpoints_accepted", "setpoints_rejected", "commands", "commands_unsupported",
    "params_set", "tx_frames", "tx_bytes", "tx_errors", "lockstep_timeouts", "overruns",
    "statustext_suppressed", "rx_handler_errors", "setpoints_repeated",
    "rx_foreign", "rx_unsigned", "rx_bad_signature", "rx_replayed", "setup_signing_accepted",
    "setup_signing_refused", "peers_refused", "params_refused", "commands_denied",
)


FREE_RUN_SPEEDUP = 5.0  # lockstep ticks that wait for no setpoint run at most 5x real time
FREE_ANSWER_WAIT_S = 0.02  # ... unless the peer answers them (clocks.Lockstep.answer_wait_s)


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

    `connect`: `udpout:HOST:PORT` or `udpin:HOST:PORT` (transport.py). `params` overrides
    autopilot parameters by PX4 name (e.g. {"COM_OF_LOSS_T": 0.5}). `telemetry`: "sim"
    streams the per-tick messages every tick (200 Hz); "px4" starts at the rates PX4 v1.16
    used on its offboard link (ATTITUDE_QUATERNION and HIGHRES_IMU 50 Hz,
    LOCAL_POSITION_NED 30 Hz) until SET_MESSAGE_INTERVAL asks for more; None: the stack's.
    `stack`: "mambo" (default: PX4 v1.13 rules, SET_ACTUATOR_CONTROL_TARGET taken), "px4"
    (`px4_version`, default 1.16.0) or "ardupilot" (ArduCopter 4.6.3: GUIDED_NOGPS, its
    parameters, docs/px4-compat.md §14), or a FlightStack (flight_stack.py). `signing_key`:
    32 bytes, MAVLink 2 signing both ways (signing.py). `lock_peer`: hear and answer only
    the first peer that sends a valid frame (transport.py); by default anyone, as PX4.
    Use as a context manager, or start()/stop(). `snapshot()` and `counters()` are
    thread-safe; so are `set_param()` and `wait_until()`. `stopping()`, `begin_tick()`,
    `receive()`, `setpoint_arrived()`, `end_tick()` and `count()` are what the clock drives
    (clocks.Ticker) on the vehicle's own thread.
    """

    def __init__(self, connect: str = "udpout:127.0.0.1:14540",
                 scenario: Scenario | str | Path | None = None,
                 vehicle: VehicleParams | None = None, lockstep: bool = False, seed: int = 0,
                 rate_hz: float = 200.0, lockstep_timeout_s: float = 0.02,
                 params: dict[str, float] | None = None,
                 on_tick: Callable[[VehicleSnapshot], None] | None = None,
                 telemetry: str | None = None, stack: str | FlightStack = "mambo",
                 px4_version: str | None = None, signing_key: bytes | None = None,
                 lock_peer: bool = False) -> None:
        self.stack = stack if isinstance(stack, FlightStack) else flight_stack(stack,
                                                                                px4_version)
        telemetry = self.stack.telemetry if telemetry is None else telemetry
        if isinstance(scenario, (str, Path)):
            scenario = load_scenario(scenario)
        self.scenario = scenario if scenario is not None else Scenario()
        self.vehicle = vehicle if vehicle is not None else bundled_params().vehicle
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
        # The stack's state machine: PX4's rules, or ArduCopter's (docs/px4-compat.md §14).
        self.autopilot: Autopilot | CopterAutopilot = (
            CopterAutopilot(self.vehicle, params, stack=self.stack) if self.stack.ardupilot
            else Autopilot(self.vehicle, params, stack=self.stack))
        self._was_armed = False  # armed at least once: disarmed after it, no setpoint is due
        self._lock = threading.RLock()
        self._counters = dict.fromkeys(COUNTER_NAMES, 0)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self.tick = 0
        self.t_us = 0
        self._clock = (Lockstep(self.lockstep_timeout_s, free_tick_s=self.dt_s / FREE_RUN_SPEEDUP,
                                answer_wait_s=FREE_ANSWER_WAIT_S)
                       if self.lockstep else Realtime(self.dt_s))
        self._tx = Outbox()  # frames to go out at the next flush
        self._mav = sender(self._tx)
        self._parser = DatagramParser()
        self._telemetry = Telemetry(self.autopilot, self.plant)
        self._streams = Streams(TELEMETRY_PROFILES[telemetry], self.period_us,
                                self.autopilot.params["SIM_TLM_MAX_HZ"])
        self._setpoints = SetpointIntake(self.autopilot, self._counters, self._send)
        gcs = GcsProtocol(self.autopilot, self._telemetry, self._streams, self._counters,
                          self._send, self._flush_events)
        self._signing = Signing(signing_key, self._mav, self._parser.rx, self._counters,
                                self._send, gcs.warn)
        self._parser.signing = self._signing
        self._handlers = {**self._setpoints.handlers(), **gcs.handlers(),
                          **self._signing.handlers()}
        self._sp_rate_hz = 0.0
        self._sp_count_at_s = 0
        self._sp_rate_mark_us = 0
        self._output = ap.Output(0.0, ZERO3, False)
        self._transport = UdpTransport(self.spec, self._counters, lock_peer=lock_peer)
        if not self.plant.landed and not self.plant.held:
            self.autopilot.start_in_air()
        self._snapshot: VehicleSnapshot | None = self._make_snapshot()

    @property
    def local_address(self) -> Address:
        return self._transport.local_address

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
        self._transport.close()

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

    @property
    def signing(self) -> bool:
        """Whether the vehicle signs and checks signatures now (SETUP_SIGNING may change it)."""
        return self._signing.enabled

    def set_param(self, name: str, value: float) -> bool:
        with self._lock:
            ok = self.autopilot.set_param(name, float(value))
            if ok and name == "SIM_TLM_MAX_HZ":
                self._streams.set_max_hz(float(value))
            return ok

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

    def handle_datagram(self, data: bytes, addr: Address | None = None) -> None:
        """Parse one datagram on a fresh parser state, act on every frame in it, and send
        the answers."""
        c = self._counters
        c["rx_datagrams"] += 1
        if not self._transport.admits(addr):
            c["rx_foreign"] += 1
            return
        msgs = self._parser.parse(data)
        if msgs is None:
            c[f"rx_{self._parser.rejected_by}" if self._parser.rejected_by
              else "rx_malformed"] += 1
            return
        self._transport.note_peer(addr)
        for m in msgs:
            c["rx_frames"] += 1
            try:
                self._handle(m)
            except Exception:  # a field no handler anticipated: drop the message, keep flying
                c["rx_handler_errors"] += 1
        self._flush_events()
        self._flush()

    def stopping(self) -> bool:
        return self._stop.is_set()

    def begin_tick(self) -> bool:
        with self._lock:
            t_us = self.t_us
            due = self._streams.due(t_us)
            message, send = self._telemetry.message, self._send
            for mid in due:
                msg = message(mid, t_us)
                if msg is not None:
                    send(msg)
            self._flush()
            self._setpoints.advanced = False
            # Armed in an AUTO mode (landing, loiter, RTL) the autopilot flies itself, and
            # disarmed after having been armed (a flight, a toss) nobody flies: no setpoint
            # is due, so lockstep does not wait for one (docs/design.md §10).
            self._was_armed = self._was_armed or self.autopilot.armed
            flies_itself = self._flies_itself()
        return ATTITUDE_QUATERNION in due and not flies_itself

    def _flies_itself(self) -> bool:
        a = self.autopilot
        return a.flies_itself or (self._was_armed and not a.armed)

    def receive(self, timeout_s: float, stop_at_setpoint: bool) -> bool:
        came = False
        for data, addr in self._transport.receive(timeout_s):
            if self._stop.is_set():
                return came
            came = True
            with self._lock:
                self.handle_datagram(data, addr)
                if stop_at_setpoint and self.setpoint_arrived():
                    return True
        return came

    def setpoint_arrived(self) -> bool:
        """The tick is answered: a setpoint that advances it, or a command that handed the
        flying to the autopilot (the companion's LAND at the end of a flight answers the tick
        in place of its setpoint; waiting on for one would only run out the timeout)."""
        return self._setpoints.advanced or self._flies_itself()

    def end_tick(self) -> None:
        with self._lock:
            p, a = self.plant, self.autopilot
            out = a.update(self.t_us * 1e-6, self.dt_s, p.sensors(), p.landed, p.held)
            if p.awaiting_release_trigger and a.armed and a.offboard_active:
                p.start_release_clock()
            self._output = out
            self._flush_events()
            self._flush()
            p.step(self.dt_s, out.thrust_n, out.torque_frd_nm)
            self.tick += 1
            self.t_us = self.tick * self.period_us
            self._counters["ticks"] += 1
            if self.t_us - self._sp_rate_mark_us >= 1_000_000:
                n = a.setpoints_accepted
                self._sp_rate_hz = ((n - self._sp_count_at_s) * 1e6
                                    / (self.t_us - self._sp_rate_mark_us))
                self._sp_count_at_s = n
                self._sp_rate_mark_us = self.t_us
            self._snapshot = None
            if self.on_tick is not None:
                self.on_tick(self.snapshot())

    def count(self, name: str) -> None:
        with self._lock:
            self._counters[name] += 1

    def _run(self) -> None:
        try:
            self._clock.run(self)
        except BaseException as e:
            if not self._stop.is_set():
                self._error = e
                raise

    def _handle(self, m: mavlink2.MAVLink_message) -> None:
        h = self._handlers.get(m.get_msgId())
        if h is None:
            self._counters["rx_ignored"] += 1
            return
        h(m, self.t_us)

    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        """Queue one frame for the next `_flush()`; its sequence number is the next one."""
        self._signing.before_send()
        try:
            self._mav.send(msg)
        except Exception:  # a value that does not fit its field: nothing queued
            self._counters["tx_errors"] += 1

    def _send_tick_message(self, mid: int) -> None:
        """Queue message `mid` of this tick's telemetry."""
        msg = self._telemetry.message(mid, self.t_us)
        if msg is not None:
            self._send(msg)

    def _flush(self) -> None:
        if self._tx:
            self._transport.send(self._tx)
            self._tx.clear()

    def _flush_events(self) -> None:
        """The autopilot's events since the last flush, as STATUSTEXT."""
        events = self.autopilot.events
        if events.items:
            for severity, text in events.drain():
                self._send(statustext(severity, text))

    # The per-tick messages as the tick builds them (tests compare these with the wire).
    # Telemetry refills one message object per id: pack the answer before the next tick.
    def _attitude_quaternion(self) -> mavlink2.MAVLink_message:
        with self._lock:
            return self._telemetry.attitude_quaternion(self.t_us)

    def _local_position(self) -> mavlink2.MAVLink_message:
        with self._lock:
            return self._telemetry.local_position(self.t_us)

    def _make_snapshot(self) -> VehicleSnapshot:
        a = self.autopilot
        tr = self.plant.truth
        return VehicleSnapshot(
            t_s=self.t_us * 1e-6, tick=self.tick, pos_ned_m=tr.pos_ned_m,
            vel_ned_m_s=tr.vel_ned_m_s, q_wxyz=tr.q_wxyz, omega_frd_rad_s=tr.omega_frd_rad_s,
            armed=a.armed, mode=a.mode_name, main_mode=a.main_mode,
            sub_mode=a.sub_mode, custom_mode=a.custom_mode,
            intended_mode=a.intended_mode_name, failsafe=a.failsafe,
            landed=a.landed, held=self.plant.held, landed_state=a.landed_state,
            thrust_n=self._output.thrust_n, setpoint_rate_hz=self._sp_rate_hz,
            saturated=self.plant.saturated)
