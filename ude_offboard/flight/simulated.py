"""Flights against the bundled simulated vehicle on loopback UDP: the one module of the
companion that imports `sim_vehicle` (tests/test_layers.py enforces it).

In lockstep the vehicle runs in a thread of this process: its clock waits for our setpoints,
and the companion's session runs on the vehicle's clock, so a seed fixes the whole flight
whatever the speed of the machine (set-up, activation time, every command).

On the wall clock (realtime) the vehicle runs by default in a child process of its own
(forked, so nothing is pickled; a thread where fork is missing or this process is itself a
daemonic worker): in a thread it shares this process's interpreter lock with the companion,
whose logging then delays the vehicle's ticks and the vehicle the companion's answers. The
only thing the companion reads from the vehicle object, its touchdowns (the physics' truth),
comes over a pipe, sent at the end of the tick that touched down, before the vehicle's next
telemetry. The child ignores Ctrl-C (the companion finishes the stop handshake with it, then
stops it), and ends when told, when its parent is gone or when the parent's pipe closes; a
child that does not end in time is terminated, then killed.

Why not a process in lockstep too (it would let the vehicle step while the companion logs):
the ticks a lockstep vehicle runs without waiting for a setpoint (landing by itself after
the mission, disarmed) advance at FREE_RUN_SPEEDUP x real time, so the tick at which a
command of the companion arrives there depends on how fast the companion answers. With
both in one process the companion keeps up and a seed gives the same flight; measured with
the vehicle in its own process on a busy machine, two runs of one seed ended a few ticks
apart (tests/flight/test_loop_determinism.py). `vehicle_process=True` asks for it anyway.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import signal
import socket
from collections.abc import Callable, Mapping
from typing import Any

from sim_vehicle.endpoint import SimVehicle
from sim_vehicle.scenario import Scenario, load_scenario
from sim_vehicle.sensors import SensorParams
from ude_offboard.config import DEFAULT_SCENARIO, read_signing_key, resolve_params, scenario_path
from ude_offboard.control.params import ControllerParams
from ude_offboard.errors import UdeOffboardError
from ude_offboard.flight.cpu_placement import Placement, lockstep_placement
from ude_offboard.flight.runner import FlightResult, SessionClock, fly
from ude_offboard.flight.spec import FlightSpec
from ude_offboard.flight.verdict import GROUND_CONTACT_EVENT
from ude_offboard.link import Link
from ude_offboard.link.profiles import Output

# The vehicle's clock waits for our setpoints, so a stall of this process (a busy machine) is
# not a dead link: the wall-clock staleness bound is this loose, and the vehicle waits as long
# before it advances on its own.
LOCKSTEP_STALE_S = 0.5
# `demo` flies the whole cascade on the companion by default (the simulated vehicle takes
# SET_ACTUATOR_CONTROL_TARGET; real PX4 >= 1.14 does not, hence `fly`'s attitude default).
DEMO_OUTPUT = Output.ACTUATOR
DEMO_SCENARIO = DEFAULT_SCENARIO
VEHICLE_START_S = 10.0  # the vehicle process builds its vehicle and starts within this
VEHICLE_STOP_S = 5.0  # ... and ends within this when told to stop (then terminated)

__all__ = ["DEMO_OUTPUT", "DEMO_SCENARIO", "LOCKSTEP_STALE_S", "Scenario", "fly_simulated",
           "scenario"]


def scenario(name_or_path: str | Scenario, sensors: Mapping[str, Any] | None = None
             ) -> Scenario:
    """A bundled scenario by name or a TOML path; `sensors` replaces its [sensors] table."""
    sc = name_or_path if isinstance(name_or_path, Scenario) else \
        load_scenario(scenario_path(name_or_path))
    if sensors is not None:
        sc = dataclasses.replace(sc, sensors=SensorParams(**sensors))
    return sc


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _touchdown_event(t_s: float, speed_m_s: float, hard: bool) -> tuple[float, str, str]:
    return (t_s, GROUND_CONTACT_EVENT,
            f"the simulated vehicle touched the ground at t = {t_s:.2f} s at "
            f"{speed_m_s:.2f} m/s" + (" (hard)" if hard else ""))


class _TouchdownWatch:
    """The vehicle's arrivals on the ground after it has flown (the physics' truth, which a
    companion on a real vehicle does not have), as (t_s, speed_m_s, hard), each once."""

    def __init__(self, sim: SimVehicle) -> None:
        self.plant = sim.plant
        self._airborne = False
        self._seen: object = None

    def poll(self) -> tuple[float, float, bool] | None:
        plant = self.plant
        td = plant.touchdown
        if not self._airborne:
            self._airborne = not plant.body.landed
            self._seen = td
            return None
        if td is None or td is self._seen:
            return None
        self._seen = td
        return (td.t_s, td.speed_m_s, td.hard)


class _Touchdowns:
    """Polled by the runner every loop: the touchdowns of the vehicle in this process."""

    def __init__(self, sims: list[SimVehicle]) -> None:
        self.sims = sims
        self._watch: _TouchdownWatch | None = None

    def __call__(self) -> list[tuple[float, str, str]]:
        if not self.sims:
            return []
        if self._watch is None:
            self._watch = _TouchdownWatch(self.sims[0])
        td = self._watch.poll()
        return [] if td is None else [_touchdown_event(*td)]


def _vehicle_main(make: Callable[[], SimVehicle], events: Any, stop: Any,
                  parent_ends: tuple[Any, ...]) -> None:
    """The vehicle process: build the vehicle, run it, report its touchdowns, and end when
    told, when the parent is gone or when its pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for end in parent_ends:
        end.close()
    parent = os.getppid()
    try:
        sim = make()
    except BaseException as e:  # reported to the parent, which raises it as it is
        try:
            events.send(("error", e))
        except Exception:  # an exception that does not pickle: its text
            events.send(("error", f"{type(e).__name__}: {e}"))
        return
    watch = _TouchdownWatch(sim)

    def on_tick(_: object) -> None:  # on the vehicle's thread, before its next telemetry
        td = watch.poll()
        if td is not None:
            events.send(("touchdown", *td))

    sim.on_tick = on_tick
    sim.start()
    events.send(("started",))
    try:
        while sim.running and os.getppid() == parent and not stop.poll(0.2):
            pass
    except (EOFError, OSError):
        pass
    finally:
        sim.stop()
    if sim.error is not None:
        try:
            events.send(("error", f"{type(sim.error).__name__}: {sim.error}"))
        except OSError:  # the parent has gone
            pass


def _fork_available() -> bool:
    return ("fork" in multiprocessing.get_all_start_methods()
            and not multiprocessing.current_process().daemon)


class _VehicleProcess:
    """A SimVehicle, built by `make`, in a forked child process (see the module docstring).
    Polled by the runner every loop for the touchdowns the child reports."""

    def __init__(self, make: Callable[[], SimVehicle]) -> None:
        ctx = multiprocessing.get_context("fork")
        self._events, events_tx = ctx.Pipe(duplex=False)
        stop_rx, self._stop = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_vehicle_main, name="sim-vehicle", daemon=True,
                                 args=(make, events_tx, stop_rx, (self._events, self._stop)))
        self._proc.start()
        events_tx.close()
        stop_rx.close()
        try:
            first = self._events.recv() if self._events.poll(VEHICLE_START_S) else None
        except (EOFError, OSError):
            first = None
        if first is None or first[0] != "started":
            self.stop()
            why = first[1] if first is not None else (
                f"no answer in {VEHICLE_START_S:g} s (exit code {self._proc.exitcode})")
            if isinstance(why, BaseException):
                raise why  # the constructor's own error (a bad parameter, ...), as in a thread
            raise UdeOffboardError(f"the simulated vehicle did not start: {why}")

    def __call__(self) -> list[tuple[float, str, str]]:
        out = []
        try:
            while self._events.poll(0):
                msg = self._events.recv()
                if msg[0] == "touchdown":
                    out.append(_touchdown_event(*msg[1:]))
                elif msg[0] == "error":
                    raise UdeOffboardError(f"the simulated vehicle failed: {msg[1]}")
        except (EOFError, OSError):  # the child has ended: nothing more to come
            pass
        return out

    def stop(self) -> None:
        try:
            self._stop.send(None)
        except OSError:  # the child has gone already
            pass
        proc = self._proc
        proc.join(VEHICLE_STOP_S)
        if proc.is_alive():
            proc.terminate()
            proc.join(1.0)
        if proc.is_alive():
            proc.kill()
            proc.join()
        self._events.close()
        self._stop.close()


def fly_simulated(spec_args: dict[str, Any], scenario_: str | Scenario, seed: int = 0,
                  lockstep: bool = True, status: Callable[[str], None] | None = None,
                  params: ControllerParams | None = None,
                  extra_metadata: dict[str, Any] | None = None,
                  stack: str = "mambo", vehicle_params: dict[str, float] | None = None,
                  vehicle_process: bool | None = None,
                  placement: Placement = "auto") -> FlightResult:
    """Fly against the bundled simulated vehicle on loopback UDP.

    `spec_args` are FlightSpec fields other than `connect`; `scenario_` is a bundled
    scenario's name, a TOML path or a Scenario. `stack` is the flight stack the vehicle
    plays ("mambo", "px4" or "ardupilot": sim_vehicle/flight_stack.py), `vehicle_params`
    its parameter overrides (e.g. {"GUID_OPTIONS": 8, "ATC_ANGLE_BOOST": 0}).
    `vehicle_process`: the vehicle in a child process where possible, or in a thread of
    this process (False: a caller that inspects the SimVehicle object); None: a process on
    the wall clock, a thread in lockstep (the module docstring says why). `placement`: a
    lockstep flight with the vehicle in a thread keeps both threads on one CPU and its log
    writer on the others (flight/cpu_placement.py: "auto" when CPUs are idle, "pinned",
    "free")."""
    port = _free_udp_port()
    if lockstep:
        spec_args = {"stale_s": LOCKSTEP_STALE_S, **spec_args}
    spec = FlightSpec(connect=f"udpin:127.0.0.1:{port}", **spec_args)
    params = params or resolve_params(spec.config_path, spec.preset, spec.controller)
    sc = scenario(scenario_)
    # A signed flight signs both ends with the spec's key (the vehicle refuses unsigned,
    # wrongly signed and replayed frames as the companion does; docs/px4-compat.md §13).
    key = read_signing_key(spec.signing_key_file) if spec.signing_key_file else None

    def make() -> SimVehicle:
        return SimVehicle(f"udpout:127.0.0.1:{port}", scenario=sc, vehicle=params.vehicle,
                          lockstep=lockstep, seed=seed, lockstep_timeout_s=LOCKSTEP_STALE_S,
                          signing_key=key, stack=stack, params=vehicle_params)

    sims: list[SimVehicle] = []
    procs: list[_VehicleProcess] = []
    if vehicle_process is None:
        vehicle_process = not lockstep
    in_child = vehicle_process and _fork_available()
    touchdowns: Callable[[], list[tuple[float, str, str]]] = _Touchdowns(sims)

    def start_vehicle(_: Link) -> None:
        if in_child:
            procs.append(_VehicleProcess(make))
        else:
            sims.append(make().start())

    def external_events() -> list[tuple[float, str, str]]:
        return procs[0]() if procs else touchdowns()

    clock = SessionClock.VEHICLE if lockstep else SessionClock.WALL
    described = scenario_ if isinstance(scenario_, str) else sc.as_dict()
    extra = {"simulation": {"scenario": described, "seed": seed, "lockstep": lockstep,
                            "session_clock": str(clock), "stack": stack},
             **(extra_metadata or {})}
    try:
        with lockstep_placement(placement if lockstep and not in_child else "free"):
            return fly(spec, params, status=status, extra_metadata=extra,
                       on_link_open=start_vehicle, session_clock=clock,
                       external_events=external_events)
    finally:
        for proc in procs:
            proc.stop()
        for sim in sims:
            sim.stop()
