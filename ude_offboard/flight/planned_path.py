"""The planned path of a flight, for Foxglove's 3D panel (`/reference/path`, docs/design.md §6).

A flight plan's reference is a function of mission time once the flight has started (the
take-off path begins where the vehicle is, `FlightPlan.reference`), so the whole path is
known then and is logged once, as one foxglove.PosesInFrame. It is sampled from a copy of
the plan: flying it is not disturbed. A mission whose reference follows the flight (the toss
recovery: its stages wait for the vehicle) has no plan to draw: the path is empty, and the
live reference pose (`/pose/reference`) shows where it goes.
"""

from __future__ import annotations

import copy

from ude_offboard.control import Measurement
from ude_offboard.control.quaternion import Quat, from_euler_zyx
from ude_offboard.control.sequence import FlightPlan
from ude_offboard.control.types import Mission
from ude_offboard.control.vec import Vec3

PATH_STEP_S = 0.05  # 20 Hz: smooth at the Lissajous' 1 m/s, ~1400 poses for a 60 s demo


def planned_path(mission: Mission, meas: Measurement, plan_s: float,
                 step_s: float = PATH_STEP_S) -> list[tuple[Vec3, Quat]]:
    """(NED position, heading as an FRD -> NED quaternion) every ``step_s`` of mission time
    over [0, plan_s], for a mission that has just been started with the measurement
    ``meas`` (flight/spec.py start_mission); empty for missions that are not flight plans."""
    if not isinstance(mission, FlightPlan) or not plan_s > 0.0 or not step_s > 0.0:
        return []
    plan = copy.deepcopy(mission)
    steps = int(plan_s / step_s)
    out: list[tuple[Vec3, Quat]] = []
    for k in range(steps + 1):
        ref = plan.reference(min(k * step_s, plan_s), meas)
        out.append((ref.pos_ned_m, from_euler_zyx(0.0, 0.0, ref.yaw_rad)))
    return out
