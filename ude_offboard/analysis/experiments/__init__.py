"""The paper's three flight experiments (Section V.C), flown over MAVLink against sim_vehicle.

`ude-offboard experiment case1|case2|case3 [--noise] [--seed N] [--output ...] [--out DIR]
[--json] [--plots]` flies each case over real loopback UDP against the bundled simulated
vehicle in lockstep, one MCAP log per flight, and prints the paper's tables beside ours:

- Case I (attitude recovery from a hand toss, Figs. 5-8, Table II): mission "toss",
  scenario case1_toss (released 2.4 s after the vehicle is armed in OFFBOARD, at the paper's
  attitude, spinning). The paper's Table II window is 15-35 s of a run tossed at 2.4 s; ours
  is the same 20 s placed the same way after the launch: from launch detection + 12.6 s to
  launch detection + 32.6 s. Also the time to level (stage 2 -> stage 3 of the five-stage
  recovery) and the altitude lost (release height minus the lowest height after release).
- Case II (Lissajous xi_r = [sin 0.5t, sin 0.25t, -1] m in 1.6 m/s wind, Figs. 9-12,
  Table II): window = the Lissajous at full rate (after take-off, settle and ramp).
- Case III (comparison with the hybrid controller of the paper's [1], Figs. 14-15): both
  controllers (same parameters, preset `default`) in the nominal scenario and with the 6 g
  coin from t = 0 plus a 0.002 N m roll and pitch torque step; RMSE before and after the
  step, the peak error after it, and the ratio hybrid / UDE.

Attitude errors are the ZYX Euler-angle differences (report.euler_errors_deg) against q_m
(the reference model's output, eq 14, which the attitude UDE (15)-(31) tracks) and against
q_r (the thrust-vectoring target of eq 13), labelled as such.

Determinism: in lockstep the companion's offboard session runs on the vehicle's clock
(flight.simulated.fly_simulated), so with a given seed every flight, and every table, is the
same run to run.

Modules: cases (the flights and the paper's numbers), metrics (from `/ude/state` records as
plain dicts), tables (results and formatting), run (the flying).
"""

from ude_offboard.analysis.experiments.cases import (
    CASE1_WINDOW_AFTER_LAUNCH_S,
    CASES,
    LISSAJOUS_CLOCK_OFFSET_S,
    NOISE_SENSORS,
    PAPER_TABLE2,
    FlightDef,
    flights_for,
)
from ude_offboard.analysis.experiments.metrics import (
    case1_metrics,
    case2_metrics,
    case3_ratios,
    step_metrics,
    step_time_from_scenario,
    table2_metrics,
    unanswered_ticks,
)
from ude_offboard.analysis.experiments.run import (
    experiment_tag,
    run_experiment,
    scenario_for,
)
from ude_offboard.analysis.experiments.tables import (
    ExperimentResult,
    format_result,
    format_table2,
)

__all__ = [
    "CASE1_WINDOW_AFTER_LAUNCH_S",
    "CASES",
    "LISSAJOUS_CLOCK_OFFSET_S",
    "NOISE_SENSORS",
    "PAPER_TABLE2",
    "ExperimentResult",
    "FlightDef",
    "case1_metrics",
    "case2_metrics",
    "case3_ratios",
    "experiment_tag",
    "flights_for",
    "format_result",
    "format_table2",
    "run_experiment",
    "scenario_for",
    "step_metrics",
    "step_time_from_scenario",
    "table2_metrics",
    "unanswered_ticks",
]
