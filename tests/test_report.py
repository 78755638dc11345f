"""Report metrics against flights whose errors are known by construction."""

from __future__ import annotations

import math

import pytest

from ude_offboard.analysis.report import build_report, euler_errors_deg, format_report
from ude_offboard.control import quaternion as qm


def _rec(t: float, pos, ref, q=(1.0, 0.0, 0.0, 0.0), q_m=(1.0, 0.0, 0.0, 0.0),
         q_r=(1.0, 0.0, 0.0, 0.0), stage_name="lissajous", sent=True, lat=0.001) -> dict:
    return {"t_s": t, "active": True, "stage_name": stage_name, "pos_ned_m": list(pos),
            "pos_ref_ned_m": list(ref), "q_wxyz": list(q), "q_m_wxyz": list(q_m),
            "q_r_wxyz": list(q_r), "sent": sent, "latency_s": lat}


def test_position_rmse_of_a_known_sinusoid() -> None:
    n = 2000
    recs = [_rec(i * 0.005, (0.003 * math.sin(2 * math.pi * i / 100), 0.0, -1.0),
                 (0.0, 0.004, -1.0)) for i in range(n)]
    rep = build_report(recs, [r["t_s"] for r in recs])
    assert rep.rmse_pos_m[0] == pytest.approx(0.003 / math.sqrt(2), rel=1e-3)
    assert rep.rmse_pos_m[1] == pytest.approx(0.004)
    assert rep.rmse_pos_m[2] == 0.0
    assert rep.setpoint_rate_hz == pytest.approx(200.0)
    assert rep.latency_p50_ms == pytest.approx(1.0)


def test_plan_stages_are_outside_the_default_window() -> None:
    recs = [_rec(t, (0.5, 0.0, -1.0), (0.0, 0.0, -1.0), stage_name="takeoff") for t in (0, 1)]
    recs += [_rec(t, (0.0, 0.0, -1.0), (0.0, 0.0, -1.0)) for t in (2, 3)]
    rep = build_report(recs)
    assert rep.window_s == (2.0, 3.0) and rep.rmse_pos_m[0] == 0.0
    assert build_report(recs, window=(0.0, 3.0)).rmse_pos_m[0] > 0.3


def test_euler_errors_wrap_and_are_labelled_against_both_references() -> None:
    q = qm.from_euler_zyx(0.0, 0.0, math.radians(179.0))
    q_ref = qm.from_euler_zyx(math.radians(2.0), 0.0, math.radians(-179.0))
    e = euler_errors_deg([q], [q_ref])[0]
    assert e[0] == pytest.approx(2.0, abs=1e-9) and e[2] == pytest.approx(2.0, abs=1e-9)
    recs = [_rec(0.0, (0, 0, -1), (0, 0, -1), q=q, q_m=q, q_r=q_ref)] * 3
    rep = build_report(recs)
    assert rep.rmse_att_vs_qm_deg[0] == pytest.approx(0.0, abs=1e-9)
    assert rep.rmse_att_vs_qr_deg[0] == pytest.approx(2.0)
    text = format_report(rep)
    assert "vs q_m" in text and "vs q_r" in text


def test_empty_flight_reports_no_numbers() -> None:
    rep = build_report([])
    assert rep.samples == 0 and all(math.isnan(v) for v in rep.rmse_pos_m)
    assert "-" in format_report(rep)
    assert '"samples": 0' in rep.to_json()
