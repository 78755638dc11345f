"""The pure table helpers on synthetic records (no flight)."""

from __future__ import annotations

import json
import math

import pytest

from ude_offboard.analysis.experiments import (
    CASE1_WINDOW_AFTER_LAUNCH_S,
    NOISE_SENSORS,
    ExperimentResult,
    case1_metrics,
    case3_ratios,
    flights_for,
    format_table2,
    scenario_for,
    step_metrics,
    step_time_from_scenario,
)
from ude_offboard.cli import _parser
from ude_offboard.control import quaternion as qm

G = 9.81


def _rec(t: float, stage: int, name: str, pos, ref=None, q=qm.IDENTITY, accel=(0, 0, -G),
         q_m=None) -> dict:
    return {"t_s": t + 3.0, "t_mission_s": t, "active": True, "stage": stage,
            "stage_name": name, "pos_ned_m": list(pos), "pos_ref_ned_m": list(ref or pos),
            "q_wxyz": list(q), "q_m_wxyz": list(q_m or q), "q_r_wxyz": list(q_m or q),
            "accel_frd_m_s2": list(accel), "sent": True, "latency_s": 0.0}


def test_case1_metrics_on_a_synthetic_toss() -> None:
    dt = 0.005
    recs = [{"t_s": 0.0, "t_mission_s": 0.0, "active": False, "stage": -1}]
    flip = qm.from_euler_zyx(math.radians(-160), math.radians(-60), 0.0)
    t = 0.0
    while t < 1.0:  # held
        recs.append(_rec(t, 1, "launch detection", (0, 0, -1.5), q=flip))
        t += dt
    z = -1.5
    for k in range(8):  # free fall, detected after 4 samples
        recs.append(_rec(t, 1 if k < 4 else 2, "attitude", (0, 0, z), q=flip,
                         accel=(0, 0, 0.1)))
        t += dt
        z += 0.01
    for stage, name, n in ((2, "attitude", 40), (3, "height", 20), (4, "h vel", 20),
                           (5, "position hold", 7200)):
        for _ in range(n):
            recs.append(_rec(t, stage, name, (0, 0, z), ref=(0, 0, -1.0)))
            t += dt
            z = min(z + 0.002, -0.95) if stage < 5 else -1.0
    m = case1_metrics(recs)
    assert m["launch_detected"] and m["stages_reached"] == [1, 2, 3, 4, 5]
    assert m["release_t_mission_s"] == pytest.approx(1.0, abs=dt)
    assert m["launch_delay_s"] == pytest.approx(4 * dt, abs=1e-9)
    assert m["time_to_level_s"] == pytest.approx(44 * dt, abs=1e-6)
    assert m["release_height_m"] == pytest.approx(1.5)
    assert m["altitude_lost_m"] > 0.0
    assert m["tilt_at_launch_deg"] > 100
    assert m["window_after_launch_s"] == list(CASE1_WINDOW_AFTER_LAUNCH_S)
    # The same window in mission time (the one time base of every table the CLI prints).
    assert m["window_mission_s"] == pytest.approx(
        [m["launch_t_mission_s"] + w for w in CASE1_WINDOW_AFTER_LAUNCH_S], abs=1e-9)
    assert m["table2"]["samples"] > 0


def test_step_metrics_split_and_ratios() -> None:
    recs = [_rec(t * 0.01, 1, "takeoff" if t < 100 else "lissajous",
                 (0.001 if t < 500 else 0.004, 0, -1), ref=(0, 0, -1))
            for t in range(1000)]
    step_t = 3.0 + 5.0
    m = step_metrics(recs, step_t)
    assert m["step_t_mission_s"] == pytest.approx(5.0)
    assert m["before"]["rmse_pos_m"][0] == pytest.approx(0.001)
    assert m["after"]["rmse_pos_m"][0] == pytest.approx(0.004)
    assert m["after"]["peak_pos_m"][0] == pytest.approx(0.004)
    assert m["before"]["samples"] == 400 and m["after"]["samples"] == 500
    worse = json.loads(json.dumps(m))
    worse["after"]["rmse_pos_m"][0] *= 3.0
    r = case3_ratios({"ude_case3_coin_step": m, "hybrid_case3_coin_step": worse})
    assert r["case3_coin_step"]["after"]["rmse_pos_m"][0] == pytest.approx(3.0)
    assert math.isnan(r["case3_coin_step"]["after"]["rmse_pos_m"][1])  # 0 / 0


def test_json_has_no_nan_and_table_labels() -> None:
    res = ExperimentResult(case="case2", seed=0, output="actuator", noise=False, sensors={},
                           metrics={"x": math.nan, "y": [1.0, math.inf]})
    doc = json.loads(res.to_json())
    assert doc["metrics"] == {"x": None, "y": [1.0, None]}
    t2 = {"samples": 3, "rmse_pos_m": [0.001, 0.002, 0.003],
          "rmse_att_vs_qm_deg": [0.1, 0.2, 0.3], "rmse_att_vs_qr_deg": [0.2, 0.3, 0.4]}
    text = format_table2("case2", t2, "test window", "ideal")
    for s in ("Case II", "test window", "vs q_m", "vs q_r", "hardware", "0.058", "0.945"):
        assert s in text


def test_flights_scenarios_and_noise() -> None:
    assert [f.controller for f in flights_for("case3")] == ["ude", "hybrid", "ude", "hybrid"]
    assert {f.scenario for f in flights_for("case3")} == {"case3_nominal", "case3_coin_step"}
    with pytest.raises(ValueError):
        flights_for("case4")
    noisy = scenario_for("case2_wind", noise=True)
    assert noisy.sensors.delay_samples == 1 and noisy.sensors.noisy
    assert noisy.sensors.pos_noise_std_m == NOISE_SENSORS["pos_noise_std_m"]
    assert not scenario_for("case2_wind", noise=False).sensors.noisy
    assert step_time_from_scenario(scenario_for("case3_coin_step", False)) == 31.0
    assert step_time_from_scenario(scenario_for("case3_nominal", False)) is None


def test_cli_parser() -> None:
    a = _parser().parse_args(["experiment", "case3", "--noise", "--seed", "4", "--json",
                              "--plots", "--out", "d", "--output", "attitude"])
    assert (a.case, a.noise, a.seed, a.json, a.plots, a.out, a.output) == \
        ("case3", True, 4, True, True, "d", "attitude")
    b = _parser().parse_args(["experiment", "case1"])
    assert (b.output, b.out, b.seed, b.noise) == ("actuator", "experiments_out", 0, False)
    with pytest.raises(SystemExit):
        _parser().parse_args(["experiment", "case4"])


def test_unanswered_ticks_counts_only_the_controlled_flight() -> None:
    from ude_offboard.analysis.experiments import unanswered_ticks

    recs = [{"active": False, "sent": False}, {"active": True, "sent": True},
            {"active": True, "sent": False}, {"active": False, "sent": True}]
    assert unanswered_ticks(recs) == 1


def test_plots_without_matplotlib_say_what_to_install(monkeypatch) -> None:
    import sys

    from ude_offboard.analysis import plots
    from ude_offboard.errors import ConfigError

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(ConfigError, match=r"ude-offboard\[plot\]"):
        plots.plot_records([], "unused", "x")
