"""`ude-offboard analyze`, `ude-offboard tune` and `ude-offboard experiment`."""

from __future__ import annotations

import argparse
import math
import textwrap
from pathlib import Path
from typing import Any

from ude_offboard.analysis.experiments import (
    experiment_tag,
    flights_for,
    format_result,
    run_experiment,
)
from ude_offboard.analysis.plots import plot_experiment
from ude_offboard.cli.config_write import write_preset
from ude_offboard.cli.display import Display, FlightView, json_text
from ude_offboard.cli.exit_codes import EXIT_FAILED, EXIT_OK
from ude_offboard.config import (
    DEFAULT_PRESET,
    bundled_config,
    load_params,
    read_toml,
    resolve_params,
)
from ude_offboard.control.analysis import (
    AnalysisResult,
    AxisAnalysis,
    analyze_output,
    fmt_pole,
    format_analysis,
)
from ude_offboard.control.params import ControllerParams
from ude_offboard.control.tuning import (
    GAIN_MARGIN_MIN_DB,
    format_tune,
    noise_response,
    tune,
)

# analyze: a gain set short of this phase margin fails (actuator: docs/design.md §3.8, as
# the README quotes; attitude: the flight stack's loop is the less certain model)
ANALYZE_MARGIN_DEG = {"actuator": 40.0, "attitude": 45.0}
REQUIRED_MARGIN_DEG = ANALYZE_MARGIN_DEG["actuator"]


def config_path(config: str) -> Path:
    """A config given as a path, or a bundled config's name (as resolve_params reads it)."""
    p = Path(config)
    return p if p.suffix == ".toml" or p.exists() else bundled_config(config)


def _fmt(x: float, spec: str = ".1f") -> str:
    return "-" if math.isinf(x) or math.isnan(x) else format(x, spec)


ACTUATOR_COLUMNS = """\
columns (--output actuator):
  axis    x, y: north, east (through pitch, roll); z: down (through the thrust); yaw
  stable  every closed-loop pole has a negative real part
  PM act  phase margin, deg, with the loop cut at the actuator command (torque; z: thrust):
          the extra phase lag at a gain crossover (|L| = 1) that would make the loop
          unstable, the smallest over all crossovers; "-": unstable (a margin means nothing
          then) or no crossover
  PM cmd  the same with the loop cut at the tilt command theta_r (x, y: the position loop
          around the whole attitude chain); z, yaw: one loop, the same as PM act
  w_c     the gain crossover that sets PM act, rad/s
  poles   closed-loop poles with the largest real parts, 1/s (one of each complex pair)
[ideal]: no motor lag, no hold (the paper's derivation); [actuated]: the motor lag and the
hold of the control rate (half a period, plus the telemetry round trip when the config has
a [flight_stack]). The check takes the smaller of PM act and PM cmd."""

ATTITUDE_COLUMNS = """\
columns (--output attitude):
  axis    x, y: north, east (through pitch, roll); z: down (through the thrust); yaw
  stable  every closed-loop pole has a negative real part
  delay   the loop's pure delay, ms: x, y: the flight stack's attitude delay (which holds the
          link's round trip) + half a telemetry period (each tick is answered once); z: half
          a period + the round trip (telemetry_latency_s), then the motor lag
  PM      phase margin, deg: the extra phase lag at the gain crossover (|L| = 1) that would
          make the loop unstable; the smallest over all crossovers; "-": unstable (a margin
          means nothing then) or no crossover
  w_gc    the gain crossover that sets PM, rad/s
  GM+     gain margin, dB: how much the loop gain may grow before the closed loop goes
          unstable (at a phase crossover, L at -180 deg, with |L| < 1); "-": no crossover
          limits it (or unstable)
  GM-     how much it may shrink (at a phase crossover with |L| > 1: the integrators give
          up to -270 deg at low frequency, so the loop is conditionally stable)
  w_pc    the phase crossover that sets the smaller gain margin, rad/s
  poles   closed-loop poles with the largest real parts, 1/s (one of each complex pair)
The loop is cut at the tilt (x, y) or thrust (z) command; per axis it is a single loop, so
cutting it anywhere else gives the same margins."""


def format_attitude_output(result: AnalysisResult, params: ControllerParams,
                           pm_min_deg: float, gm_min_db: float) -> str:
    """The `analyze --output attitude` table, the predicted noise, a legend of the columns
    and the verdict."""
    fs = params.flight_stack
    assert fs is not None
    lines = textwrap.wrap(
        f"preset {result.preset!r} ({result.controller}), --output attitude: the companion's "
        "position law (12), thrust vectoring (13) and reference model (14) around the flight "
        "stack's attitude loop, linearized about hover. Flight stack ([flight_stack]): "
        "attitude wn " + "/".join(f"{x:g}" for x in fs.attitude_wn_rad_s) + " rad/s, zeta "
        + "/".join(f"{x:g}" for x in fs.attitude_zeta) + ", delay "
        + "/".join(f"{x * 1e3:g}" for x in fs.attitude_delay_s) + " ms (roll/pitch/yaw); "
        f"telemetry {fs.telemetry_rate_hz:g} Hz, round trip {fs.telemetry_latency_s * 1e3:g} "
        f"ms; motor lag {result.motor_lag_s * 1e3:g} ms; drag {fs.velocity_drag_1_s:g} 1/s.",
        92, break_on_hyphens=False)
    lines += ["", f"{'axis':<5} {'stable':<7} {'delay':>6} {'PM':>6} {'w_gc':>7} {'GM+':>6} "
              f"{'GM-':>6} {'w_pc':>7}  poles with the largest real parts"]
    for a in result.models[0].axes:
        shown = [p for p in a.poles if p.imag >= -1e-9][:4]
        ok = a.stable
        margins = [_fmt(x) if ok else "-" for x in (a.pm_deg, a.gm_up_db, a.gm_down_db)]
        lines.append(f"{a.axis:<5} {'yes' if ok else 'NO':<7} {a.delay_s * 1e3:>6.1f} "
                     f"{margins[0]:>6} {_fmt(a.crossover_rad_s, '.3g'):>7} {margins[1]:>6} "
                     f"{margins[2]:>6} {_fmt(a.phase_crossover_rad_s, '.3g'):>7}  "
                     + ", ".join(fmt_pole(p) for p in shown))
    n = noise_response(params)
    lines += textwrap.wrap(
        "yaw: the companion closes no yaw loop on this output (the reference model feeds the "
        "flight stack's yaw loop directly): poles only, no margins.", 92)
    lines += textwrap.wrap(
        f"Estimator noise (position {'/'.join(f'{x:g}' for x in fs.position_noise_m)} m, "
        f"velocity {'/'.join(f'{x:g}' for x in fs.velocity_noise_m_s)} m/s, 1-sigma, white "
        f"per tick): RMS tilt command x {n.tilt_rms_deg[0]:.2f}, y {n.tilt_rms_deg[1]:.2f} deg "
        f"(tilt_max {params.position.tilt_max_deg:g}); RMS thrust command "
        f"{n.thrust_rms_n:.3g} N.", 92, break_on_hyphens=False)
    lines += ["", ATTITUDE_COLUMNS, ""]
    need = f">= {pm_min_deg:g} deg phase margin and >= {gm_min_db:g} dB gain margin"
    if result.meets(pm_min_deg, gm_min_db):
        lines.append(f"meets stability with {need} on every axis")
    else:
        lines += textwrap.wrap(f"does NOT meet stability with {need} on every axis: "
                               + "; ".join(result.shortfalls(pm_min_deg, gm_min_db)), 92)
    return "\n".join(lines)


def analyze_main(args: argparse.Namespace) -> int:
    """Exit 0 when the gain set is stable with the margins asked, 1 when not; a config
    without `[flight_stack]` and `--output attitude` is a ConfigError (2)."""
    output = getattr(args, "output", "actuator")
    pm = args.margin_deg if getattr(args, "margin_deg", None) is not None \
        else ANALYZE_MARGIN_DEG[output]
    gm = getattr(args, "gain_margin_db", None)
    params = resolve_params(args.config, args.preset)
    with Display.from_args(args).spinner("analyzing"):
        result = analyze_output(params, output)
    if output == "attitude":
        gm = GAIN_MARGIN_MIN_DB if gm is None else gm
        text = format_attitude_output(result, params, pm, gm)
    else:
        text = format_analysis(result, pm)
        if gm is not None:
            text += "\ngain margins (dB, up/down, the worst model): " + ", ".join(
                f"{a}: {_fmt(min(m.axis(a).gm_up_db for m in result.models))}/"
                f"{_fmt(min(m.axis(a).gm_down_db for m in result.models))}"
                for a in ("x", "y", "z", "yaw"))
            if not result.meets(pm, gm):
                text += "\ndoes NOT meet: " + "; ".join(result.shortfalls(pm, gm))
        text += "\n\n" + ACTUATOR_COLUMNS
    display = Display.from_args(args)
    if display.json:
        display.result_json("analyze", analysis_fields(result, params, pm, gm))
    else:
        display.result(text)
    return EXIT_OK if result.meets(pm, gm) else EXIT_FAILED


def analysis_fields(result: AnalysisResult, params: ControllerParams, pm_min_deg: float,
                    gm_min_db: float | None) -> dict[str, Any]:
    """`analyze --json`: the table's figures, per model and axis. A margin of an unstable
    loop is null, as the table's "-" (it means nothing then); poles as [re, im], one of each
    complex pair, the largest real part first."""
    def axis(a: AxisAnalysis) -> dict[str, Any]:
        ok = a.stable
        return {
            "axis": a.axis, "stable": ok, "loop_closed": a.loop_closed,
            "pm_actuator_deg": a.pm_actuator_deg if ok else None,
            "pm_command_deg": a.pm_command_deg if ok else None,
            "pm_deg": a.pm_deg if ok else None,  # the smaller: what is checked
            "crossover_rad_s": a.crossover_rad_s,
            "gm_up_db": a.gm_up_db if ok else None, "gm_down_db": a.gm_down_db if ok else None,
            "phase_crossover_rad_s": a.phase_crossover_rad_s, "delay_s": a.delay_s,
            "poles": [[p.real, p.imag] for p in a.poles if p.imag >= -1e-9]}

    fields: dict[str, Any] = {
        "preset": result.preset, "controller": result.controller, "output": result.output,
        "margin_deg": pm_min_deg, "gain_margin_db": gm_min_db,
        "meets": result.meets(pm_min_deg, gm_min_db),
        "shortfalls": result.shortfalls(pm_min_deg, gm_min_db),
        "models": [{"name": m.name, "lag_s": m.lag_s, "delay_s": m.delay_s,
                    "latency_s": m.latency_s, "axes": [axis(a) for a in m.axes]}
                   for m in result.models]}
    if result.output == "attitude":
        n = noise_response(params)
        fields["noise"] = {"tilt_rms_deg": list(n.tilt_rms_deg), "thrust_rms_n": n.thrust_rms_n}
    return fields


def _base_preset(path: Path, asked: str | None) -> str:
    """--preset, else `default`, else the config's first preset (file order)."""
    if asked is not None:
        return asked
    presets = read_toml(path).get("presets")
    if isinstance(presets, dict) and presets and DEFAULT_PRESET not in presets:
        return next(iter(presets))
    return DEFAULT_PRESET


def tune_main(args: argparse.Namespace) -> int:
    """Print the design table; with --write add the preset to CONFIG when it meets the
    margins, then read it back. Exit 0 when the design meets them, 1 when not (nothing is
    written), 2 on a config error."""
    path = config_path(args.config)
    base_name = _base_preset(path, args.preset)
    base = load_params(path, preset=base_name)
    with Display.from_args(args).spinner("designing"):
        result = tune(base, args.output, args.margin_deg, GAIN_MARGIN_MIN_DB,
                      preset=args.write)
    print(format_tune(result))
    if not result.ok:
        if args.write:
            print(f"not written: the design does not meet the margins ({path} unchanged)")
        return EXIT_FAILED
    if args.write:
        comment = textwrap.wrap(
            f"Written by `ude-offboard tune {args.config} --output {args.output} "
            f"--margin-deg {args.margin_deg:g}` (limits from preset {base_name!r}): the "
            f"highest bandwidths with >= {args.margin_deg:g} deg phase and >= "
            f"{GAIN_MARGIN_MIN_DB:g} dB gain margin, and the estimator noise inside its "
            f"limits (control/tuning.py). Check it with `ude-offboard analyze {args.config} "
            f"--preset {args.write} --output {args.output}`.", 92, break_on_hyphens=False,
            break_long_words=False)
        write_preset(path, args.write, result.preset_table(), comment)
        written = load_params(path, preset=args.write)
        if not analyze_output(written, args.output).meets(args.margin_deg,
                                                          GAIN_MARGIN_MIN_DB):
            print(f"wrote [presets.{args.write}] to {path}, but it reads back short of the "
                  "margins")
            return EXIT_FAILED
        print(f"wrote [presets.{args.write}] to {path} (read back: meets the margins)")
    return EXIT_OK


def experiment_main(args: argparse.Namespace) -> int:
    """Fly, print (or --json), write DIR/<case>_<tag>.json and .txt, and the figures."""
    display = Display.from_args(args)
    names = [fd.name for fd in flights_for(args.case)]
    views: dict[str, FlightView] = {}
    with display.bars() as bars:

        def progress(flight: str, line: str) -> None:
            view = views.get(flight)
            if view is None:  # the next flight: the one before it has ended
                for v in views.values():
                    v.finish()
                k = names.index(flight) + 1 if flight in names else len(views) + 1
                view = views[flight] = FlightView(display, bars, f"{k}/{len(names)} {flight}")
            view(line)

        res = run_experiment(args.case, args.out, seed=args.seed, output=args.output,
                             noise=args.noise, status=display.message, progress=progress)
    out = Path(args.out)
    tag = experiment_tag(args.output, args.noise, args.seed)
    doc = json_text("experiment", res.as_dict())
    (out / f"{args.case}_{tag}.json").write_text(doc + "\n")
    (out / f"{args.case}_{tag}.txt").write_text(format_result(res) + "\n")
    display.result(doc if display.json else format_result(res))
    if args.plots:
        with display.spinner("writing figures"):
            paths = plot_experiment(res, out / f"plots_{args.case}_{tag}")
        for p in paths:
            display.message(f"wrote {p}")
    return EXIT_OK if res.ok else EXIT_FAILED
