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
(runner.fly_simulated), so with a given seed every flight, and every table, is the same run
to run.

Pure helpers (tables from `/ude/state` records, formatting, JSON) are separate from the
flying; they take the records as plain dicts.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ude_offboard.report import build_report, euler_errors_deg

CASES = ("case1", "case2", "case3")
ROMAN = {"case1": "Case I", "case2": "Case II", "case3": "Case III"}
CONTROLLERS = ("ude", "hybrid")

# The paper's Table II (hardware, Parrot Mambo): x, y, z in m; roll, pitch, yaw in deg.
PAPER_TABLE2: dict[str, dict[str, tuple[float, float, float]]] = {
    "case1": {"pos_m": (0.005, 0.013, 0.013), "att_deg": (0.257, 0.148, 0.093)},
    "case2": {"pos_m": (0.058, 0.038, 0.020), "att_deg": (0.945, 1.365, 0.588)},
}
PAPER_CASE1_WINDOW_S = (15.0, 35.0)
PAPER_TOSS_TIME_S = 2.4
# Our Case I window, relative to launch detection (the paper's 15-35 s minus its 2.4 s toss).
CASE1_WINDOW_AFTER_LAUNCH_S = (PAPER_CASE1_WINDOW_S[0] - PAPER_TOSS_TIME_S,
                               PAPER_CASE1_WINDOW_S[1] - PAPER_TOSS_TIME_S)

CASE1_DURATION_S = 36.0   # mission seconds; launch is detected <= 3.4 s in, the window fits
CASE2_DURATION_S = 60.0   # seconds of Lissajous after take-off (6 s) and the 4 s ramp
CASE3_DURATION_S = 60.0
# FlightPlan (control/sequence.py): take-off 4 s + settle 2 s, then a 4 s ramp of the
# Lissajous clock; after the ramp the Lissajous clock is mission time - 8 s.
PLAN_MISSION_START_S = 6.0
PLAN_RAMP_S = 4.0
LISSAJOUS_CLOCK_OFFSET_S = PLAN_MISSION_START_S + PLAN_RAMP_S / 2.0
LISSAJOUS_FULL_RATE_S = PLAN_MISSION_START_S + PLAN_RAMP_S  # mission time

CASE3_SCENARIOS = ("case3_nominal", "case3_coin_step")
LAUNCH_ACCEL_M_S2 = 3.0  # the paper's free-fall threshold (toss_recovery.TossParams)

# --noise: white noise at the 200 Hz telemetry rate plus a one-sample (5 ms) delay of every
# sensed quantity, standing for a Mambo-class onboard estimate (MEMS IMU; optical-flow,
# ultrasonic and barometric position): see the README for where the values come from.
NOISE_SENSORS: dict[str, Any] = {
    "accel_noise_std_m_s2": 0.05,
    "gyro_noise_std_rad_s": 0.005,
    "pos_noise_std_m": 0.002,
    "vel_noise_std_m_s": 0.01,
    "delay_samples": 1,
}


# ----------------------------------------------------------------------------- flights
@dataclass(frozen=True)
class FlightDef:
    """One flight of an experiment."""

    name: str          # file stem of its log
    case: str
    mission: str
    scenario: str
    controller: str
    duration_s: float


def flights_for(case: str) -> list[FlightDef]:
    """The flights a case consists of (Case III: 2 controllers x 2 scenarios)."""
    if case == "case1":
        return [FlightDef("case1_ude", "case1", "toss", "case1_toss", "ude", CASE1_DURATION_S)]
    if case == "case2":
        return [FlightDef("case2_ude", "case2", "lissajous", "case2_wind", "ude",
                          CASE2_DURATION_S)]
    if case == "case3":
        return [FlightDef(f"case3_{c}_{s.removeprefix('case3_')}", "case3", "lissajous", s, c,
                          CASE3_DURATION_S) for s in CASE3_SCENARIOS for c in CONTROLLERS]
    raise ValueError(f"case: expected one of {CASES}, found {case!r}")


def scenario_for(name: str, noise: bool) -> Any:
    """The bundled scenario; with `noise`, its [sensors] table replaced by NOISE_SENSORS."""
    from sim_vehicle.scenario import load_scenario
    from sim_vehicle.sensors import SensorParams
    from ude_offboard.paths import scenario_path

    sc = load_scenario(scenario_path(name))
    if noise:
        sc = dataclasses.replace(sc, sensors=SensorParams(**NOISE_SENSORS))
    return sc


def read_records(log_path: str | Path) -> list[dict[str, Any]]:
    """The `/ude/state` records of a log (runner.py documents the fields)."""
    from ude_offboard.log import read_log

    return read_log(str(log_path)).state_records()


# ----------------------------------------------------------------------------- metrics
def unanswered_ticks(records: Sequence[Mapping[str, Any]]) -> int:
    """Telemetry ticks of the controlled flight that got no setpoint (0 in a clean run)."""
    return sum(1 for r in records if r.get("active") and not r.get("sent"))


def active_records(records: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in records if r.get("active")]


def stage_times(records: Sequence[Mapping[str, Any]]) -> dict[int, float]:
    """Vehicle time (s) of the first record of each stage of an active flight."""
    out: dict[int, float] = {}
    for r in active_records(records):
        out.setdefault(int(r["stage"]), float(r["t_s"]))
    return out


def table2_metrics(records: Sequence[Mapping[str, Any]], window_s: tuple[float, float]
                   ) -> dict[str, Any]:
    """Table II's RMSEs over a window of vehicle time: position (m), Euler angles (deg)."""
    rep = build_report(records, window=window_s)
    return {
        "window_s": list(rep.window_s),
        "samples": rep.samples,
        "rmse_pos_m": list(rep.rmse_pos_m),
        "rmse_att_vs_qm_deg": list(rep.rmse_att_vs_qm_deg),
        "rmse_att_vs_qr_deg": list(rep.rmse_att_vs_qr_deg),
        "max_pos_err_m": list(rep.max_pos_err_m),
    }


def _mission_time(records: Sequence[Mapping[str, Any]], t_s: float) -> float:
    for r in active_records(records):
        return t_s - float(r["t_s"]) + float(r["t_mission_s"])
    return math.nan


def case1_metrics(records: Sequence[Mapping[str, Any]],
                  launch_accel_m_s2: float = LAUNCH_ACCEL_M_S2) -> dict[str, Any]:
    """Case I: stages, time to level, altitude lost, and Table II over the shifted window."""
    act = active_records(records)
    st = stage_times(records)
    out: dict[str, Any] = {"stages_reached": sorted(st),
                           "stage_times_mission_s": {str(k): _mission_time(records, v)
                                                     for k, v in sorted(st.items())}}
    t_launch = st.get(2)
    if t_launch is None:
        out.update(launch_detected=False)
        return out
    # Release: the first controlled-flight sample in free fall (|a| below the threshold);
    # the launch is detected once the 20 ms average is below it, i.e. ~20 ms later.
    release = next((r for r in act if math.sqrt(sum(a * a for a in r["accel_frd_m_s2"]))
                    < launch_accel_m_s2), None)
    rel = release if release is not None else next(r for r in act if r["t_s"] >= t_launch)
    # The recovery proper: from the release until the height controller has the vertical
    # speed below its threshold (stage 4); afterwards the vehicle descends to the 1 m hold
    # height on purpose, which is not altitude lost.
    t_ctrl = st.get(4, float(act[-1]["t_s"]))
    after = [r for r in act if rel["t_s"] <= r["t_s"] <= t_ctrl] or [rel]
    h_release = -float(rel["pos_ned_m"][2])
    lowest = min(after, key=lambda r: -r["pos_ned_m"][2])
    lowest_all = min((r for r in act if r["t_s"] >= rel["t_s"]),
                     key=lambda r: -r["pos_ned_m"][2])
    hold_h = -float(act[-1]["pos_ref_ned_m"][2])
    at_launch = next(r for r in act if r["t_s"] >= t_launch)
    from ude_offboard.control import quaternion as qm

    eul = [math.degrees(a) for a in qm.to_euler_zyx(tuple(at_launch["q_wxyz"]))]
    w0, w1 = (t_launch + CASE1_WINDOW_AFTER_LAUNCH_S[0], t_launch + CASE1_WINDOW_AFTER_LAUNCH_S[1])
    t_end = float(act[-1]["t_s"])
    out.update(
        launch_detected=True,
        release_t_mission_s=_mission_time(records, float(rel["t_s"])),
        launch_t_mission_s=_mission_time(records, t_launch),
        launch_delay_s=t_launch - float(rel["t_s"]),
        euler_at_launch_deg=eul,
        tilt_at_launch_deg=math.degrees(qm.tilt_rad(tuple(at_launch["q_wxyz"]))),
        time_to_level_s=(st[3] - t_launch) if 3 in st else math.nan,
        time_to_hold_s=(st[5] - t_launch) if 5 in st else math.nan,
        release_height_m=h_release,
        lowest_height_m=-float(lowest["pos_ned_m"][2]),
        lowest_t_after_launch_s=float(lowest["t_s"]) - t_launch,
        altitude_lost_m=h_release + float(lowest["pos_ned_m"][2]),
        lowest_height_overall_m=-float(lowest_all["pos_ned_m"][2]),
        hold_height_m=hold_h,
        undershoot_below_hold_m=max(0.0, hold_h + float(lowest_all["pos_ned_m"][2])),
        q_end_wxyz=[float(v) for v in act[-1]["q_wxyz"]],
        window_after_launch_s=list(CASE1_WINDOW_AFTER_LAUNCH_S),
        window_complete=t_end >= w1 - 1e-6,
        table2=table2_metrics(records, (w0, min(w1, t_end))),
    )
    return out


def lissajous_window(records: Sequence[Mapping[str, Any]]) -> tuple[float, float]:
    """Vehicle-time window of the Lissajous at full rate (after take-off, settle, ramp)."""
    act = active_records(records)
    use = [r for r in act if r.get("stage_name") not in ("takeoff", "settle", "ramp")]
    use = use or act
    return (float(use[0]["t_s"]), float(use[-1]["t_s"])) if use else (math.nan, math.nan)


def case2_metrics(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    w = lissajous_window(records)
    return {"window_mission_s": [_mission_time(records, w[0]), _mission_time(records, w[1])],
            "table2": table2_metrics(records, w)}


def _errors(sel: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) position errors (m) and (N, 3) Euler errors vs q_m (deg)."""
    if not sel:
        return np.zeros((0, 3)), np.zeros((0, 3))
    pos = np.array([r["pos_ned_m"] for r in sel], dtype=float)
    ref = np.array([r["pos_ref_ned_m"] for r in sel], dtype=float)
    att = euler_errors_deg([r["q_wxyz"] for r in sel], [r["q_m_wxyz"] for r in sel])
    return ref - pos, att


def _rms(x: np.ndarray) -> list[float]:
    if x.size == 0:
        return [math.nan] * x.shape[1]
    return [float(v) for v in np.sqrt(np.mean(x * x, axis=0))]


def _peak(x: np.ndarray) -> list[float]:
    if x.size == 0:
        return [math.nan] * x.shape[1]
    return [float(v) for v in np.max(np.abs(x), axis=0)]


def step_metrics(records: Sequence[Mapping[str, Any]], step_t_s: float) -> dict[str, Any]:
    """Case III: RMSE before / after the step (vehicle time `step_t_s`) and the peak after.

    Before: the Lissajous at full rate up to the step; after: the step to the end. Position
    x, y, z (m) and roll, pitch (deg, against q_m)."""
    t0, t1 = lissajous_window(records)
    act = active_records(records)
    before = [r for r in act if t0 <= r["t_s"] < step_t_s]
    after = [r for r in act if step_t_s <= r["t_s"] <= t1]
    eb, ab = _errors(before)
    ea, aa = _errors(after)
    return {
        "step_t_mission_s": _mission_time(records, step_t_s),
        "before_window_mission_s": [_mission_time(records, t0),
                                    _mission_time(records, step_t_s)],
        "after_window_mission_s": [_mission_time(records, step_t_s),
                                   _mission_time(records, t1)],
        "before": {"rmse_pos_m": _rms(eb), "rmse_rp_vs_qm_deg": _rms(ab)[:2],
                   "samples": len(before)},
        "after": {"rmse_pos_m": _rms(ea), "rmse_rp_vs_qm_deg": _rms(aa)[:2],
                  "peak_pos_m": _peak(ea), "peak_rp_vs_qm_deg": _peak(aa)[:2],
                  "samples": len(after)},
    }


def _ratio(a: Sequence[float], b: Sequence[float]) -> list[float]:
    return [x / y if y > 0 else math.nan for x, y in zip(a, b, strict=True)]


def case3_ratios(per: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """hybrid / UDE for each scenario, period and metric; `per` keyed "<ctrl>_<scenario>"."""
    out: dict[str, Any] = {}
    for sc in CASE3_SCENARIOS:
        h, u = per.get(f"hybrid_{sc}"), per.get(f"ude_{sc}")
        if h is None or u is None:
            continue
        r: dict[str, Any] = {}
        for period in ("before", "after"):
            r[period] = {k: _ratio(h[period][k], u[period][k])
                         for k in ("rmse_pos_m", "rmse_rp_vs_qm_deg")}
        r["after"]["peak_pos_m"] = _ratio(h["after"]["peak_pos_m"], u["after"]["peak_pos_m"])
        r["after"]["peak_rp_vs_qm_deg"] = _ratio(h["after"]["peak_rp_vs_qm_deg"],
                                                 u["after"]["peak_rp_vs_qm_deg"])
        out[sc] = r
    return out


def step_time_from_scenario(scenario: Any) -> float | None:
    """Vehicle time (s) of the first torque injection of a scenario, if any."""
    starts = [i.start_s for i in getattr(scenario, "injections", ()) if i.kind == "torque"]
    return min(starts) if starts else None


# ----------------------------------------------------------------------------- results
@dataclass
class ExperimentResult:
    case: str
    seed: int
    output: str
    noise: bool
    sensors: dict[str, Any]
    flights: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> info
    metrics: dict[str, Any] = field(default_factory=dict)
    ok: bool = True

    def as_dict(self) -> dict[str, Any]:
        return _finite(dataclasses.asdict(self))

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2, sort_keys=True, allow_nan=False)


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def _f(v: Any, nd: int) -> str:
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "-"
    return f"{v:.{nd}f}"


def format_table2(case: str, t2: Mapping[str, Any], window_text: str, label: str) -> str:
    """A Table II block: ours (vs q_m and vs q_r) beside the paper's hardware numbers."""
    paper = PAPER_TABLE2[case]
    rows = [
        f"Table II, {ROMAN[case]}: RMSE over {window_text} "
        f"({t2['samples']} samples), {label}",
        f"{'':<12}{'sim':>10}{'sim':>10}{'hardware':>10}",
        f"{'':<12}{'vs q_m':>10}{'vs q_r':>10}{'(paper)':>10}",
    ]
    for i, ax in enumerate(("x (m)", "y (m)", "z (m)")):
        rows.append(f"{ax:<12}{_f(t2['rmse_pos_m'][i], 5):>10}{'':>10}"
                    f"{paper['pos_m'][i]:>10.3f}")
    for i, ax in enumerate(("roll (deg)", "pitch (deg)", "yaw (deg)")):
        rows.append(f"{ax:<12}{_f(t2['rmse_att_vs_qm_deg'][i], 4):>10}"
                    f"{_f(t2['rmse_att_vs_qr_deg'][i], 4):>10}{paper['att_deg'][i]:>10.3f}")
    rows.append("(position errors are against the position reference; attitude errors are "
                "ZYX Euler differences against q_m, the reference model output, and q_r, "
                "the thrust-vectoring target)")
    return "\n".join(rows)


def format_case1(m: Mapping[str, Any], label: str) -> str:
    if not m.get("launch_detected"):
        return f"Case I: launch NOT detected (stages {m.get('stages_reached')})"
    st = m["stage_times_mission_s"]
    lines = [
        f"Case I: attitude recovery after the toss ({label})",
        "stages (mission time, s): " + ", ".join(f"{k}: {_f(v, 3)}" for k, v in st.items()),
        f"released at {_f(m['release_t_mission_s'], 3)} s, launch detected "
        f"{_f(m['launch_delay_s'] * 1000, 0)} ms later at roll/pitch/yaw "
        + "/".join(_f(a, 1) for a in m["euler_at_launch_deg"])
        + f" deg (tilt {_f(m['tilt_at_launch_deg'], 1)} deg)",
        f"time to level (stage 2 -> 3): {_f(m['time_to_level_s'], 3)} s; to position hold "
        f"(stage 5): {_f(m['time_to_hold_s'], 3)} s",
        f"altitude lost: {_f(m['altitude_lost_m'], 3)} m (release height "
        f"{_f(m['release_height_m'], 3)} m, lowest {_f(m['lowest_height_m'], 3)} m "
        f"{_f(m['lowest_t_after_launch_s'], 2)} s after launch detection, between release "
        "and stage 4)",
        "attitude at the end q = [" + ", ".join(_f(v, 3) for v in m["q_end_wxyz"]) + "]",
        f"then down to the {_f(m['hold_height_m'], 2)} m hold height: lowest "
        f"{_f(m['lowest_height_overall_m'], 3)} m, undershoot "
        f"{_f(m['undershoot_below_hold_m'] * 1000, 1)} mm",
    ]
    w = m["window_after_launch_s"]
    win = (f"launch detection + {w[0]:g} s to + {w[1]:g} s (the paper's "
           f"{PAPER_CASE1_WINDOW_S[0]:g}-{PAPER_CASE1_WINDOW_S[1]:g} s with its toss at "
           f"{PAPER_TOSS_TIME_S:g} s)")
    if not m["window_complete"]:
        win += " [flight ended early: window cut]"
    lines.append(format_table2("case1", m["table2"], win, label))
    return "\n".join(lines)


def format_case2(m: Mapping[str, Any], label: str) -> str:
    w = m["window_mission_s"]
    win = (f"the Lissajous at full rate, mission time {_f(w[0], 2)}-{_f(w[1], 2)} s "
           "(paper: whole run, window not stated)")
    return format_table2("case2", m["table2"], win, label)


def format_case3(m: Mapping[str, Any], label: str) -> str:
    per = m["per_flight"]
    any_step = next((v for k, v in per.items() if k.endswith("coin_step")), None)
    lines = [f"Case III: UDE vs the hybrid controller of [1], preset default, {label}"]
    if any_step is not None:
        b, a = any_step["before_window_mission_s"], any_step["after_window_mission_s"]
        lines.append(
            f"step (coin_step only; nominal uses the same split) at mission time "
            f"{_f(any_step['step_t_mission_s'], 2)} s = Lissajous clock "
            f"{_f(any_step['step_t_mission_s'] - LISSAJOUS_CLOCK_OFFSET_S, 2)} s; before: "
            f"{_f(b[0], 2)}-{_f(b[1], 2)} s, after: {_f(a[0], 2)}-{_f(a[1], 2)} s")
    hdr = (f"{'flight':<22}{'period':<8}{'x mm':>9}{'y mm':>9}{'z mm':>9}"
           f"{'roll deg':>10}{'pitch deg':>10}")
    lines.append(hdr)

    def row(name: str, period: str, pos: Sequence[float], rp: Sequence[float],
            scale: float = 1000.0, nd: int = 3) -> str:
        return (f"{name:<22}{period:<8}"
                + "".join(f"{_f(v * scale if v is not None else v, nd):>9}" for v in pos)
                + "".join(f"{_f(v, nd):>10}" for v in rp))

    for sc in CASE3_SCENARIOS:
        for c in CONTROLLERS:
            k = f"{c}_{sc}"
            if k not in per:
                continue
            v = per[k]
            name = f"{c} {sc.removeprefix('case3_')}"
            lines.append(row(name, "before", v["before"]["rmse_pos_m"],
                             v["before"]["rmse_rp_vs_qm_deg"]))
            lines.append(row(name, "after", v["after"]["rmse_pos_m"],
                             v["after"]["rmse_rp_vs_qm_deg"]))
            lines.append(row(name, "peak", v["after"]["peak_pos_m"],
                             v["after"]["peak_rp_vs_qm_deg"]))
    lines.append("ratio hybrid / UDE (> 1: the UDE is better; 'x mm' etc. columns are ratios)")
    for sc, r in m["ratios"].items():
        name = sc.removeprefix("case3_")
        for period in ("before", "after"):
            lines.append(row(name, period, r[period]["rmse_pos_m"],
                             r[period]["rmse_rp_vs_qm_deg"], scale=1.0, nd=2))
        lines.append(row(name, "peak", r["after"]["peak_pos_m"],
                         r["after"]["peak_rp_vs_qm_deg"], scale=1.0, nd=2))
    lines.append("(RMSE in the periods; peak = max |error| after the step; roll/pitch errors "
                 "against q_m; paper: no numbers, Fig. 14 shows the hybrid degrading in roll, "
                 "pitch, x and y after the step while the UDE keeps tracking)")
    return "\n".join(lines)


def format_result(res: ExperimentResult) -> str:
    label = _label(res)
    m = res.metrics
    if res.case == "case1":
        body = format_case1(m, label)
    elif res.case == "case2":
        body = format_case2(m, label)
    else:
        body = format_case3(m, label)
    logs = "\n".join(
        f"log {k}: {v['log']} ({v['reason']}"
        + (f"; {v['unanswered_ticks']} ticks unanswered: not reproducible"
           if v.get("unanswered_ticks") else "") + ")"
        for k, v in res.flights.items())
    return body + "\n" + logs


def _label(res: ExperimentResult) -> str:
    sensors = "noisy sensors (--noise)" if res.noise else "scenario sensors"
    return f"{res.output} output, {sensors}, seed {res.seed}"


# ----------------------------------------------------------------------------- running
def run_experiment(case: str, out_dir: str | Path, seed: int = 0, output: str = "actuator",
                   noise: bool = False, status: Callable[[str], None] | None = None,
                   durations: Mapping[str, float] | None = None) -> ExperimentResult:
    """Fly every flight of a case, write their logs to out_dir, compute the metrics.

    Each flight is runner.fly_simulated in lockstep (its offboard session then runs on the
    vehicle's clock). `durations` overrides the mission seconds per case (tests fly shorter
    flights). A telemetry tick of the controlled flight left unanswered (`unanswered_ticks`,
    a stall of this process longer than the vehicle's lockstep timeout) would make the run
    irreproducible: it is counted and shown."""
    from ude_offboard.runner import fly_simulated

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tag = f"{'noisy' if noise else 'ideal'}_{output}_s{seed}"
    sensors = NOISE_SENSORS if noise else None
    res = ExperimentResult(case=case, seed=seed, output=output, noise=noise,
                           sensors=dict(sensors) if sensors else {})
    per: dict[str, Any] = {}
    for fd in flights_for(case):
        sc = scenario_for(fd.scenario, noise)
        if not noise:
            res.sensors = {fd.scenario: dataclasses.asdict(sc.sensors), **res.sensors}
        log = out / f"{fd.name}_{tag}.mcap"
        duration = (durations or {}).get(case, fd.duration_s)
        spec_args = {"mission": fd.mission, "duration_s": duration, "output": output,
                     "preset": "default", "controller": fd.controller, "log_path": str(log)}
        if status is not None:
            status(f"flying {fd.name} ({fd.scenario}, {fd.controller}, {output}, "
                   f"{duration:g} s) -> {log}")
        t0 = time.monotonic()
        fr = fly_simulated(spec_args, sc, seed=seed, lockstep=True,
                           extra_metadata={"experiment": {"case": case, "flight": fd.name,
                                                          "noise": noise}})
        wall = time.monotonic() - t0
        records = read_records(log)
        unanswered = unanswered_ticks(records)
        res.flights[fd.name] = {"log": str(log), "scenario": fd.scenario,
                                "controller": fd.controller, "completed": fr.completed,
                                "reason": fr.reason, "invalid_steps": fr.invalid_steps,
                                "unanswered_ticks": unanswered}
        if status is not None:
            status(f"  {fr.reason}, {fr.active_steps} controlled steps, {wall:.1f} s wall"
                   + (f", {unanswered} ticks unanswered (not reproducible)"
                      if unanswered else ""))
        # A tick left unanswered means the vehicle advanced on its own timeout: the run
        # is then not the one its seed defines, so it does not count as a result.
        res.ok = res.ok and fr.completed and fr.invalid_steps == 0 and unanswered == 0
        if case == "case1":
            res.metrics = case1_metrics(records)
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


def tables_equal(a: ExperimentResult, b: ExperimentResult) -> bool:
    """Same metrics (the tables); log paths and wall times aside."""
    return json.dumps(a.as_dict()["metrics"], sort_keys=True) == \
        json.dumps(b.as_dict()["metrics"], sort_keys=True)


def experiment_main(args: Any) -> int:
    """`ude-offboard experiment`: fly, print (or --json), write DIR/<case>_<tag>.json."""
    quiet = bool(args.json)

    def status(line: str) -> None:
        if not quiet:
            print(line, flush=True)

    res = run_experiment(args.case, args.out, seed=args.seed, output=args.output,
                         noise=args.noise, status=status)
    out = Path(args.out)
    tag = f"{'noisy' if args.noise else 'ideal'}_{args.output}_s{args.seed}"
    (out / f"{args.case}_{tag}.json").write_text(res.to_json() + "\n")
    (out / f"{args.case}_{tag}.txt").write_text(format_result(res) + "\n")
    if args.json:
        print(res.to_json())
    else:
        print(format_result(res))
    if args.plots:
        from ude_offboard.plots import plot_experiment

        for p in plot_experiment(res, out / f"plots_{args.case}_{tag}"):
            status(f"wrote {p}")
    return 0 if res.ok else 1
