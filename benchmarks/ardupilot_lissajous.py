"""The companion flying the simulated vehicle in its ArduPilot personality (ArduCopter 4.6's
GUIDED_NOGPS, `sim-vehicle --stack ardupilot`, docs/px4-compat.md §14) with the vehicle of
configs/ardupilot_sitl_quad.toml: the paper's Lissajous at 1 m for 60 s, `--output attitude`,
`--profile ardupilot`, in lockstep over loopback UDP, one row per preset, beside the figures
measured on real ArduCopter 4.6.3 SITL ('+' frame, 3.0 kg; GUID_OPTIONS 8, ATC_ANGLE_BOOST 0).
RMSE per axis over the report's window (the mission after take-off), against the estimate.

    python benchmarks/ardupilot_lissajous.py [--presets hand,tuned_attitude] [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ude_offboard.analysis.report import report_from_log
from ude_offboard.config import bundled_config
from ude_offboard.flight.simulated import fly_simulated

CONFIG = str(bundled_config("ardupilot_sitl_quad"))
# Real ArduCopter 4.6.3 SITL, the same Lissajous (x / y / z mm RMSE against the estimate).
REAL_ARDUPILOT_MM = {
    "Mambo `default` gains (real SITL)": (36.6, 35.2, 2.3),
    "T_xi 0.3 s, k1 = k2 = 3 (real SITL)": (19.4, 17.9, 0.9),
    "ArduPilot's own GUIDED position control (real SITL)": (34.8, 20.2, 0.9),
}


def fly_preset(preset: str, scenario: str, out: Path
               ) -> tuple[tuple[float, float, float], bool, float]:
    log = out / f"ardupilot_{preset}_{scenario}.mcap"
    args = {"output": "attitude", "mission": "lissajous", "duration_s": 60.0,
            "config_path": CONFIG, "preset": preset, "profile": "ardupilot",
            "log_path": str(log)}
    t0 = time.monotonic()
    res = fly_simulated(args, scenario, stack="ardupilot",
                        vehicle_params={"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 0.0})
    wall = time.monotonic() - t0
    rep = report_from_log(str(log))
    rmse = tuple(1e3 * v for v in rep.rmse_pos_m)
    return rmse, res.passed, wall  # type: ignore[return-value]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default="hand,tuned_attitude",
                    help="comma-separated presets of configs/ardupilot_sitl_quad.toml")
    ap.add_argument("--scenarios", default="hover",
                    help="comma-separated scenarios: `hover` (exact sensors, still air, as "
                    "SITL's default noise-free GPS) and `px4_sih_lissajous` (linear drag and "
                    "EKF-like estimate errors of PX4 SIH's GPS)")
    ap.add_argument("--out", default=None, help="where the logs go (default: a temp dir)")
    a = ap.parse_args()
    out = Path(a.out or tempfile.mkdtemp(prefix="ardupilot_lissajous_"))
    out.mkdir(parents=True, exist_ok=True)
    print("| gains | scenario | RMSE x / y / z mm | verdict |")
    print("|---|---|---|---|")
    for scenario in a.scenarios.split(","):
        for preset in a.presets.split(","):
            rmse, passed, wall = fly_preset(preset, scenario, out)
            print(f"| `{preset}` (simulated ArduCopter) | {scenario} | {rmse[0]:.1f} / "
                  f"{rmse[1]:.1f} / {rmse[2]:.1f} | {'passed' if passed else 'FAILED'} "
                  f"({wall:.0f} s wall) |")
    for name, (x, y, z) in REAL_ARDUPILOT_MM.items():
        print(f"| {name} | real | {x:.1f} / {y:.1f} / {z:.1f} | |")


if __name__ == "__main__":
    main()
