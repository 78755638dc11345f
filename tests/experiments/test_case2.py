"""Case II over MAVLink: the Lissajous in wind within the loopback thresholds."""

from __future__ import annotations

import math

import pytest

from ude_offboard.analysis.experiments import format_result
from ude_offboard.flight.runner import StatusLine
from ude_offboard.log import read_log

pytestmark = pytest.mark.slow


def test_position_rmse_within_the_loopback_thresholds(case2) -> None:
    assert case2.ok
    t2 = case2.metrics["table2"]
    assert t2["samples"] > 0.9 * 30 * 200  # 40 s of Lissajous minus the 4 s ramp
    for axis, (rmse, limit) in enumerate(zip(t2["rmse_pos_m"], (0.010, 0.005, 0.002),
                                             strict=True)):
        assert rmse <= limit, f"{'xyz'[axis]}: {rmse:.4f} m > {limit} m"


def test_attitude_errors_reported_both_ways(case2) -> None:
    t2 = case2.metrics["table2"]
    for v in t2["rmse_att_vs_qm_deg"] + t2["rmse_att_vs_qr_deg"]:
        assert math.isfinite(v) and v >= 0.0
    # q_r is the target before the reference model: it leads q_m, so the error against it
    # is the larger one in roll and pitch.
    assert t2["rmse_att_vs_qr_deg"][0] >= t2["rmse_att_vs_qm_deg"][0]
    text = format_result(case2)
    assert "0.058" in text and "1.365" in text and "hardware" in text


def test_progress_follows_the_flight_in_mission_time(case2_progress) -> None:
    res, lines = case2_progress
    assert {f for f, _ in lines} == set(res.flights) == {"case2_ude"}
    assert all(isinstance(ln, StatusLine) for _, ln in lines)
    records = read_log(res.flights["case2_ude"]["log"]).state_records()
    active = [r for r in records if r["active"]]
    t_active = active[0]["t_s"] - active[0]["t_mission_s"]
    timed = [ln for _, ln in lines if ln.t_mission_s is not None]
    # Mission time is vehicle time since ACTIVE, as the log has it; it only moves forward.
    assert timed and all(abs(ln.t_s - ln.t_mission_s - t_active) < 1e-9 for ln in timed)
    assert [ln.t_mission_s for ln in timed] == sorted(ln.t_mission_s for ln in timed)
    became_active = next(ln for _, ln in lines if ln.event == "state" and "-> ACTIVE" in ln)
    assert became_active.t_mission_s == pytest.approx(0.0, abs=0.006)
    # The plan the progress is measured against is where the logged mission ends.
    plan = {ln.plan_s for _, ln in lines}
    assert len(plan) == 1 and plan.pop() == pytest.approx(active[-1]["t_mission_s"], abs=0.006)
    assert any(not ln.event and ln.t_mission_s is None for _, ln in lines)  # set-up: none yet
