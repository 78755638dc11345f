"""Flight plans around a mission: take off from wherever the vehicle is, then fly it.

A mission such as the paper's Lissajous starts at its first point with a non-zero velocity;
handing over from a hover there would be a velocity step. `FlightPlan` therefore
1. takes off along a minimum-jerk path from the position captured at activation to the
   mission's first point (`takeoff_s`), holds it (`settle_s`), then
2. starts the mission with a smooth time warp tau(t) whose rate tau' rises from 0 to 1 along a
   minimum-jerk profile over `ramp_s` (reference, velocity and acceleration stay continuous:
   v = v_m(tau) tau', a = a_m(tau) tau'^2 + v_m(tau) tau''), and then runs it at full speed.

The mission clock lags the plan clock by a constant ramp_s / 2 after the ramp. Stage names
("takeoff", "settle", "ramp", then the mission's own) are reported for the log and report.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ude_offboard.control.types import Measurement, Mission, Reference
from ude_offboard.control.vec import Vec3

# The plan's own stages before the mission runs at full rate; reports leave them out of the
# tracking window.
TAKEOFF, SETTLE, RAMP = "takeoff", "settle", "ramp"
PREPARATION_STAGES = (TAKEOFF, SETTLE, RAMP)


def min_jerk(s: float) -> tuple[float, float, float]:
    """Minimum-jerk blend 10s^3 - 15s^4 + 6s^5 on [0, 1] and its first two derivatives."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    s2 = s * s
    return (
        s2 * s * (10.0 - 15.0 * s + 6.0 * s2),
        s2 * (30.0 - 60.0 * s + 30.0 * s2),
        s * (60.0 - 180.0 * s + 120.0 * s2),
    )


def warp_time(t_s: float, ramp_s: float) -> tuple[float, float, float]:
    """tau, tau', tau'' with tau' = min_jerk(t / ramp_s): starts at rest, ends at unit rate."""
    if ramp_s <= 0.0:
        return t_s, 1.0, 0.0
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0
    if t_s >= ramp_s:
        return t_s - 0.5 * ramp_s, 1.0, 0.0
    s = t_s / ramp_s
    # tau = ramp * integral_0^s min_jerk(u) du = ramp * (2.5 s^4 - 3 s^5 + s^6).
    s4 = s ** 4
    tau = ramp_s * s4 * (2.5 - 3.0 * s + s * s)
    rate, drate, _ = min_jerk(s)
    return tau, rate, drate / ramp_s


@dataclass
class FlightPlan:
    mission: Mission
    takeoff_s: float = 4.0
    settle_s: float = 2.0
    ramp_s: float = 4.0
    stage: int = 0
    stage_name: str = TAKEOFF
    done: bool = False
    motors_enabled: bool = True
    # Where the mission's (0, 0, 0) is, NED: the local origin, or the take-off point
    # (`fly --origin takeoff`, set when the flight starts: flight/spec.py start_mission).
    origin_ned_m: Vec3 = (0.0, 0.0, 0.0)
    _start: Vec3 | None = None

    def _placed(self, ref: Reference) -> Reference:
        o = self.origin_ned_m
        if o == (0.0, 0.0, 0.0):
            return ref
        p = ref.pos_ned_m
        return replace(ref, pos_ned_m=(p[0] + o[0], p[1] + o[1], p[2] + o[2]))

    def reset(self) -> None:
        self.mission.reset()
        self.stage, self.stage_name, self.done, self._start = 0, TAKEOFF, False, None

    @property
    def mission_start_s(self) -> float:
        """Plan time at which the mission's own clock starts (its t = 0)."""
        return self.takeoff_s + self.settle_s

    def reference(self, t_s: float, meas: Measurement) -> Reference:
        if self._start is None:
            self._start = meas.pos_ned_m
        t_m = t_s - self.mission_start_s
        if t_m < 0.0:
            first = self._placed(self.mission.reference(0.0, meas))
            s, ds, dds = min_jerk(t_s / self.takeoff_s) if self.takeoff_s > 0 else (1.0, 0.0, 0.0)
            k = 1.0 / self.takeoff_s if self.takeoff_s > 0 else 0.0
            a, b = self._start, first.pos_ned_m
            d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
            self.stage, self.stage_name = (0, TAKEOFF) if t_s < self.takeoff_s else (0, SETTLE)
            return replace(
                first,
                pos_ned_m=(a[0] + s * d[0], a[1] + s * d[1], a[2] + s * d[2]),
                vel_ned_m_s=(ds * k * d[0], ds * k * d[1], ds * k * d[2]),
                acc_ned_m_s2=(dds * k * k * d[0], dds * k * k * d[1], dds * k * k * d[2]),
                axis_modes=("pos", "pos", "pos"),
                attitude_wxyz=None,
                thrust_n=None,
            )
        tau, rate, drate = warp_time(t_m, self.ramp_s)
        ref = self._placed(self.mission.reference(tau, meas))
        self.stage, self.done = self.mission.stage, self.mission.done
        self.stage_name = RAMP if t_m < self.ramp_s else self.mission.stage_name
        if rate == 1.0 and drate == 0.0:
            return ref
        v, a = ref.vel_ned_m_s, ref.acc_ned_m_s2
        r2 = rate * rate
        return replace(
            ref,
            vel_ned_m_s=(v[0] * rate, v[1] * rate, v[2] * rate),
            acc_ned_m_s2=(a[0] * r2 + v[0] * drate, a[1] * r2 + v[1] * drate,
                          a[2] * r2 + v[2] * drate),
        )
