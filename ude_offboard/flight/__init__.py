"""Flying: the flight options and missions (spec), the control loop (runner), replays of a
log (replay) and flights against the bundled simulated vehicle (simulated).

`simulated` is not imported here: it is the one module that imports sim_vehicle, and a
companion flying a real vehicle does not need it."""

from ude_offboard.flight.runner import FlightResult, Runner, SessionClock, fly
from ude_offboard.flight.spec import (
    FlightSpec,
    MissionKind,
    build_mission,
    control_step,
    flight_default,
)

__all__ = ["FlightResult", "FlightSpec", "MissionKind", "Runner", "SessionClock",
           "build_mission", "control_step", "flight_default", "fly"]
