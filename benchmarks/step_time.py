"""Microseconds per full cascade step (median of N calls), per controller and mode.

    python benchmarks/step_time.py [--calls 20000] [--config configs/mambo.toml]

The 200 Hz loop has 5 ms per step; the target is <= 17 us per cascade step on CPython 3.11.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

from ude_offboard.control import Cascade, Measurement, Reference, load_params

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "mambo.toml"


def lissajous(t: float) -> Reference:
    return Reference(
        pos_ned_m=(math.sin(0.5 * t), math.sin(0.25 * t), -1.0),
        vel_ned_m_s=(0.5 * math.cos(0.5 * t), 0.25 * math.cos(0.25 * t), 0.0),
        acc_ned_m_s2=(-0.25 * math.sin(0.5 * t), -0.0625 * math.sin(0.25 * t), 0.0),
    )


def measure(ctrl: Cascade, refs: list[Reference], meas: list[Measurement],
            calls: int) -> float:
    """Median time of one `update` in microseconds (inputs prebuilt, outside the timing)."""
    times = []
    clock = time.perf_counter_ns
    n = len(refs)
    for k in range(calls):
        m, r = meas[k % n], refs[k % n]
        t0 = clock()
        ctrl.update(0.005, m, r)
        times.append(clock() - t0)
    return statistics.median(times) / 1000.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--config", default=str(CONFIG))
    args = ap.parse_args()
    n = 1000
    refs = [lissajous(0.005 * k) for k in range(n)]
    meas = [Measurement(pos_ned_m=(r.pos_ned_m[0] + 0.01, r.pos_ned_m[1] - 0.01, -1.0),
                        vel_ned_m_s=r.vel_ned_m_s, q_wxyz=(0.999, 0.02, -0.03, 0.01),
                        omega_frd_rad_s=(0.1, -0.2, 0.05)) for r in refs]
    att_refs = [Reference(attitude_wxyz=(1.0, 0.0, 0.0, 0.0), thrust_n=0.62)] * n
    rows = []
    for controller in ("ude", "hybrid"):
        params = load_params(args.config, preset="default", controller=controller)
        ctrl = Cascade(params)
        rows.append((controller, "position (Lissajous)", measure(ctrl, refs, meas, args.calls)))
        ctrl = Cascade(params)
        rows.append((controller, "attitude-only", measure(ctrl, att_refs, meas, args.calls)))
    print(f"cascade step time, median of {args.calls} calls (target <= 17 us)")
    print(f"{'controller':<11} {'mode':<22} {'us/step':>8}")
    for controller, mode, us in rows:
        print(f"{controller:<11} {mode:<22} {us:8.1f}")


if __name__ == "__main__":
    main()
