"""The identification flight's plan: take off, hover, then attitude doublets axis by axis.

`ude-offboard identify` (docs/design.md §13) measures the flight stack's closed attitude loop
as the companion's outer loop sees it on `--output attitude`: from the attitude it sends
(SET_ATTITUDE_TARGET) to the attitude it gets back (ATTITUDE_QUATERNION), link included.
The position UDE keeps flying the hover throughout; a doublet is a body-axis rotation
composed onto its commanded attitude, q_cmd = q_m (x) q(axis, +-a) (the paper's q_m of
eq. (14) stays the hover's), so the vehicle drifts only by what a short tilt gives and the
position loop takes it back between doublets. Each doublet is +a for `half_s`, -a for
`half_s`, then `gap_s` of hover for the response to settle; roll and pitch at `amplitude`,
yaw at `yaw_amplitude` (the yaw loop is slower and its angle error cheaper).

Safety: the flight's own geofence (tightened about the hover point by the caller) still
aborts and lands; here a measured tilt beyond `max_tilt` stops the doublets for good and
sets `abort_reason`, which the runner treats as a geofence breach (stop and land).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import check_positive
from ude_offboard.control.quaternion import IDENTITY, Quat
from ude_offboard.control.sequence import FlightPlan
from ude_offboard.control.types import Command, Measurement, Reference
from ude_offboard.errors import ConfigError

AXES = ("roll", "pitch", "yaw")
_UNIT = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class DoubletParams:
    """The doublets of an identification flight (`identify --amplitude-deg` etc.)."""

    amplitude_deg: float = 5.0        # roll and pitch
    yaw_amplitude_deg: float = 10.0
    half_s: tuple[float, float, float] = (0.5, 0.5, 1.0)  # per axis: each sign this long
    gap_s: float = 2.0                # hover after each doublet (the response settles)
    settle_s: float = 3.0             # hover before the first doublet
    repeats: int = 2                  # doublets per axis
    axes: tuple[str, ...] = AXES
    max_tilt_deg: float = 20.0        # measured tilt beyond this aborts (stop and land)

    def __post_init__(self) -> None:
        for key in ("amplitude_deg", "yaw_amplitude_deg", "gap_s", "settle_s"):
            check_positive(f"identify.{key}", getattr(self, key))
        if not 0 < self.amplitude_deg <= 15 or not 0 < self.yaw_amplitude_deg <= 30:
            raise ConfigError("identify.amplitude_deg", "0 < roll/pitch <= 15 deg and yaw <= 30 "
                              "deg (small angles: the fit is linear)",
                              (self.amplitude_deg, self.yaw_amplitude_deg))
        for h in self.half_s:
            check_positive("identify.half_s", h)
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ConfigError("identify.repeats", "an integer >= 1", self.repeats)
        if not self.axes or any(a not in AXES for a in self.axes) or \
                len(set(self.axes)) != len(self.axes):
            raise ConfigError("identify.axes", f"distinct names among {list(AXES)}", self.axes)
        if self.max_tilt_deg <= 2 * self.amplitude_deg:
            raise ConfigError("identify.max_tilt_deg", f"> twice the amplitude "
                              f"({2 * self.amplitude_deg:g} deg)", self.max_tilt_deg)


@dataclass(frozen=True, slots=True)
class Doublet:
    axis: int          # 0 roll, 1 pitch, 2 yaw (body axes)
    start_s: float     # mission time of its start
    half_s: float
    amplitude_rad: float

    @property
    def end_s(self) -> float:
        """When its input is back to zero."""
        return self.start_s + 2.0 * self.half_s

    def offset_rad(self, t_s: float) -> float:
        if self.start_s <= t_s < self.start_s + self.half_s:
            return self.amplitude_rad
        if self.start_s + self.half_s <= t_s < self.end_s:
            return -self.amplitude_rad
        return 0.0


def doublets(p: DoubletParams) -> list[Doublet]:
    """The schedule, in mission time (0 = the hover's start)."""
    out: list[Doublet] = []
    t = p.settle_s
    for name in p.axes:
        axis = AXES.index(name)
        amp = math.radians(p.yaw_amplitude_deg if axis == 2 else p.amplitude_deg)
        for _ in range(p.repeats):
            d = Doublet(axis, t, p.half_s[axis], amp)
            out.append(d)
            t = d.end_s + p.gap_s
    return out


def schedule_span_s(p: DoubletParams) -> float:
    """Mission time from the hover's start to the last doublet's settling."""
    return doublets(p)[-1].end_s + p.gap_s


class IdentificationPlan(FlightPlan):
    """A FlightPlan (take-off, settle) around a hover whose commands carry the doublets."""

    def __init__(self, hover: object, params: DoubletParams) -> None:
        super().__init__(hover, ramp_s=0.0)  # type: ignore[arg-type]
        self.probe = params
        self.schedule = doublets(params)
        self.abort_reason: str | None = None

    def reset(self) -> None:
        super().reset()
        self.abort_reason = None

    def reference(self, t_s: float, meas: Measurement) -> Reference:
        ref = super().reference(t_s, meas)
        tilt = math.degrees(qm.tilt_rad(meas.q_wxyz))
        if self.abort_reason is None and t_s >= self.mission_start_s and \
                tilt > self.probe.max_tilt_deg:
            self.abort_reason = (f"tilt {tilt:.1f} deg beyond the identification bound "
                                 f"{self.probe.max_tilt_deg:g} deg")
        return ref

    def attitude_probe(self, t_s: float) -> Quat:
        """The rotation composed onto the commanded attitude at plan time `t_s`."""
        if self.abort_reason is not None:
            return IDENTITY
        t_m = t_s - self.mission_start_s
        for d in self.schedule:
            if d.start_s <= t_m < d.end_s:
                return qm.from_axis_angle(_UNIT[d.axis], d.offset_rad(t_m))
        return IDENTITY


def probed(cmd: Command, probe: Quat) -> Command:
    """The command with the doublet's rotation composed onto its attitude (body frame)."""
    if probe == IDENTITY or not cmd.valid:
        return cmd
    q = qm.normalize(qm.multiply(cmd.q_m_wxyz, probe))
    return Command(thrust_n=cmd.thrust_n, torque_frd_nm=cmd.torque_frd_nm, q_m_wxyz=q,
                   omega_m_frd_rad_s=cmd.omega_m_frd_rad_s, valid=cmd.valid,
                   saturated=cmd.saturated)


def axis_angles(qs: Sequence[Quat]) -> list[tuple[float, float, float]]:
    """Roll, pitch, yaw (ZYX Euler, yaw unwrapped) of attitudes near level: the per-axis
    angles the fit compares."""
    out: list[tuple[float, float, float]] = []
    prev = None
    for q in qs:
        r, p, y = qm.to_euler_zyx(q)
        if prev is not None:
            y = prev + math.remainder(y - prev, 2.0 * math.pi)
        prev = y
        out.append((r, p, y))
    return out
