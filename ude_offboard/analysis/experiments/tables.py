"""The experiments' results and their tables, beside the paper's hardware numbers."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ude_offboard.analysis.experiments.cases import (
    CASE3_SCENARIOS,
    CONTROLLERS,
    LISSAJOUS_CLOCK_OFFSET_S,
    PAPER_CASE1_WINDOW_S,
    PAPER_TABLE2,
    PAPER_TOSS_TIME_S,
    ROMAN,
)
from ude_offboard.analysis.report import json_safe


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
        return json_safe(dataclasses.asdict(self))  # type: ignore[return-value]

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2, sort_keys=True, allow_nan=False)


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
    w, wm = m["window_after_launch_s"], m["window_mission_s"]
    win = (f"launch detection + {w[0]:g} s to + {w[1]:g} s, mission time {_f(wm[0], 2)}-"
           f"{_f(wm[1], 2)} s (the paper's {PAPER_CASE1_WINDOW_S[0]:g}-"
           f"{PAPER_CASE1_WINDOW_S[1]:g} s with its toss at {PAPER_TOSS_TIME_S:g} s)")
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
        + (f"; verdict {v['verdict'].get('verdict')}" if v.get("verdict") else "")
        + (f"; {v['unanswered_ticks']} ticks unanswered: not reproducible"
           if v.get("unanswered_ticks") else "") + ")"
        for k, v in res.flights.items())
    return body + "\n" + logs + ("" if res.ok else "\nexperiment FAILED: a flight failed")


def _label(res: ExperimentResult) -> str:
    sensors = "noisy sensors (--noise)" if res.noise else "scenario sensors"
    return f"{res.output} output, {sensors}, seed {res.seed}"
