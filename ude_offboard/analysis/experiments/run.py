"""Flying an experiment: every flight of a case over loopback MAVLink, then its metrics."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from functools import partial
from pathlib import Path
from typing import Any

from ude_offboard.analysis.experiments.cases import NOISE_SENSORS, flights_for
from ude_offboard.analysis.experiments.metrics import (
    case1_metrics,
    case2_metrics,
    case3_ratios,
    step_metrics,
    step_time_from_scenario,
    unanswered_ticks,
)
from ude_offboard.analysis.experiments.tables import ExperimentResult
from ude_offboard.config import DEFAULT_PRESET, bundled_params
from ude_offboard.flight.simulated import Scenario, fly_simulated, scenario
from ude_offboard.log import STATE_TOPIC, read_log

EXPERIMENT_PRESET = DEFAULT_PRESET  # both controllers, the same preset (Case III)


def scenario_for(name: str, noise: bool) -> Scenario:
    """The bundled scenario; with `noise`, its [sensors] table replaced by NOISE_SENSORS."""
    return scenario(name, NOISE_SENSORS if noise else None)


def experiment_tag(output: str, noise: bool, seed: int) -> str:
    """The file-name tag of a run's logs, tables and figures."""
    return f"{'noisy' if noise else 'ideal'}_{output}_s{seed}"


def run_experiment(case: str, out_dir: str | Path, seed: int = 0, output: str = "actuator",
                   noise: bool = False, status: Callable[[str], None] | None = None,
                   durations: Mapping[str, float] | None = None,
                   progress: Callable[[str, str], None] | None = None) -> ExperimentResult:
    """Fly every flight of a case, write their logs to out_dir, compute the metrics.

    `status` gets a line per flight before and after it; `progress` the flight's name and
    each of its status lines while it flies (flight.runner.StatusLine: events and a periodic
    line, with the mission time and the planned length as attributes, for a progress display).

    Each flight is flight.simulated.fly_simulated in lockstep (its offboard session then runs on the
    vehicle's clock). `durations` overrides the mission seconds per case (tests fly shorter
    flights). A telemetry tick of the controlled flight left unanswered (`unanswered_ticks`,
    a stall of this process longer than the vehicle's lockstep timeout) would make the run
    irreproducible: it is counted and shown."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tag = experiment_tag(output, noise, seed)
    sensors = NOISE_SENSORS if noise else None
    res = ExperimentResult(case=case, seed=seed, output=output, noise=noise,
                           sensors=dict(sensors) if sensors else {})
    per: dict[str, Any] = {}
    toss = bundled_params(EXPERIMENT_PRESET).toss
    launch_accel = toss.launch_accel_m_s2 if toss is not None else None
    for fd in flights_for(case):
        sc = scenario_for(fd.scenario, noise)
        if not noise:
            res.sensors = {fd.scenario: dataclasses.asdict(sc.sensors), **res.sensors}
        log = out / f"{fd.name}_{tag}.mcap"
        duration = (durations or {}).get(case, fd.duration_s)
        spec_args = {"mission": fd.mission, "duration_s": duration, "output": output,
                     "preset": EXPERIMENT_PRESET, "controller": fd.controller, "log_path": str(log)}
        if status is not None:
            status(f"flying {fd.name} ({fd.scenario}, {fd.controller}, {output}, "
                   f"{duration:g} s) -> {log}")
        t0 = time.monotonic()
        fr = fly_simulated(spec_args, sc, seed=seed, lockstep=True,
                           status=None if progress is None else partial(progress, fd.name),
                           extra_metadata={"experiment": {"case": case, "flight": fd.name,
                                                          "noise": noise}})
        wall = time.monotonic() - t0
        records = read_log(str(log), topics=[STATE_TOPIC]).state_records()
        unanswered = unanswered_ticks(records)
        res.flights[fd.name] = {"log": str(log), "scenario": fd.scenario,
                                "controller": fd.controller, "completed": fr.completed,
                                "reason": fr.reason, "invalid_steps": fr.invalid_steps,
                                "verdict": fr.verdict.as_dict() if fr.verdict else {},
                                "unanswered_ticks": unanswered}
        if status is not None:
            status(f"  {fr.reason}, {fr.active_steps} controlled steps, {wall:.1f} s wall"
                   + (f", {unanswered} ticks unanswered (not reproducible)"
                      if unanswered else ""))
        # A tick left unanswered means the vehicle advanced on its own timeout: the run
        # is then not the one its seed defines, so it does not count as a result.
        res.ok = (res.ok and fr.completed and fr.passed and fr.invalid_steps == 0
                  and unanswered == 0)
        if case == "case1":
            res.metrics = case1_metrics(records, launch_accel)
            res.ok = res.ok and bool(res.metrics.get("launch_detected"))
        elif case == "case2":
            res.metrics = case2_metrics(records)
        else:
            step = step_time_from_scenario(sc)
            if step is None:  # nominal: split where the coin_step scenario steps
                step = step_time_from_scenario(scenario_for("case3_coin_step", False))
            per[f"{fd.controller}_{fd.scenario}"] = step_metrics(records, float(step or 0.0))
    if case == "case3":
        res.metrics = {"per_flight": per, "ratios": case3_ratios(per)}
    return res
