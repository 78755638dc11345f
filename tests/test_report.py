"""Report metrics and times against flights whose errors and times are known by construction."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from ude_offboard.analysis.report import (
    build_report,
    euler_errors_deg,
    format_report,
    report_from_log,
    vehicle_times_s,
)
from ude_offboard.control import quaternion as qm
from ude_offboard.log import FlightLogWriter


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


def _flight(t0_s: float, t_active_s: float, t1_s: float) -> list[dict]:
    """200 Hz records from vehicle time t0_s, ACTIVE (mission clock 0) at t_active_s."""
    out = []
    for k in range(round((t1_s - t0_s) * 200) + 1):
        t = t0_s + k * 0.005
        active = t >= t_active_s - 1e-9
        r = _rec(t, (0.0, 0.0, -1.0), (0.001 * k, 0.0, -1.0),
                 stage_name="lissajous" if active else "setup")
        out.append({**r, "active": active, "t_mission_s": t - t_active_s if active else 0.0})
    return out


def test_the_report_speaks_mission_time_with_vehicle_time_beside() -> None:
    recs = _flight(5.0, 8.0, 20.0)
    ev = [{"kind": "failstop", "text": "stale", "t_s": 1234.5, "t_vehicle_s": 12.25}]
    rep = build_report(recs, [r["t_s"] for r in recs], ev, window=(10.0, 15.0))
    assert rep.mission_start_vehicle_s == pytest.approx(8.0)
    assert rep.window_vehicle_s == (10.0, 15.0)
    assert rep.window_s == pytest.approx((2.0, 7.0))
    assert rep.stages == pytest.approx({"setup": -3.0, "lissajous": 0.0})
    assert rep.events[0]["t_mission_s"] == pytest.approx(4.25)
    assert rep.events[0]["t_s"] == 1234.5  # the session's clock, as logged
    text = format_report(rep)
    assert "window 2.00-7.00 s mission time (vehicle 10.00-15.00 s)" in text
    assert "4.25 s (vehicle 12.25 s): failstop: stale" in text
    js = json.loads(rep.to_json())
    assert js["window_s"] == pytest.approx([2.0, 7.0]) and js["window_vehicle_s"] == [10.0, 15.0]
    # the default window: the mission after the plan's stages, in mission time too
    assert build_report(recs).window_s == pytest.approx((0.0, 12.0))


def test_event_vehicle_times_come_from_the_state_records_log_times() -> None:
    # state records logged at wall times 1000.000 + k * 0.01 s with vehicle times 50 + k * 0.01
    log_ns = [1_000_000_000_000 + k * 10_000_000 for k in range(10)]
    t_s = [50.0 + k * 0.01 for k in range(10)]
    got = vehicle_times_s([log_ns[3] + 4_000_000, log_ns[0] - 500_000_000, log_ns[9] + 10**9],
                          log_ns, t_s)
    assert got == pytest.approx([50.034, 49.5, 51.09])
    assert all(math.isnan(v) for v in vehicle_times_s([1, 2], [], []))


def test_a_logged_flight_reports_events_at_their_mission_time(tmp_path: Path) -> None:
    base = 1_765_000_000_000_000_000
    path = tmp_path / "flight.mcap"
    recs = _flight(5.0, 8.0, 12.0)
    with FlightLogWriter(path) as log:
        for r in recs:
            t_ns = base + round(r["t_s"] * 1e9)  # the lockstep log clock: vehicle time
            log.write_state(t_ns, r, publish_time_ns=round(r["t_s"] * 1e9))
            if abs(r["t_s"] - 10.5) < 1e-9:  # the session's clock: wall time, far off
                log.write_event(t_ns + 2_000_000, "mode_drop", "left OFFBOARD", t_s=99.0)
    rep = report_from_log(str(path))
    (ev,) = rep.events
    assert ev["t_vehicle_s"] == pytest.approx(10.502) and ev["t_mission_s"] == pytest.approx(2.502)
    assert rep.window_s == pytest.approx((0.0, 4.0))
    # --window is mission time: 1-2 s of mission is 9-10 s of vehicle time
    part = report_from_log(str(path), window=(1.0, 2.0))
    assert part.window_vehicle_s == pytest.approx((9.0, 10.0))
    assert part.samples == 201
    assert "2.50 s (vehicle 10.50 s): mode_drop: left OFFBOARD" in format_report(rep)
