"""Case II (Lissajous in 1.6 m/s wind, ideal sensors, default preset) over real UDP."""

from __future__ import annotations

import math

import pytest

from ude_offboard.log import read_log


@pytest.mark.parametrize(
    ("fixture", "limits_m"),
    [("case2_actuator", (0.010, 0.005, 0.002)), ("case2_attitude", (0.020, 0.020, 0.020))],
)
def test_case2_tracking_within_limits(fixture: str, limits_m: tuple, request) -> None:
    _, res, rep = request.getfixturevalue(fixture)
    assert res.completed, res.reason
    assert res.invalid_steps == 0
    # The window is the Lissajous itself (after take-off, settle and ramp): ~56 s at 200 Hz.
    assert rep.samples > 0.9 * 56 * 200
    for axis, (rmse, limit) in enumerate(zip(rep.rmse_pos_m, limits_m, strict=True)):
        assert rmse <= limit, f"axis {'xyz'[axis]}: RMSE {rmse:.4f} m > {limit} m"
    assert all(math.isfinite(v) for v in rep.rmse_att_vs_qm_deg + rep.rmse_att_vs_qr_deg)
    assert 190.0 <= rep.setpoint_rate_hz <= 210.0
    assert not [e for e in rep.events if e["kind"] in ("mode_drop", "failstop")]


@pytest.mark.parametrize(("fixture", "setpoint"),
                         [("case2_actuator", "SET_ACTUATOR_CONTROL_TARGET"),
                          ("case2_attitude", "SET_ATTITUDE_TARGET")])
def test_log_holds_the_flight(fixture: str, setpoint: str, request) -> None:
    log, _, _ = request.getfixturevalue(fixture)
    contents = read_log(str(log))
    assert not contents.truncated
    topics = set(contents.topics)
    for t in ("/mavlink/raw/rx", "/mavlink/raw/tx", "/ude/state", "/ude/events",
              "/pose/actual", "/pose/reference", "/mavlink/rx/ATTITUDE_QUATERNION",
              "/mavlink/rx/LOCAL_POSITION_NED", "/mavlink/rx/HIGHRES_IMU",
              "/mavlink/rx/HEARTBEAT", f"/mavlink/tx/{setpoint}", "/mavlink/tx/HEARTBEAT"):
        assert t in topics, t
    # Every decoded frame has its exact raw bytes beside it.
    decoded_rx = sum(n for t, n in contents.summary.items() if t.startswith("/mavlink/rx/"))
    assert decoded_rx == contents.summary["/mavlink/raw/rx"]
    assert contents.metadata_json("config")["preset"] == "default"
    assert contents.metadata_json("flight")["output"] == fixture.split("_")[1]
    # One controller record per telemetry tick that completed a measurement.
    states = contents.messages("/ude/state")
    att = contents.summary["/mavlink/rx/ATTITUDE_QUATERNION"]
    assert abs(len(states) - att) <= 1
