"""A simulated Parrot Mambo that speaks MAVLink like PX4, for testing offboard control.

The library surface (docs/design.md §5, "Library use" in the README):

- `Plant`: the vehicle's physics (rigid body, rotors and motor lag, wind, sensors), stepped
  by whoever flies it: `plant.measurement` -> `Cascade.update` -> `plant.step(dt, F, tau)`.
- `Scenario`, `InitialState`, `load_scenario`: what the vehicle meets (configs/scenarios/).
- `SensorSample` (`.to_measurement()`), `SensorParams`: what the sensors read, and how.
- `SimVehicle`: the plant behind a PX4-like MAVLink endpoint on UDP, on a thread (the
  `sim-vehicle` command runs one).
- `vehicle_from_config`: the `[vehicle]` table of a config (a path or a bundled name).

The names are resolved on first use (PEP 562), so importing one part (`sim_vehicle.dynamics`)
does not load the MAVLink endpoint and pymavlink.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the same names, for type checkers and tests/test_layers.py
    from sim_vehicle.endpoint import SimVehicle
    from sim_vehicle.plant import Plant
    from sim_vehicle.scenario import InitialState, Scenario, load_scenario
    from sim_vehicle.sensors import SensorParams, SensorSample
    from sim_vehicle.vehicle import vehicle_from_config

_EXPORTS = {
    "InitialState": "sim_vehicle.scenario",
    "Plant": "sim_vehicle.plant",
    "Scenario": "sim_vehicle.scenario",
    "SensorParams": "sim_vehicle.sensors",
    "SensorSample": "sim_vehicle.sensors",
    "SimVehicle": "sim_vehicle.endpoint",
    "load_scenario": "sim_vehicle.scenario",
    "vehicle_from_config": "sim_vehicle.vehicle",
}

__all__ = [
    "InitialState",
    "Plant",
    "Scenario",
    "SensorParams",
    "SensorSample",
    "SimVehicle",
    "load_scenario",
    "vehicle_from_config",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(module), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
