"""Gain design for one vehicle and flight-stack model: the highest bandwidth that keeps the
margins, along fixed families of pole placements (`ude-offboard tune`).

Everything is judged on the same linearized loops `ude-offboard analyze` reports
(control/analysis.py), so a design tune accepts is one analyze accepts at the same margins.
Each search is one-dimensional and deterministic: a geometric grid from a low bandwidth up,
the top of the first run of acceptable points, refined by bisection against the first
unacceptable one. Gains are rounded to 4 significant digits before they are judged, so the
preset written is exactly the one checked.

Families (why these):
- Position law (12), per NED axis: its nominal closed loop
  (s + rho w)(s^2 + 2 zeta w s + w^2): k1 = w^2, k2 = 2 zeta w, T_xi = 1/(rho w), over a few
  fixed shapes (zeta, rho) in POSITION_SHAPES. Per shape the highest w is searched; of the
  shapes that meet everything the one with the highest k1 / T_xi is kept. Why: below the
  crossover the loop has three integrators, L ~ (k1 / T_xi) / s^3, so k1 / T_xi is what sets
  the error on a slow reference (the Lissajous at 0.25-0.5 rad/s) and how closely the
  vehicle follows the estimate's slow drift; the margins are set near the crossover, by the
  velocity gain k2 + 1/T_xi. All poles at -w (zeta = rho = 1, the only shape before) ties
  the two together: on PX4 through its attitude loop it gave k1 / T_xi = 1.1 1/s^3 against
  `hand`'s 10 (k1 = k2 = 3, T_xi 0.3: an integral pole at -3.3 beside a PD pair at
  -1.5 +- 0.9j) and tracked 1.5-2x worse. A lighter PD pair (smaller k2 for the same k1)
  lowers the crossover's gain, so w, and k1 / T_xi with it, can rise within the same
  margins (docs/design.md §3.8 gives the flown figures). zeta >= 0.5: the nominal pair's
  overshoot stays below 17 %.
- Attitude law (31), `--output actuator` only: Table I's roll shape scaled by one factor,
  c1 : c2 : 1/T_q = 1 : 2 : 60 (the UDE filter fast, the nominal error dynamics of
  (19)-(28) slower). With the vehicle's inertia in the law the loop is the same on every body
  axis, so one factor serves roll, pitch and yaw. It is designed first, alone (the attitude
  loop with the position loop open), then the position law around it.
- Reference model (14), critically damped: a_m1 = w_m^2, a_m2 = 2 w_m. Roll/pitch:
  `--output attitude`: the fastest the command can carry: at most a quarter of the Nyquist
  frequency of the telemetry rate (the sampled (14) then still moves smoothly between the
  ticks), and at most e rate_max / (2 tilt_max), so that a full tilt reversal
  (-tilt_max -> +tilt_max; a critically damped step of size d peaks at omega_m = d w_m / e)
  keeps omega_m within rate_max, past which the cascade refuses the command. On this output
  (14) is pure lag inside the position loop (the flight stack closes the attitude loop;
  nothing of the companion reads the attitude): -2 atan(w / w_m) at the crossover, 15 deg
  at 3 rad/s with w_m = 22.8 (twice the flight stack's wn, the rule before), 4.4 deg at
  77.6. `--output actuator`: half the attitude loop's rate gain c2 + 1/T_q. Yaw is in no
  loop of the companion's: w_m at most the flight stack's yaw wn (attitude) or half the
  rate gain (actuator), and at most sqrt(torque_max_z / J_z): a 1 rad heading step then
  asks no more than the yaw torque there is (the feed-forward J d omega_m of (31) starts at
  J a_m1 x the step). The attitude-only pair (toss recovery) is the base preset's.

Noise (the `[flight_stack]` estimator noise, control/analysis.py `noise_response`): the RMS
tilt command must stay within TILT_NOISE_FRACTION of tilt_max and the RMS thrust command within
THRUST_NOISE_FRACTION of the thrust margin (the smaller of thrust_max - m g and
m g - thrust_min): at a quarter the limit is 4 sigma away, which noise alone reaches about once
in 16 000 samples (two minutes at 125 Hz), and three quarters are left for flying.
Limits (tilt_max, thrust range, init) come from the base preset.
"""

from __future__ import annotations

import functools
import math
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

from ude_offboard.control.analysis import (
    AnalysisResult,
    AxisAnalysis,
    actuator_models,
    analyze_attitude_axis,
    analyze_axis,
    analyze_output,
    position_law_row,
    require_flight_stack,
)
from ude_offboard.control.params import (
    AttitudeUdeParams,
    ControllerParams,
    ReferenceModelParams,
)
from ude_offboard.errors import ConfigError

TILT_NOISE_FRACTION = 0.25  # RMS tilt command from noise <= this x tilt_max
THRUST_NOISE_FRACTION = 0.25  # RMS thrust command from noise <= this x the thrust margin
GAIN_MARGIN_MIN_DB = 6.0  # gain margin asked of every loop, both ways
PHASE_MARGIN_DEG = 45.0  # default of `tune --margin-deg`
TABLE_I_ROLL = (1.0, 2.0, 60.0)  # c1 : c2 : 1/T_q of Table I's roll axis, the attitude family
POSITION_GRID = (0.05, 50.0)  # rad/s, the bandwidths w searched for the position law
# (zeta, rho) of (12)'s nominal loop (s + rho w)(s^2 + 2 zeta w s + w^2), module docstring;
# (1, 1) first: all poles at -w, kept where nothing else has a higher k1 / T_xi.
POSITION_SHAPES = tuple((z, r) for z in (1.0, 0.5) for r in (1.0, 2.0, 4.0))
REFERENCE_NYQUIST_FRACTION = 0.25  # --output attitude: w_m <= this x the Nyquist frequency
ATTITUDE_GRID = (0.01, 100.0)  # the factors searched for the attitude family
GRID_STEP = 1.25  # geometric grid step before bisection
BISECTIONS = 10  # about 0.02 % of w at the end
AXIS_NAMES = ("x", "y", "z")


@dataclass(frozen=True)
class NoiseResponse:
    """What the estimator's noise ([flight_stack]) does to the commands, per NED axis.

    The noise is taken as independent from tick to tick (white over the telemetry band),
    the worst case for a given RMS: the commands then see the position law's
    high-frequency gains, k1 on the position and k2 + 1/T_xi on the velocity (12) (the
    integral's share is small for white noise and left out). x, y: the tilt command
    theta_r = u / g of (13), before the reference model (14) smooths it; z: the thrust
    command m u."""

    tilt_rms_deg: tuple[float, float]  # x, y
    thrust_rms_n: float  # z


def noise_response(params: ControllerParams) -> NoiseResponse:
    fs = require_flight_stack(params)
    v = params.vehicle
    rms = []
    for i in range(3):
        du_dp, du_dv = position_law_row(params, i)[:2]
        rms.append(math.hypot(du_dp * fs.position_noise_m[i], du_dv * fs.velocity_noise_m_s[i]))
    g = v.gravity_m_s2
    return NoiseResponse((math.degrees(rms[0] / g), math.degrees(rms[1] / g)),
                         v.mass_kg * rms[2])


def r4(x: float) -> float:
    """4 significant digits: what the preset stores, and so what is judged."""
    return float(f"{x:.4g}")


def position_gains(w: float, zeta: float = 1.0, rho: float = 1.0
                   ) -> tuple[float, float, float]:
    """(k1, k2, T_xi) placing (12)'s nominal poles (s + 1/T_xi)(s^2 + k2 s + k1) at
    -rho w and w (-zeta +- j sqrt(1 - zeta^2)) (rounded); zeta = rho = 1: all at -w."""
    return r4(w * w), r4(2.0 * zeta * w), r4(1.0 / (rho * w))


def attitude_gains(f: float) -> tuple[float, float, float]:
    """(c1, c2, T_q) = Table I's roll shape scaled by f (rounded)."""
    c1, c2, inv_t = TABLE_I_ROLL
    return r4(c1 * f), r4(c2 * f), r4(1.0 / (inv_t * f))


def highest(feasible: Callable[[float], bool], lo: float, hi: float) -> tuple[float | None, float]:
    """(the top of the first run of feasible values on the grid lo, lo x GRID_STEP, ... <= hi,
    refined by bisection; the first infeasible value above it, or inf at the grid's top).
    None when no grid value is feasible."""
    best: float | None = None
    w = lo
    while w <= hi * (1.0 + 1e-12):
        if feasible(w):
            best = w
        elif best is not None:
            break
        w *= GRID_STEP
    else:
        return best, (math.inf if best is not None else lo)
    a, b = best, w
    for _ in range(BISECTIONS):
        m = math.sqrt(a * b)
        if feasible(m):
            a = m
        else:
            b = m
    return a, b


@dataclass(frozen=True)
class AxisDesign:
    """One designed loop: its bandwidth, gains, margins (the worst model) and noise."""

    axis: str  # "x", "y", "z" (position law) or "attitude" (attitude law, all body axes)
    bandwidth: float  # w (rad/s) for the position law, the Table I factor for the attitude
    gains: tuple[float, float, float]  # (k1, k2, T_xi) or (c1, c2, T_q)
    margins: AxisAnalysis  # the model with the smallest phase margin
    noise: float  # RMS tilt (deg, x, y) or thrust (N, z) command from noise; nan: not checked
    noise_limit: float
    limited_by: str  # what fails just above the bandwidth found
    shape: tuple[float, float] = (1.0, 1.0)  # position law: (zeta, rho) of POSITION_SHAPES


@dataclass(frozen=True)
class TuneResult:
    output: str
    base_preset: str
    pm_min_deg: float
    gm_min_db: float
    params: ControllerParams  # the designed gain set (preset named after the output)
    position: tuple[AxisDesign, ...]
    attitude: AxisDesign | None  # --output actuator only
    analysis: AnalysisResult  # analyze's verdict on `params` (the same model)
    reference_note: str

    @property
    def ok(self) -> bool:
        noise_ok = all(not (d.noise > d.noise_limit) for d in self.position)
        return noise_ok and self.analysis.meets(self.pm_min_deg, self.gm_min_db)

    def preset_table(self) -> dict[str, object]:
        """The `[presets.NAME]` body as plain TOML types (lists, not tuples)."""
        p = self.params

        def plain(rec: object) -> dict[str, object]:
            return {k: list(v) if isinstance(v, tuple) else v
                    for k, v in vars(rec).items()}

        out: dict[str, object] = {"controller": "ude", "position": plain(p.position),
                                  "reference_model": plain(p.reference_model),
                                  "attitude": plain(p.attitude)}
        if p.toss is not None:
            out["toss"] = plain(p.toss)
        return out


def _put(v: tuple[float, float, float], i: int, x: float) -> tuple[float, float, float]:
    out = list(v)
    out[i] = x
    return out[0], out[1], out[2]


def _with_position(p: ControllerParams, i: int, gains: tuple[float, float, float]
                   ) -> ControllerParams:
    pos = p.position
    return replace(p, position=replace(pos, k1=_put(pos.k1, i, gains[0]),
                                       k2=_put(pos.k2, i, gains[1]),
                                       t_xi_s=_put(pos.t_xi_s, i, gains[2])))


def _with_attitude(p: ControllerParams, gains: tuple[float, float, float]) -> ControllerParams:
    c1, c2, t_q = gains
    return replace(p, attitude=AttitudeUdeParams((c1,) * 3, (c2,) * 3, (t_q,) * 3))


def _axis_checks(p: ControllerParams, output: str, axis: str) -> list[AxisAnalysis]:
    if output == "attitude":
        return [analyze_attitude_axis(p, axis)]
    return [analyze_axis(p, axis, lag, delay) for _, lag, delay in actuator_models(p)]


def _failures(checks: list[AxisAnalysis], pm: float, gm: float) -> list[str]:
    out = []
    if not all(a.stable for a in checks):
        out.append("stability")
    elif min(a.pm_deg for a in checks) < pm:
        out.append("phase margin")
    if all(a.stable for a in checks) and min(a.gm_db for a in checks) < gm:
        out.append("gain margin")
    return out


def _noise(p: ControllerParams, i: int) -> float:
    if p.flight_stack is None:
        return math.nan
    n = noise_response(p)
    return n.thrust_rms_n if i == 2 else n.tilt_rms_deg[i]


def _noise_limits(base: ControllerParams) -> tuple[float, float]:
    """(RMS tilt allowed, deg; RMS thrust allowed, N)."""
    pos, mg = base.position, base.vehicle.hover_thrust_n
    margin = min(pos.thrust_max_n - mg, mg - pos.thrust_min_n)
    return TILT_NOISE_FRACTION * pos.tilt_max_deg, THRUST_NOISE_FRACTION * margin


def _reference_model(base: ControllerParams, output: str,
                     rate_gain: float | None) -> tuple[ReferenceModelParams, str]:
    v, rm = base.vehicle, base.reference_model
    yaw_torque = math.sqrt(v.torque_max_nm[2] / v.inertia_kg_m2[2])  # 1 rad step, rad/s
    if output == "attitude":
        fs = require_flight_stack(base)
        nyquist = math.pi * fs.telemetry_rate_hz
        tilt2 = 2.0 * math.radians(base.position.tilt_max_deg)  # a full tilt reversal
        w_rp = [min(REFERENCE_NYQUIST_FRACTION * nyquist, math.e * v.rate_max_rad_s[j] / tilt2)
                for j in (0, 1)]
        w_yaw = min(fs.attitude_wn_rad_s[2], yaw_torque)
        note = (f"roll/pitch w_m = min({REFERENCE_NYQUIST_FRACTION:g} x Nyquist, e rate_max / "
                f"(2 tilt_max)) = {w_rp[0]:.3g}, {w_rp[1]:.3g} rad/s (pure lag in this loop); "
                f"yaw w_m = min(its yaw wn, sqrt(torque_max_z / J_z)) = {w_yaw:.3g}")
    else:
        assert rate_gain is not None
        w_rp = [0.5 * rate_gain] * 2
        w_yaw = min(0.5 * rate_gain, yaw_torque)
        note = (f"roll/pitch w_m = half the attitude loop's rate gain c2 + 1/T_q "
                f"({w_rp[0]:.3g} rad/s); yaw w_m = min(that, sqrt(torque_max_z / J_z)) "
                f"= {w_yaw:.3g}")
    w = (w_rp[0], w_rp[1], w_yaw)
    return ReferenceModelParams(tuple(r4(x * x) for x in w),  # type: ignore[arg-type]
                                tuple(r4(2.0 * x) for x in w),  # type: ignore[arg-type]
                                rm.a_m1_attitude_only, rm.a_m2_attitude_only), \
        note + "; critically damped; attitude-only pair from the base preset"


def _design_position_axis(p: ControllerParams, output: str, i: int, pm: float, gm: float,
                          limit: float) -> AxisDesign:
    """On NED axis i (the other axes as in `p`): per shape of POSITION_SHAPES the highest w,
    and of those the design with the highest k1 / T_xi (module docstring)."""
    axis = AXIS_NAMES[i]

    def reasons(w: float, shape: tuple[float, float]) -> list[str]:
        cand = _with_position(p, i, position_gains(w, *shape))
        out = _failures(_axis_checks(cand, output, axis), pm, gm)
        if _noise(cand, i) > limit:
            out.append("noise")
        return out

    best: tuple[float, float, tuple[float, float], str] | None = None  # (k1/T, w, shape, why)
    first_why = ""
    for shape in POSITION_SHAPES:
        w, above = highest(lambda w, s=shape: not reasons(w, s), *POSITION_GRID)
        why = "grid top" if math.isinf(above) else ", ".join(reasons(above, shape)) or "-"
        first_why = first_why or why
        if w is None:
            continue
        k1, _, t_xi = position_gains(w, *shape)
        if best is None or k1 / t_xi > best[0]:
            best = (k1 / t_xi, w, shape, why)
    if best is None:  # nothing meets the limits: report the lowest bandwidth, and why
        best = (math.nan, POSITION_GRID[0], POSITION_SHAPES[0], "nothing meets: " + first_why)
    _, w, shape, why = best
    gains = position_gains(w, *shape)
    q = _with_position(p, i, gains)
    checks = _axis_checks(q, output, axis)
    return AxisDesign(axis, w, gains, min(checks, key=lambda a: a.pm_deg), _noise(q, i),
                      limit, why, shape)


# A design is a pure function of its (frozen, hashable) inputs and costs seconds of CPU:
# the same request in one process (tune, then analyze of it; a test module) is answered once.
@functools.lru_cache(maxsize=16)
def tune(base: ControllerParams, output: str = "attitude",
         pm_min_deg: float = PHASE_MARGIN_DEG, gm_min_db: float = GAIN_MARGIN_MIN_DB,
         preset: str | None = None) -> TuneResult:
    """Design a UDE gain set for `base`'s vehicle and flight stack (module docstring).

    `output` "attitude" needs `[flight_stack]` (ConfigError otherwise). The limits and the
    toss thresholds come from `base`; the result's `ok` says whether every loop met the
    margins and the noise limits (a vehicle that cannot meet them gets the lowest grid
    bandwidth and ok False)."""
    if output not in ("attitude", "actuator"):
        raise ConfigError("output", "attitude or actuator", output)
    if output == "attitude":
        require_flight_stack(base)
    name = preset or f"tuned_{output}"
    p = replace(base, preset=name, controller="ude", hybrid=None)
    tilt_lim, thrust_lim = _noise_limits(base)
    attitude = None
    rate_gain = None
    if output == "actuator":
        def inner_ok(f: float) -> bool:
            return not _failures(_axis_checks(_with_attitude(p, attitude_gains(f)),
                                              output, "roll"), pm_min_deg, gm_min_db)
        f, above = highest(inner_ok, *ATTITUDE_GRID)
        why = "grid top" if math.isinf(above) else ", ".join(_failures(
            _axis_checks(_with_attitude(p, attitude_gains(above)), output, "roll"),
            pm_min_deg, gm_min_db)) or "-"
        if f is None:
            f, why = ATTITUDE_GRID[0], "nothing meets: " + why
        gains = attitude_gains(f)
        p = _with_attitude(p, gains)
        checks = _axis_checks(p, output, "roll")
        attitude = AxisDesign("attitude", f, gains, min(checks, key=lambda a: a.pm_deg),
                              math.nan, math.nan, why)
        rate_gain = gains[1] + 1.0 / gains[2]
    rm, rm_note = _reference_model(base, output, rate_gain)
    p = replace(p, reference_model=rm)
    designs = []
    for i in range(len(AXIS_NAMES)):
        design = _design_position_axis(p, output, i, pm_min_deg, gm_min_db,
                                       thrust_lim if i == 2 else tilt_lim)
        p = _with_position(p, i, design.gains)
        designs.append(design)
    return TuneResult(output, base.preset, pm_min_deg, gm_min_db, p, tuple(designs),
                      attitude, analyze_output(p, output), rm_note)


def _fmt(x: float, spec: str = ".1f") -> str:
    return "-" if math.isnan(x) or math.isinf(x) else format(x, spec)


def format_tune(r: TuneResult) -> str:
    """The design table: per loop the bandwidth, gains, margins and predicted noise."""
    p = r.params
    fs = p.flight_stack
    model = ("the flight stack's attitude loop ([flight_stack]) under the position law"
             if r.output == "attitude" else
             "the whole cascade on the companion, motor lag and the hold of the telemetry "
             "rate")
    wrap = partial(textwrap.wrap, width=92, break_on_hyphens=False)
    lines = wrap(f"tune --output {r.output} for {p.vehicle.name!r} (limits from preset "
                 f"{r.base_preset!r}): {model}.")
    lines += wrap(f"Asked: phase margin >= {r.pm_min_deg:g} deg, gain margin >= "
                  f"{r.gm_min_db:g} dB both ways, on every loop and model analyze checks.")
    tilt_lim, thrust_lim = _noise_limits(p)
    if fs is not None:
        lines += wrap(
            f"Noise: RMS tilt command <= {TILT_NOISE_FRACTION:g} x tilt_max "
            f"({p.position.tilt_max_deg:g} deg) = {tilt_lim:.3g} deg, RMS thrust command <= "
            f"{THRUST_NOISE_FRACTION:g} x the thrust margin = {thrust_lim:.3g} N, from position "
            f"{'/'.join(f'{x:g}' for x in fs.position_noise_m)} m and velocity "
            f"{'/'.join(f'{x:g}' for x in fs.velocity_noise_m_s)} m/s 1-sigma (white).")
    else:
        lines.append("Noise: not checked (the config has no [flight_stack]).")
    lines += ["", f"{'loop':<9} {'w':>7} {'gains':<32} {'zeta':>6} {'rho':>4} {'PM':>6} "
              f"{'w_gc':>6} {'GM+':>6} "
              f"{'GM-':>6} {'noise':>12}  limited by"]
    rows = ([r.attitude] if r.attitude is not None else []) + list(r.position)
    for d in rows:
        a = d.margins
        if d.axis == "attitude":
            g = f"c1 {d.gains[0]:.4g} c2 {d.gains[1]:.4g} T_q {d.gains[2]:.4g}"
            shape = f"{'-':>6} {'-':>4}"
            noise = "-"
        else:
            g = f"k1 {d.gains[0]:.4g} k2 {d.gains[1]:.4g} T_xi {d.gains[2]:.4g}"
            shape = f"{d.shape[0]:>6.3g} {d.shape[1]:>4.3g}"
            unit = "N" if d.axis == "z" else "deg"
            noise = "-" if math.isnan(d.noise) else f"{d.noise:.3g}/{d.noise_limit:.3g} {unit}"
        lines.append(f"{d.axis:<9} {d.bandwidth:>7.4g} {g:<32} {shape} {_fmt(a.pm_deg):>6} "
                     f"{_fmt(a.crossover_rad_s, '.3g'):>6} {_fmt(a.gm_up_db):>6} "
                     f"{_fmt(a.gm_down_db):>6} {noise:>12}  {d.limited_by}")
    rm = p.reference_model
    lines += wrap(f"reference model (14): a_m1 = {list(rm.a_m1)}, a_m2 = {list(rm.a_m2)} "
                  f"({r.reference_note})")
    if r.attitude is None:
        lines += wrap("attitude law (31): the base preset's (not in the loop on --output "
                      "attitude; kept so the preset loads for either output)")
    lines += [
        "",
        "loop: x, y, z the position law (12) per NED axis (x through pitch, y through roll, z",
        "  through the thrust); attitude: the attitude law (31), the same on roll, pitch, yaw",
        "w: the bandwidth searched: x, y, z (12)'s nominal loop (s + rho w)(s^2 + 2 zeta w s",
        "  + w^2) (rad/s); attitude the factor on Table I's roll gains (c1 : c2 : 1/T_q =",
        "  1 : 2 : 60)",
        "zeta, rho: the shape kept, of those searched, with the highest k1 / T_xi (the loop",
        "  gain below the crossover)",
        "PM, w_gc: phase margin (deg) and its gain crossover (rad/s); GM+, GM-: how much the",
        "  loop gain may grow / shrink (dB) before instability; the worst model analyze checks",
        "noise: predicted RMS command from the estimator noise / the limit allowed",
        "limited by: what fails just above w (phase margin, gain margin, noise, stability)",
        "",
    ]
    verdict = "meets" if r.ok else "does NOT meet"
    short = r.analysis.shortfalls(r.pm_min_deg, r.gm_min_db)
    lines += wrap(f"{verdict} the margins and noise limits; analyze --output {r.output} "
                  f"--margin-deg {r.pm_min_deg:g}: "
                  + ("accepts" if not short else "; ".join(short)))
    return "\n".join(lines)
