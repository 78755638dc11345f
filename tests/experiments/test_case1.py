"""Case I over MAVLink: launch detected from the accelerometer, five stages, hover, table."""

from __future__ import annotations

import itertools
import math

import pytest

from ude_offboard.analysis.experiments import (
    CASE1_WINDOW_AFTER_LAUNCH_S,
    PAPER_TABLE2,
    format_result,
)
from ude_offboard.log import read_log

pytestmark = pytest.mark.slow


def test_flight_completes_and_launch_is_detected_from_the_accelerometer(case1) -> None:
    assert case1.ok
    m = case1.metrics
    assert m["launch_detected"]
    recs = [r for r in read_log(case1.flights["case1_ude"]["log"]).state_records() if r["active"]]
    norm = [math.sqrt(sum(a * a for a in r["accel_frd_m_s2"])) for r in recs]
    first2 = next(i for i, r in enumerate(recs) if r["stage"] == 2)
    # Held in the hand: the accelerometer reads the hand's reaction (|a| ~ g) ...
    held = [n for r, n in zip(recs[:first2], norm, strict=False)
            if r["t_mission_s"] < m["release_t_mission_s"]]
    assert held and min(held) > 8.0
    # ... released: free fall, and stage 2 starts once the 20 ms average is below 3 m/s^2.
    assert max(norm[first2 - 3:first2 + 1]) < 3.0
    assert 0.0 < m["launch_delay_s"] <= 0.03
    # Still upside down at the launch (the paper's release attitude, > 115 deg from level).
    assert m["tilt_at_launch_deg"] > 115.0


def test_all_five_stages_in_order_then_hover(case1) -> None:
    m = case1.metrics
    assert m["stages_reached"] == [1, 2, 3, 4, 5]
    t = [m["stage_times_mission_s"][str(k)] for k in (1, 2, 3, 4, 5)]
    assert t == sorted(t)
    recs = [r for r in read_log(case1.flights["case1_ude"]["log"]).state_records() if r["active"]]
    stages = [r["stage"] for r in recs]
    assert all(b >= a for a, b in itertools.pairwise(stages))
    hold = recs[-1]["pos_ref_ned_m"]
    for r in recs[-400:]:  # the last 2 s: hovering at the captured point, 1 m up
        assert max(abs(a - b) for a, b in zip(r["pos_ned_m"], hold, strict=True)) < 0.01
    assert hold[2] == pytest.approx(-1.0)
    # Never reached the ground after the release.
    assert m["lowest_height_overall_m"] > 0.5


def test_table_gives_time_to_level_altitude_lost_and_table2(case1) -> None:
    m = case1.metrics
    assert 0.0 < m["time_to_level_s"] < 2.0
    assert m["time_to_level_s"] <= m["time_to_hold_s"]
    assert math.isfinite(m["altitude_lost_m"]) and m["altitude_lost_m"] >= 0.0
    assert m["lowest_height_m"] <= m["release_height_m"]
    assert m["window_complete"]
    t2 = m["table2"]
    w = t2["window_s"]
    assert w[1] - w[0] == pytest.approx(CASE1_WINDOW_AFTER_LAUNCH_S[1]
                                        - CASE1_WINDOW_AFTER_LAUNCH_S[0], abs=0.01)
    # The table's mission-time window is the report's for the same records.
    assert m["window_mission_s"] == pytest.approx(t2["window_mission_s"], abs=1e-9)
    assert m["window_mission_s"][0] == pytest.approx(
        m["launch_t_mission_s"] + CASE1_WINDOW_AFTER_LAUNCH_S[0], abs=1e-9)
    assert t2["samples"] >= 0.99 * 20 * 200
    for v in t2["rmse_pos_m"] + t2["rmse_att_vs_qm_deg"] + t2["rmse_att_vs_qr_deg"]:
        assert math.isfinite(v) and v >= 0.0
    # Steady hover with ideal position sensing: below the paper's hardware numbers.
    for ours, paper in zip(t2["rmse_pos_m"], PAPER_TABLE2["case1"]["pos_m"], strict=True):
        assert ours < paper
    text = format_result(case1)
    for s in ("time to level", "altitude lost", "hardware", "(paper)", "vs q_m", "vs q_r",
              "12.6", "0.257", "0.013"):
        assert s in text, s
