"""Is a mission flyable? Its reference checked against the geofence and the vehicle's speed
and acceleration limits before take-off (pure: it evaluates the mission, it flies nothing).

The reference is sampled every `step_s` of mission time and, for a CSV trajectory, also at
every row and at points inside every segment (so a 1 m step in 1e-12 s is seen however short
its segment), and the mean speed between rows is checked as well: a spline through the rows
is at least that fast somewhere.
"""

from __future__ import annotations

import math

from ude_offboard.control.missions import CsvTrajectory
from ude_offboard.control.params import GeofenceParams, VehicleParams
from ude_offboard.control.types import Measurement, Mission
from ude_offboard.errors import ConfigError

SAMPLE_STEP_S = 0.05
POINTS_PER_SEGMENT = 8


def _norm(v: tuple[float, float, float]) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def sample_times(mission: Mission, duration_s: float, step_s: float = SAMPLE_STEP_S
                 ) -> list[float]:
    n = max(1, math.ceil(duration_s / step_s))
    times = [k * duration_s / n for k in range(n + 1)]
    if isinstance(mission, CsvTrajectory):
        b = mission.knots_s
        t0 = mission.start_time_s
        for i in range(len(b) - 1):
            times += [t0 + b[i] + (b[i + 1] - b[i]) * k / POINTS_PER_SEGMENT
                      for k in range(POINTS_PER_SEGMENT)]
        times.append(t0 + b[-1])
    return sorted(times)


def check_mission(mission: Mission, duration_s: float, vehicle: VehicleParams,
                  fence: GeofenceParams | None, source: str = "mission") -> None:
    """ConfigError naming the first mission time at which the reference leaves the fence or
    asks for more speed or acceleration than the vehicle's limits."""
    if isinstance(mission, CsvTrajectory):
        for i, speed in enumerate(mission.row_speeds_m_s()):
            if not speed <= vehicle.speed_max_m_s:
                raise ConfigError(f"{source} rows {i + 1}-{i + 2}",
                                  f"a speed <= vehicle.speed_max_m_s ({vehicle.speed_max_m_s:g}"
                                  " m/s)", f"{speed:.3g} m/s between the rows")
    meas = Measurement()
    for t in sample_times(mission, duration_s):
        ref = mission.reference(t, meas)
        if ref.attitude_wxyz is not None:
            continue  # attitude-only flight: no position reference
        where = f"{source} at t = {t:.3f} s"
        if fence is not None:
            why = fence.breach(ref.pos_ned_m)
            if why is not None:
                raise ConfigError(where, "a reference inside the geofence", why)
        speed, acc = _norm(ref.vel_ned_m_s), _norm(ref.acc_ned_m_s2)
        if not speed <= vehicle.speed_max_m_s:
            raise ConfigError(where, f"a speed <= vehicle.speed_max_m_s "
                              f"({vehicle.speed_max_m_s:g} m/s)", f"{speed:.3g} m/s")
        if not acc <= vehicle.accel_max_m_s2:
            raise ConfigError(where, f"an acceleration <= vehicle.accel_max_m_s2 "
                              f"({vehicle.accel_max_m_s2:g} m/s^2)", f"{acc:.3g} m/s^2")
    mission.reset()  # the checks stepped its stages: it flies from the start
