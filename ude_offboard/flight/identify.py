"""The identification flight (`ude-offboard identify`, docs/design.md §13): fly the doublets
of control/identification.py through the ordinary flight loop (session, fail-stops,
geofence, log), then read the log back and fit the flight stack's attitude loop per axis
(control/attitude_fit.py), the telemetry rate, the round trip and the hover thrust.

The flight is `--mission identify` with `--output attitude` and a geofence tightened to a
box of `max_offset_m` about the hover point (intersected with the config's own), so that a
vehicle that does not hold its hover while probed is stopped and landed.
"""

from __future__ import annotations

import dataclasses
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ude_offboard.control.attitude_fit import AxisFit, fit_axis
from ude_offboard.control.identification import AXES, IdentificationPlan, axis_angles
from ude_offboard.control.params import ControllerParams, FlightStackParams, GeofenceParams
from ude_offboard.flight.runner import FlightResult
from ude_offboard.flight.spec import FlightSpec, MissionKind, build_mission
from ude_offboard.link.profiles import Output
from ude_offboard.log.reader import read_log

MAX_OFFSET_M = 1.5  # `identify --max-offset-m`: the box about the hover point
DEFAULT_ALTITUDE_M = 1.5  # high enough that a 5 deg roll never nears the ground
GROUND_MARGIN_M = -0.5  # the fence's floor without a config fence: estimates dip below 0


@dataclass
class IdentifyResult:
    flight: FlightResult
    fits: dict[str, AxisFit] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)  # axis -> why it was not fitted
    telemetry_rate_hz: float | None = None
    round_trip_s: float | None = None
    hover_thrust_n: float | None = None       # the thrust the companion commanded in hover
    thrust_max_n_estimate: float | None = None  # [vehicle] thrust_max_n that hover implies

    @property
    def complete(self) -> bool:
        """The flight passed and every flown axis was fitted."""
        return self.flight.passed and not self.errors and bool(self.fits)

    def flight_stack_values(self, old: FlightStackParams | None) -> dict[str, Any]:
        """The `[flight_stack]` keys this identification measured; axes not flown keep the
        config's values (or have none: then nothing is written for that key)."""
        out: dict[str, Any] = {}
        for key, attr in (("attitude_wn_rad_s", "wn_rad_s"), ("attitude_zeta", "zeta"),
                          ("attitude_delay_s", "delay_s")):
            prev = getattr(old, key) if old is not None else None
            vals = []
            for i, axis in enumerate(AXES):
                f = self.fits.get(axis)
                vals.append(round(getattr(f, attr), 4) if f is not None else
                            (prev[i] if prev is not None else None))
            if all(v is not None for v in vals):
                out[key] = vals
        if self.telemetry_rate_hz is not None:
            out["telemetry_rate_hz"] = round(self.telemetry_rate_hz, 1)
        if self.round_trip_s is not None:
            out["telemetry_latency_s"] = round(self.round_trip_s, 4)
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"passed": self.flight.passed, "complete": self.complete,
                "reason": self.flight.reason,
                "fits": {k: v.as_dict() for k, v in self.fits.items()},
                "errors": dict(self.errors), "telemetry_rate_hz": self.telemetry_rate_hz,
                "round_trip_s": self.round_trip_s, "hover_thrust_n": self.hover_thrust_n,
                "thrust_max_n_estimate": self.thrust_max_n_estimate}


def identification_spec(spec: FlightSpec) -> FlightSpec:
    """The flight options of an identification flight made from the user's."""
    return dataclasses.replace(spec, mission=MissionKind.IDENTIFY, output=Output.ATTITUDE,
                               altitude_m=spec.altitude_m or DEFAULT_ALTITUDE_M)


def identification_params(params: ControllerParams, spec: FlightSpec,
                          max_offset_m: float = MAX_OFFSET_M) -> ControllerParams:
    """The config's parameters with the geofence tightened about the hover point."""
    north, east = spec.center_ne_m or (0.0, 0.0)
    alt = spec.altitude_m or DEFAULT_ALTITUDE_M
    half = (abs(north) + max_offset_m, abs(east) + max_offset_m)
    top, bottom = alt + max_offset_m, GROUND_MARGIN_M  # the take-off starts on the ground
    old = params.geofence
    if old is not None:
        half = (min(half[0], old.half_size_ne_m[0]), min(half[1], old.half_size_ne_m[1]))
        top, bottom = min(top, old.altitude_max_m), old.altitude_min_m
    return dataclasses.replace(params, geofence=GeofenceParams(half, top, bottom))


def analyze_identification(log_path: str, spec: FlightSpec, params: ControllerParams,
                           flight: FlightResult) -> IdentifyResult:
    """Fit what the identification flight's log holds."""
    plan, _ = build_mission(spec, params)
    assert isinstance(plan, IdentificationPlan)
    result = IdentifyResult(flight=flight, round_trip_s=flight.round_trip_s)
    recs = [r for r in read_log(log_path).state_records() if r.get("active")]
    if len(recs) < 20:
        result.errors = {a: "no controlled flight in the log" for a in plan.probe.axes}
        return result
    t = [r["t_mission_s"] for r in recs]
    # The mean rate: a stack that thins a 200 Hz stream to 125 Hz sends on a 5 ms grid with
    # gaps of 5 and 10 ms, whose median says 100 Hz.
    result.telemetry_rate_hz = (len(t) - 1) / (t[-1] - t[0]) if t[-1] > t[0] else None
    u = axis_angles([tuple(r["q_m_wxyz"]) for r in recs])
    y = axis_angles([tuple(r["q_wxyz"]) for r in recs])
    start = plan.mission_start_s
    hover = [r["thrust_n"] for r in recs
             if start + 1.0 <= r["t_mission_s"] < start + plan.probe.settle_s]
    v = params.vehicle
    if hover and statistics.fmean(hover) > 0:
        result.hover_thrust_n = statistics.fmean(hover)
        result.thrust_max_n_estimate = (v.mass_kg * v.gravity_m_s2 * v.thrust_max_n
                                        / result.hover_thrust_n)
    flown_until = t[-1]
    for name in plan.probe.axes:
        i = AXES.index(name)
        spans = [(start + d.start_s, start + d.end_s + plan.probe.gap_s)
                 for d in plan.schedule if d.axis == i and start + d.end_s + plan.probe.gap_s
                 <= flown_until]
        if not spans:
            result.errors[name] = "not flown (the flight ended before its doublets)"
            continue
        try:
            result.fits[name] = fit_axis(t, [a[i] for a in u], [a[i] for a in y], spans)
        except ValueError as e:
            result.errors[name] = str(e)
    return result


def format_identification(res: IdentifyResult) -> str:
    """The table `identify` prints."""
    lines = [f"{'axis':<6} {'wn rad/s':>14} {'zeta':>13} {'delay ms':>13} {'fit':>6}"]
    for name in AXES:
        f = res.fits.get(name)
        if f is None:
            if name in res.errors:
                lines.append(f"{name:<6} not identified: {res.errors[name]}")
            continue
        lines.append(f"{name:<6} {f.wn_rad_s:7.2f} +-{f.wn_ci95:5.2f} {f.zeta:6.3f} "
                     f"+-{f.zeta_ci95:5.3f} {f.delay_s * 1e3:6.1f} +-{f.delay_ci95 * 1e3:4.1f} "
                     f"{f.explained * 100:5.1f}%")
    lines.append("(+- : 95 % intervals from the fit's Jacobian; fit: share of the response's "
                 "variance explained)")
    rate = f"{res.telemetry_rate_hz:.1f} Hz" if res.telemetry_rate_hz else "-"
    rtt = f"{res.round_trip_s * 1e3:.1f} ms" if res.round_trip_s is not None else "no answer"
    lines.append(f"telemetry {rate}; TIMESYNC round trip {rtt}")
    if res.hover_thrust_n is not None and res.thrust_max_n_estimate is not None:
        lines.append(f"hover thrust commanded {res.hover_thrust_n:.2f} N: with the config's mass,"
                     f" thrust_max_n = {res.thrust_max_n_estimate:.2f} N")
    return "\n".join(lines)


def identify(spec: FlightSpec, params: ControllerParams,
             fly_fn: Callable[[FlightSpec, ControllerParams], FlightResult],
             max_offset_m: float = MAX_OFFSET_M) -> IdentifyResult:
    """Fly the identification with `fly_fn` (a real link: runner.fly; the simulated vehicle:
    a wrapper of simulated.fly_simulated), then fit. The spec must name a log."""
    if not spec.log_path:
        raise ValueError("identify: the flight must be logged (spec.log_path)")
    spec = identification_spec(spec)
    params = identification_params(params, spec, max_offset_m)
    flight = fly_fn(spec, params)
    if flight.active_steps == 0:
        return IdentifyResult(flight=flight, errors={a: "no controlled flight" for a in AXES})
    return analyze_identification(spec.log_path, spec, params, flight)
