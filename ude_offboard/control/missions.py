"""References to fly (pure: no files, no clock): hover, the paper's Lissajous, a CSV spline.

A mission turns mission time `t_s` (seconds, from the vehicle's clock; the runner decides
where zero is) and the latest measurement into a `Reference` for the cascade. The paper
assumes references "bounded and continuously differentiable up to their second order time
derivatives" (Section II.C), so every mission here supplies position, velocity and
acceleration consistently:

- `Hover`: a constant point and heading (zero velocity and acceleration).
- `Lissajous`: Cases II and III, xi_r = [sin(0.5 t), sin(0.25 t), -1] m (Section V.C.2),
  with its analytic first and second derivatives; centre, amplitudes, frequencies,
  altitude and start time are configurable, and before the start time the reference holds
  the curve's first point at rest.
- `CsvTrajectory`: rows `t, x, y, z, yaw` (NED metres, radians; a header is optional, and a
  header naming the last column `yaw_deg` switches it to degrees) through a C2 cubic
  spline. Choices:
    * boundary condition `clamped` by default (zero velocity at both ends), so the
      reference leaves the first point and arrives at the last one at rest and the hold
      after the end (last point, zero velocity) is continuous in velocity. `natural`
      (zero second derivative at the ends) is available; it is continuous in acceleration
      at the ends but not in velocity.
    * yaw is unwrapped (numpy.unwrap) before it is splined, so a heading crossing +/-pi
      turns the short way; the output yaw is wrapped back to [-pi, pi).
    * the spline is fitted once by scipy.interpolate.CubicSpline; its piecewise polynomial
      coefficients are copied to plain floats and evaluated with a bisection + Horner in
      the control step (about a microsecond, no numpy per step).
    * before the first time the first point is held, after the last the last point is held
      (zero velocity and acceleration) and `done` becomes True.
    * malformed input raises ConfigError naming the line; times must be strictly
      increasing.

Each is a `control.types.Mission`: `reference(t_s, meas) -> Reference`, `stage` (int),
`stage_name` (str), `done` (bool), `motors_enabled` (bool). The toss-recovery state machine
(toss_recovery.py) is also a Mission.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence

from ude_offboard.control.params import (
    check_finite,
    check_nonnegative,
    check_point,
    check_positive,
)
from ude_offboard.control.types import Measurement, Mission, Reference, StagedMission
from ude_offboard.control.vec import ZERO3, Vec3
from ude_offboard.errors import ConfigError

__all__ = ["CsvTrajectory", "Hover", "Lissajous", "Mission"]

MAX_CSV_ROWS = 20_000  # rows of a trajectory file; a flight of minutes needs far fewer


def _check_duration(key: str, value: float | None) -> float | None:
    return None if value is None else check_positive(key, value)


def _wrap_pi(a: float) -> float:
    """Angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Hover(StagedMission):
    """Hold a point (NED, m) and heading (rad). Done after `duration_s` if given."""

    STAGE_NAMES = ("hover",)

    def __init__(self, pos_ned_m: Sequence[float] = (0.0, 0.0, -1.0), yaw_rad: float = 0.0,
                 duration_s: float | None = None) -> None:
        self.pos_ned_m = check_point("mission.hover.pos_ned_m", pos_ned_m)
        self.yaw_rad = check_finite("mission.hover.yaw_rad", yaw_rad)
        self.duration_s = _check_duration("mission.hover.duration_s", duration_s)
        self._ref = Reference(pos_ned_m=self.pos_ned_m, yaw_rad=self.yaw_rad)
        self.reset()

    def reference(self, t_s: float, meas: Measurement | None = None) -> Reference:
        if self.duration_s is not None and t_s >= self.duration_s:
            self._done = True
        return self._ref


class Lissajous(StagedMission):
    """xi_r(t) = centre + [a1 sin(w1 tau), a2 sin(w2 tau), -altitude], tau = t - start.

    Defaults are the paper's Cases II/III curve: [sin(0.5 t), sin(0.25 t), -1] m. Stage 0
    ("hold start") before `start_time_s`: the curve's first point at rest; stage 1
    ("lissajous") after. Done after `duration_s` of tracking if given.
    """

    STAGE_NAMES = ("hold start", "lissajous")

    def __init__(self, *, center_ne_m: Sequence[float] = (0.0, 0.0), altitude_m: float = 1.0,
                 amplitude_m: Sequence[float] = (1.0, 1.0),
                 omega_rad_s: Sequence[float] = (0.5, 0.25), start_time_s: float = 0.0,
                 yaw_rad: float = 0.0, duration_s: float | None = None) -> None:
        p = "mission.lissajous."
        if len(center_ne_m) != 2 or len(amplitude_m) != 2 or len(omega_rad_s) != 2:
            raise ConfigError(p + "center_ne_m/amplitude_m/omega_rad_s", "2 numbers each",
                              (center_ne_m, amplitude_m, omega_rad_s))
        self.center_ne_m = (check_finite(p + "center_ne_m[0]", center_ne_m[0]),
                            check_finite(p + "center_ne_m[1]", center_ne_m[1]))
        self.altitude_m = check_finite(p + "altitude_m", altitude_m)
        self.amplitude_m = (check_finite(p + "amplitude_m[0]", amplitude_m[0]),
                            check_finite(p + "amplitude_m[1]", amplitude_m[1]))
        self.omega_rad_s = (check_finite(p + "omega_rad_s[0]", omega_rad_s[0]),
                            check_finite(p + "omega_rad_s[1]", omega_rad_s[1]))
        self.start_time_s = check_nonnegative(p + "start_time_s", start_time_s)
        self.yaw_rad = check_finite(p + "yaw_rad", yaw_rad)
        self.duration_s = _check_duration(p + "duration_s", duration_s)
        self.reset()

    def evaluate(self, tau_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """Position, velocity, acceleration (NED) at curve time tau (no hold)."""
        (cx, cy), (ax, ay), (wx, wy) = self.center_ne_m, self.amplitude_m, self.omega_rad_s
        sx, cx_ = math.sin(wx * tau_s), math.cos(wx * tau_s)
        sy, cy_ = math.sin(wy * tau_s), math.cos(wy * tau_s)
        pos = (cx + ax * sx, cy + ay * sy, -self.altitude_m)
        vel = (ax * wx * cx_, ay * wy * cy_, 0.0)
        acc = (-ax * wx * wx * sx, -ay * wy * wy * sy, 0.0)
        return pos, vel, acc

    def reference(self, t_s: float, meas: Measurement | None = None) -> Reference:
        tau = t_s - self.start_time_s
        if tau < 0.0:
            self._stage = 0
            pos, _, _ = self.evaluate(0.0)
            return Reference(pos_ned_m=pos, yaw_rad=self.yaw_rad)
        self._stage = 1
        if self.duration_s is not None and tau >= self.duration_s:
            self._done = True
        pos, vel, acc = self.evaluate(tau)
        return Reference(pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, yaw_rad=self.yaw_rad)


class CsvTrajectory(StagedMission):
    """A C2 cubic spline through (t, x, y, z, yaw) rows; see the module docstring."""

    STAGE_NAMES = ("hold start", "trajectory", "hold end")

    BC_TYPES = ("clamped", "natural")

    def __init__(self, times_s: Sequence[float], points_ned_m: Sequence[Sequence[float]],
                 yaw_rad: Sequence[float] | None = None, *, bc_type: str = "clamped",
                 start_time_s: float = 0.0) -> None:
        import numpy as np
        from scipy.interpolate import CubicSpline

        if bc_type not in self.BC_TYPES:
            raise ConfigError("mission.csv.bc_type", f"one of {self.BC_TYPES}", bc_type)
        t = np.asarray(times_s, dtype=float)
        pts = np.asarray(points_ned_m, dtype=float)
        if t.ndim != 1 or len(t) < 2:
            raise ConfigError("mission.csv", "at least 2 rows", len(t))
        if pts.shape != (len(t), 3):
            raise ConfigError("mission.csv", f"{len(t)} points of 3 coordinates", pts.shape)
        yaw = np.zeros(len(t)) if yaw_rad is None else np.asarray(yaw_rad, dtype=float)
        if yaw.shape != t.shape:
            raise ConfigError("mission.csv", f"{len(t)} yaw values", yaw.shape)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pts)) and np.all(np.isfinite(yaw))):
            raise ConfigError("mission.csv", "finite numbers", "a non-finite value")
        bad = np.nonzero(np.diff(t) <= 0.0)[0]
        if len(bad):
            i = int(bad[0]) + 1
            raise ConfigError(f"mission.csv row {i + 1}", f"t > {t[i - 1]!r} (strictly increasing)",
                              float(t[i]))
        self.start_time_s = check_nonnegative("mission.csv.start_time_s", start_time_s)
        self.bc_type = bc_type
        data = np.column_stack([pts, np.unwrap(yaw)])
        spline = CubicSpline(t, data, axis=0, bc_type=bc_type)
        # spline.c: (4, segments, 4 columns), highest power first.
        self._breaks: list[float] = [float(x) for x in t]
        self._coef: list[tuple[tuple[float, float, float, float], ...]] = [
            tuple(tuple(float(spline.c[k, seg, col]) for k in range(4)) for col in range(4))
            for seg in range(len(t) - 1)
        ]
        self._points: list[Vec3] = [(float(p[0]), float(p[1]), float(p[2])) for p in pts]
        self._first = (tuple(float(x) for x in pts[0]), float(data[0, 3]))
        self._last = (tuple(float(x) for x in pts[-1]), float(data[-1, 3]))
        self.reset()

    @classmethod
    def from_text(cls, text: str, *, bc_type: str = "clamped", start_time_s: float = 0.0,
                  source: str = "mission.csv") -> CsvTrajectory:
        """Parse `t,x,y,z,yaw` rows (comma or whitespace separated; '#' comments, blank
        lines and one leading header line allowed). Errors name `source` and the line."""
        times: list[float] = []
        points: list[Vec3] = []
        yaws: list[float] = []
        yaw_scale = 1.0
        header_seen = False
        text = text.removeprefix("\ufeff")  # a byte-order mark is not part of the first row
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            fields = [f.strip() for f in (line.split(",") if "," in line else line.split())]
            key = f"{source} line {lineno}"
            if len(fields) != 5:
                raise ConfigError(key, "5 columns t, x, y, z, yaw", raw.strip())
            try:
                values = [float(f) for f in fields]
            except ValueError:
                if not header_seen and not times:
                    header_seen = True
                    if fields[4].lower() == "yaw_deg":
                        yaw_scale = math.pi / 180.0
                    continue
                raise ConfigError(key, "5 numbers t, x, y, z, yaw", raw.strip()) from None
            header_seen = True
            if not all(math.isfinite(v) for v in values):
                raise ConfigError(key, "finite numbers", raw.strip())
            if times and values[0] <= times[-1]:
                raise ConfigError(key, f"t > {times[-1]!r} (strictly increasing time)",
                                  values[0])
            if len(times) >= MAX_CSV_ROWS:
                raise ConfigError(source, f"at most {MAX_CSV_ROWS} data rows (resample the "
                                  "trajectory)", f"more, at line {lineno}")
            times.append(values[0])
            points.append((values[1], values[2], values[3]))
            yaws.append(values[4] * yaw_scale)
        if len(times) < 2:
            raise ConfigError(source, "at least 2 data rows t, x, y, z, yaw", len(times))
        return cls(times, points, yaws, bc_type=bc_type, start_time_s=start_time_s)

    @property
    def knots_s(self) -> list[float]:
        """The rows' times (trajectory time)."""
        return list(self._breaks)

    def row_speeds_m_s(self) -> list[float]:
        """Mean speed between consecutive rows."""
        out = []
        for i in range(len(self._breaks) - 1):
            a, b = self._points[i], self._points[i + 1]
            d = math.sqrt(sum((b[k] - a[k]) ** 2 for k in range(3)))
            out.append(d / (self._breaks[i + 1] - self._breaks[i]))
        return out

    def evaluate(self, tau_s: float) -> tuple[Vec3, Vec3, Vec3, float]:
        """Position, velocity, acceleration (NED) and unwrapped yaw at trajectory time tau,
        holding the end points outside [t_first, t_last]."""
        b = self._breaks
        if tau_s <= b[0]:
            return self._first[0], ZERO3, ZERO3, self._first[1]  # type: ignore[return-value]
        if tau_s >= b[-1]:
            return self._last[0], ZERO3, ZERO3, self._last[1]  # type: ignore[return-value]
        seg = bisect_right(b, tau_s) - 1
        s = tau_s - b[seg]
        out_p, out_v, out_a = [], [], []
        for c3, c2, c1, c0 in self._coef[seg]:
            out_p.append(((c3 * s + c2) * s + c1) * s + c0)
            out_v.append((3.0 * c3 * s + 2.0 * c2) * s + c1)
            out_a.append(6.0 * c3 * s + 2.0 * c2)
        return ((out_p[0], out_p[1], out_p[2]), (out_v[0], out_v[1], out_v[2]),
                (out_a[0], out_a[1], out_a[2]), out_p[3])

    def reference(self, t_s: float, meas: Measurement | None = None) -> Reference:
        tau = t_s - self.start_time_s
        if tau < self._breaks[0]:
            self._stage = 0
        elif tau < self._breaks[-1]:
            self._stage = 1
        else:
            self._stage = 2
            self._done = True
        pos, vel, acc, yaw = self.evaluate(tau)
        return Reference(pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, yaw_rad=_wrap_pi(yaw))
