"""A user trajectory from a CSV file, flown over MAVLink, then rerun from the log alone."""

from __future__ import annotations

from ude_offboard.analysis.report import report_from_log
from ude_offboard.flight.replay import rerun
from ude_offboard.flight.simulated import fly_simulated

CSV = """t, x, y, z, yaw
0, 0.0, 0.0, -1.0, 0.0
3, 0.5, 0.0, -1.2, 0.5
6, 0.5, 0.5, -1.0, 1.0
9, 0.0, 0.0, -1.0, 0.0
"""


def test_csv_trajectory_is_tracked_and_replays_without_the_file(tmp_path) -> None:
    csv = tmp_path / "square.csv"
    csv.write_text(CSV)
    log = tmp_path / "traj.mcap"
    res = fly_simulated({"mission": "trajectory", "trajectory_csv": str(csv), "duration_s": 10.0,
                         "output": "actuator", "log_path": str(log)}, "hover", lockstep=True)
    assert res.completed, res.reason
    rep = report_from_log(str(log))
    assert rep.samples > 9 * 200
    assert max(rep.rmse_pos_m) < 0.01
    csv.unlink()  # the log keeps the trajectory: the rerun needs nothing else
    out = rerun(str(log))
    assert out.ok, out.mismatches
