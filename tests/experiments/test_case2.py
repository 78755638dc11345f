"""Case II over MAVLink: the Lissajous in wind within the loopback thresholds."""

from __future__ import annotations

import math

import pytest

from ude_offboard.analysis.experiments import format_result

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
