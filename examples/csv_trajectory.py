"""A trajectory of your own from a CSV file, flown against the bundled simulated vehicle.

The file has one row per knot, `t, x, y, z, yaw` (seconds; NED metres from the mission's
origin, so z = -1 is 1 m up; yaw in radians, or in degrees when the header names the last
column `yaw_deg`). The mission splines the rows (C2 cubic, at rest at both ends), so only the
knots are written; `CsvTrajectory.from_text` checks a file the way the flight will read it.

This example writes a figure eight (`--period S` for one loop, default 16 s), flies it over
loopback MAVLink on the lockstep clock (what `ude-offboard demo` does), logs it to MCAP and
prints the report. The same file flies a real vehicle with

    ude-offboard fly --connect udpin:0.0.0.0:14540 --mission trajectory --trajectory eight.csv

    python examples/csv_trajectory.py [--period 16] [--out DIR]
"""

import argparse
import math
from pathlib import Path

from ude_offboard.analysis.report import format_report, report_from_log
from ude_offboard.control import CsvTrajectory
from ude_offboard.flight.simulated import fly_simulated

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--period", type=float, default=16.0, help="seconds per loop (default 16)")
ap.add_argument("--out", default=".", help="where eight.csv and eight.mcap go (default .)")
args = ap.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

# A figure eight (a Gerono lemniscate) at 1.2 m, the heading sweeping +-45 deg, 24 knots.
rows = ["t, x, y, z, yaw_deg"]
n = 24
for i in range(n + 1):
    s = 2.0 * math.pi * i / n
    x, y = 0.8 * math.sin(s), 0.4 * math.sin(2.0 * s)
    rows.append(f"{args.period * i / n:.3f}, {x:.4f}, {y:.4f}, -1.2, {45.0 * math.sin(s):.2f}")
csv_path = out / "eight.csv"
csv_path.write_text("\n".join(rows) + "\n", encoding="utf-8")

mission = CsvTrajectory.from_text(csv_path.read_text(encoding="utf-8"), source=str(csv_path))
print(f"{csv_path}: {len(mission.knots_s)} knots over {mission.knots_s[-1]:.1f} s, fastest leg "
      f"{max(mission.row_speeds_m_s()):.2f} m/s")

log_path = out / "eight.mcap"
result = fly_simulated({"mission": "trajectory", "trajectory_csv": str(csv_path),
                        "duration_s": args.period + 1.0, "output": "actuator",
                        "log_path": str(log_path)}, "hover", seed=0, lockstep=True)
print(f"flight finished: {result.reason}")
print(format_report(report_from_log(str(log_path))))
raise SystemExit(0 if result.passed else 1)
