"""Flying: the flight options and missions (spec), the control loop (runner), replays of a
log (replay) and flights against the bundled simulated vehicle (simulated).

`simulated` is not imported here: it is the one module that imports sim_vehicle, and a
companion flying a real vehicle does not need it. The names below are imported on first use
(PEP 562): the report needs `flight.verdict` alone, not the runner and the link behind it
(docs/design.md §7.2)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ude_offboard.lazy_exports import lazy_exports

_WHERE = {
    "FlightResult": "runner",
    "Runner": "runner",
    "SessionClock": "runner",
    "fly": "runner",
    "FlightSpec": "spec",
    "MissionKind": "spec",
    "build_mission": "spec",
    "control_step": "spec",
    "flight_default": "spec",
}

__all__ = [
    "FlightResult",
    "FlightSpec",
    "MissionKind",
    "Runner",
    "SessionClock",
    "build_mission",
    "control_step",
    "flight_default",
    "fly",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

if TYPE_CHECKING:
    from ude_offboard.flight.runner import FlightResult, Runner, SessionClock, fly
    from ude_offboard.flight.spec import (
        FlightSpec,
        MissionKind,
        build_mission,
        control_step,
        flight_default,
    )
