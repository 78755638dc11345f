"""Toss recovery: the five-stage state machine of the paper's Case I (Section V.C.1).

Stages, as written in the paper (thresholds are TossParams; the bundled presets hold the paper's):

1. launch detection: motors off. ||a||, the norm of the accelerometer (specific force,
   Measurement.accel_frd_m_s2) averaged over the last 20 ms (by time: every sample with
   t_s >= now - 20 ms, and only once that much history exists), drops below 3 m/s^2 (free
   fall) -> stage 2.
2. attitude control to level: Reference.attitude_wxyz = q_r = [1 0 0 0], thrust_n = F = m g
   (attitude-only mode of the cascade). The reference model must start at the measured
   attitude and rate; the cascade does this whenever attitude-only flight starts after a
   reset() (see "runner contract"). When |roll| < 10 deg and |pitch| < 10 deg (ZYX Euler
   angles of the measured attitude) and |omega_1| < 1 rad/s and |omega_2| < 1 rad/s
   (body roll and pitch rates) -> stage 3.
3. height hold: axis_modes ("off", "off", "pos"), xi_r3 = -1 m (1 m above the ground,
   NED), v_r = a_r = 0. Horizontally "off" means no feedback, so the horizontal force is
   zero and the vehicle stays level. When |v_3| < 0.5 m/s -> stage 4.
4. horizontal velocity to zero: axis_modes ("vel", "vel", "pos"), v_r = 0 ("only velocity
   measurements feeding to the controllers"). When |v_1| <= 0.2 and |v_2| <= 0.2 m/s ->
   stage 5.
5. full position hold at the horizontal position measured at this switch and -1 m.

Choices the paper leaves open:
- q_r = [1 0 0 0] fixes the heading at 0 (north) as well; stages 3-5 keep yaw_rad = 0 so
  the attitude reference does not jump at the stage 2 -> 3 switch.
- Stages are entered one per control step at most and never left (the machine only moves
  forward); each entry time (mission time) is kept in `stage_times_s`.
- Before launch (stage 1) the reference is the measured attitude with thrust_n = 0 and
  `motors_enabled` is False.
- In stages 3 and 4 the horizontal reference position (ignored by the "off"/"vel" axes) is
  the measured one, so logged horizontal errors read zero until stage 5.
- A non-finite measurement never causes a transition (stage 1 also skips the sample).

Runner contract (what the loop around this mission must do):
- while `motors_enabled` is False, command zero thrust and zero torque (motors stopped)
  and keep the cascade reset (call `reset()` on it); the cascade's first step in stage 2 then
  starts its reference model at the measured attitude and rate (paper: "the initial
  conditions of the nonlinear reference model are set as the current orientations of the
  quadrotor when the second stage is initiated");
- feed every measurement with the vehicle's time, so the 20 ms window is in vehicle time.
"""

from __future__ import annotations

import math
from collections import deque

from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import TossParams, VehicleParams, check_positive
from ude_offboard.control.types import Measurement, Reference, StagedMission
from ude_offboard.control.vec import ZERO3, is_finite

__all__ = ["STAGE_NAMES", "TossParams", "TossRecovery"]

STAGE_NAMES = {
    1: "launch detection",
    2: "attitude",
    3: "height",
    4: "horizontal velocity",
    5: "position hold",
}

LEVEL: qm.Quat = (1.0, 0.0, 0.0, 0.0)


class TossRecovery(StagedMission):
    """Mission: `reference(t_s, meas)` advances the stage machine and returns its reference."""

    STAGE_NAMES = STAGE_NAMES

    def __init__(self, params: TossParams, vehicle: VehicleParams, *,
                 hold_duration_s: float | None = None) -> None:
        self.params = params
        self.vehicle = vehicle
        self.hold_duration_s = (None if hold_duration_s is None
                                else check_positive("mission.toss.hold_duration_s",
                                                    hold_duration_s))
        self._level_rad = math.radians(self.params.level_angle_deg)
        self.reset()

    def reset(self) -> None:
        self._stage = 1
        self._accel: deque[tuple[float, float]] = deque()
        self._t_first: float | None = None
        self._t_last: float | None = None
        self.accel_norm_avg_m_s2: float | None = None
        self.stage_times_s: dict[int, float] = {}
        self.hold_pos_ned_m = (0.0, 0.0, -self.params.height_m)
        self._last_pos = (0.0, 0.0, 0.0)  # last finite measured position
        self._done = False

    @property
    def motors_enabled(self) -> bool:
        """False before launch: the runner then sends zero thrust (runner contract)."""
        return self._stage >= 2

    def _launch_detected(self, t_s: float, accel) -> bool:
        if self._t_last is not None and t_s < self._t_last:
            # Time went backwards (a new clock): start the window again.
            self._accel.clear()
            self._t_first = None
        self._t_last = t_s
        if not (math.isfinite(t_s) and is_finite(accel)):
            return False
        if self._t_first is None:
            self._t_first = t_s
        self._accel.append((t_s, math.sqrt(accel[0] ** 2 + accel[1] ** 2 + accel[2] ** 2)))
        window = self.params.launch_window_s
        start = t_s - window - 1e-9
        while self._accel and self._accel[0][0] < start:
            self._accel.popleft()
        avg = sum(a for _, a in self._accel) / len(self._accel)
        self.accel_norm_avg_m_s2 = avg
        if t_s - self._t_first < window - 1e-9:
            return False  # less than a full window of history
        return avg < self.params.launch_accel_m_s2

    def _enter(self, stage: int, t_s: float) -> None:
        self._stage = stage
        self.stage_times_s[stage] = t_s

    def reference(self, t_s: float, meas: Measurement) -> Reference:
        p = self.params
        z_ref = -p.height_m
        st = self._stage
        ok = meas.is_finite() and math.isfinite(t_s)
        if ok:
            self._last_pos = meas.pos_ned_m
        if st == 1:
            if self._launch_detected(t_s, meas.accel_frd_m_s2):
                self._enter(2, t_s)
        elif not ok:
            pass  # no decision on a bad sample
        elif st == 2:
            roll, pitch, _ = qm.to_euler_zyx(meas.q_wxyz)
            w = meas.omega_frd_rad_s
            if (abs(roll) < self._level_rad and abs(pitch) < self._level_rad
                    and abs(w[0]) < p.level_rate_rad_s and abs(w[1]) < p.level_rate_rad_s):
                self._enter(3, t_s)
        elif st == 3:
            if abs(meas.vel_ned_m_s[2]) < p.vz_max_m_s:
                self._enter(4, t_s)
        elif st == 4:
            v = meas.vel_ned_m_s
            if abs(v[0]) <= p.vxy_max_m_s and abs(v[1]) <= p.vxy_max_m_s:
                self.hold_pos_ned_m = (meas.pos_ned_m[0], meas.pos_ned_m[1], z_ref)
                self._enter(5, t_s)
        st = self._stage
        x, y, _ = self._last_pos
        if st == 1:
            return Reference(pos_ned_m=meas.pos_ned_m, attitude_wxyz=meas.q_wxyz, thrust_n=0.0,
                             axis_modes=("off", "off", "off"))
        if st == 2:
            return Reference(pos_ned_m=meas.pos_ned_m, attitude_wxyz=LEVEL,
                             thrust_n=self.vehicle.hover_thrust_n,
                             axis_modes=("off", "off", "off"))
        if st == 3:
            return Reference(pos_ned_m=(x, y, z_ref), vel_ned_m_s=ZERO3,
                             axis_modes=("off", "off", "pos"))
        if st == 4:
            return Reference(pos_ned_m=(x, y, z_ref), vel_ned_m_s=ZERO3,
                             axis_modes=("vel", "vel", "pos"))
        if self.hold_duration_s is not None and t_s - self.stage_times_s[5] >= self.hold_duration_s:
            self._done = True
        return Reference(pos_ned_m=self.hold_pos_ned_m, axis_modes=("pos", "pos", "pos"))
