"""The experiments' metrics, from a flight's `/ude/state` records (plain dicts): Table II over
a window, Case I's recovery figures, Case III's before/after-the-step errors and ratios.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ude_offboard.analysis.experiments.cases import (
    CASE1_WINDOW_AFTER_LAUNCH_S,
    CASE3_SCENARIOS,
)
from ude_offboard.analysis.report import build_report, default_window, euler_errors_deg, peak, rms
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm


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
        "window_s": list(rep.window_vehicle_s),  # the window given, vehicle time
        "window_mission_s": list(rep.window_s),  # the same in mission time (report.py)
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
                  launch_accel_m_s2: float | None = None) -> dict[str, Any]:
    """Case I: stages, time to level, altitude lost, and Table II over the shifted window."""
    if launch_accel_m_s2 is None:  # the bundled default preset's free-fall threshold
        toss = bundled_params().toss
        launch_accel_m_s2 = toss.launch_accel_m_s2 if toss is not None else math.nan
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
        window_mission_s=[_mission_time(records, w0), _mission_time(records, min(w1, t_end))],
        window_complete=t_end >= w1 - 1e-6,
        table2=table2_metrics(records, (w0, min(w1, t_end))),
    )
    return out


def case2_metrics(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    w = default_window(records)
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


def step_metrics(records: Sequence[Mapping[str, Any]], step_t_s: float) -> dict[str, Any]:
    """Case III: RMSE before / after the step (vehicle time `step_t_s`) and the peak after.

    Before: the Lissajous at full rate up to the step; after: the step to the end. Position
    x, y, z (m) and roll, pitch (deg, against q_m)."""
    t0, t1 = default_window(records)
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
        "before": {"rmse_pos_m": list(rms(eb)), "rmse_rp_vs_qm_deg": list(rms(ab)[:2]),
                   "samples": len(before)},
        "after": {"rmse_pos_m": list(rms(ea)), "rmse_rp_vs_qm_deg": list(rms(aa)[:2]),
                  "peak_pos_m": list(peak(ea)), "peak_rp_vs_qm_deg": list(peak(aa)[:2]),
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
