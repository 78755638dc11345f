"""Flights against the bundled simulated vehicle on loopback UDP: the one module of the
companion that imports `sim_vehicle` (tests/test_layers.py enforces it).

The vehicle runs in a thread of this process. In lockstep its clock waits for our setpoints,
and the companion's session runs on the vehicle's clock, so a seed fixes the whole flight
whatever the speed of the machine (set-up, activation time, every command).
"""

from __future__ import annotations

import dataclasses
import socket
from collections.abc import Callable, Mapping
from typing import Any

from sim_vehicle.endpoint import SimVehicle
from sim_vehicle.scenario import Scenario, load_scenario
from sim_vehicle.sensors import SensorParams
from ude_offboard.config import DEFAULT_SCENARIO, read_signing_key, resolve_params, scenario_path
from ude_offboard.control.params import ControllerParams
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


class _Touchdowns:
    """Polled by the runner every loop: the simulated vehicle's arrivals on the ground after
    it has flown (the physics' truth, which a companion on a real vehicle does not have)."""

    def __init__(self, sims: list[SimVehicle]) -> None:
        self.sims = sims
        self._airborne = False
        self._seen: object = None

    def __call__(self) -> list[tuple[float, str, str]]:
        if not self.sims:
            return []
        plant = self.sims[0].plant
        td = plant.touchdown
        if not self._airborne:
            self._airborne = not plant.body.landed
            self._seen = td
            return []
        if td is None or td is self._seen:
            return []
        self._seen = td
        return [(td.t_s, GROUND_CONTACT_EVENT,
                 f"the simulated vehicle touched the ground at t = {td.t_s:.2f} s at "
                 f"{td.speed_m_s:.2f} m/s" + (" (hard)" if td.hard else ""))]


def fly_simulated(spec_args: dict[str, Any], scenario_: str | Scenario, seed: int = 0,
                  lockstep: bool = True, status: Callable[[str], None] | None = None,
                  params: ControllerParams | None = None,
                  extra_metadata: dict[str, Any] | None = None,
                  stack: str = "mambo", vehicle_params: dict[str, float] | None = None
                  ) -> FlightResult:
    """Fly against the bundled simulated vehicle on loopback UDP (the vehicle in a thread).

    `spec_args` are FlightSpec fields other than `connect`; `scenario_` is a bundled
    scenario's name, a TOML path or a Scenario. `stack` is the flight stack the vehicle
    plays ("mambo", "px4" or "ardupilot": sim_vehicle/flight_stack.py), `vehicle_params`
    its parameter overrides (e.g. {"GUID_OPTIONS": 8, "ATC_ANGLE_BOOST": 0})."""
    port = _free_udp_port()
    if lockstep:
        spec_args = {"stale_s": LOCKSTEP_STALE_S, **spec_args}
    spec = FlightSpec(connect=f"udpin:127.0.0.1:{port}", **spec_args)
    params = params or resolve_params(spec.config_path, spec.preset, spec.controller)
    sc = scenario(scenario_)
    sims: list[SimVehicle] = []
    # A signed flight signs both ends with the spec's key (the vehicle refuses unsigned,
    # wrongly signed and replayed frames as the companion does; docs/px4-compat.md §13).
    key = read_signing_key(spec.signing_key_file) if spec.signing_key_file else None

    def start_vehicle(_: Link) -> None:
        sim = SimVehicle(f"udpout:127.0.0.1:{port}", scenario=sc, vehicle=params.vehicle,
                         lockstep=lockstep, seed=seed, lockstep_timeout_s=LOCKSTEP_STALE_S,
                         signing_key=key, stack=stack, params=vehicle_params)
        sim.start()
        sims.append(sim)

    clock = SessionClock.VEHICLE if lockstep else SessionClock.WALL
    described = scenario_ if isinstance(scenario_, str) else sc.as_dict()
    extra = {"simulation": {"scenario": described, "seed": seed, "lockstep": lockstep,
                            "session_clock": str(clock), "stack": stack},
             **(extra_metadata or {})}
    try:
        return fly(spec, params, status=status, extra_metadata=extra,
                   on_link_open=start_vehicle, session_clock=clock,
                   external_events=_Touchdowns(sims))
    finally:
        for sim in sims:
            sim.stop()
