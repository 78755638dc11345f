"""The companion's whole loop with full MCAP logging, against the bundled vehicle.

    python benchmarks/flight_loop.py [--duration 60] [--realtime-duration 20]

1. lockstep: a Case II flight (Lissajous, 1.6 m/s wind, `actuator` output) of --duration
   mission seconds; prints simulated seconds per wall second (target >= 12), counting the
   whole flight from the vehicle's boot (set-up and take-off included).
   The vehicle runs in a thread of this process (lockstep: flight/simulated.py says why);
   each flight twice: "pinned", its threads on one CPU and the log writer on the others
   (flight/cpu_placement.py; what `placement="auto"` does on an idle machine), and "free".
2. realtime: a hover of --realtime-duration seconds on the wall clock (vehicle in a child
   process, as in `demo --realtime`); prints the receive-to-send latency p50/p99 (target
   p99 <= 2 ms) and the jitter of the setpoint send period (nominal 5 ms).
Peak resident memory of this process and of the vehicle's is printed last.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from ude_offboard.analysis.report import report_from_log
from ude_offboard.flight.simulated import fly_simulated
from ude_offboard.log import read_log


def lockstep_row(tmp: Path, duration_s: float, output: str, placement: str) -> list[str]:
    log = tmp / f"lockstep_{output}_{placement}.mcap"
    t0 = time.perf_counter()
    res = fly_simulated({"mission": "lissajous", "duration_s": duration_s, "output": output,
                         "log_path": str(log)}, "case2_wind", lockstep=True,
                        placement=placement)
    wall = time.perf_counter() - t0
    states = read_log(str(log)).messages("/ude/state")
    sim_s = states[-1].value["t_s"] if states else float("nan")
    mb = log.stat().st_size / 1e6
    return [f"lockstep {output}", placement, f"{sim_s:.1f}", f"{wall:.1f}",
            f"{sim_s / wall:.1f}", f"{mb:.1f}", res.reason]


def realtime_row(tmp: Path, duration_s: float, output: str) -> list[str]:
    log = tmp / f"realtime_{output}.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": duration_s, "output": output,
                         "log_path": str(log)}, "hover", lockstep=False)
    rep = report_from_log(str(log))
    name = "SET_ACTUATOR_CONTROL_TARGET" if output == "actuator" else "SET_ATTITUDE_TARGET"
    sent = np.array([m.log_time_ns for m in read_log(str(log)).decoded("tx", name)], float)
    period_ms = np.diff(sent) * 1e-6
    jitter = np.abs(period_ms - 5.0)
    return [f"realtime {output}", f"{rep.latency_p50_ms:.3f}", f"{rep.latency_p99_ms:.3f}",
            f"{np.mean(period_ms):.3f}", f"{np.std(period_ms):.3f}",
            f"{np.percentile(jitter, 99):.3f}", res.reason]


def table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    out = [line, "-" * len(line)]
    out += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--realtime-duration", type=float, default=20.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows = [lockstep_row(tmp, args.duration, o, p)
                for p in ("pinned", "free") for o in ("actuator", "attitude")]
        print(table(["flight", "placement", "sim s", "wall s", "sim s / wall s", "log MB",
                     "ended"], rows))
        print()
        rows = [realtime_row(tmp, args.realtime_duration, o) for o in ("actuator", "attitude")]
        print(table(["flight", "latency p50 ms", "latency p99 ms", "period mean ms",
                     "period std ms", "|jitter| p99 ms", "ended"], rows))
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"\npeak resident memory: {rss_mb:.0f} MB (this process), "
          f"{child_mb:.0f} MB (the realtime vehicle's process)")


if __name__ == "__main__":
    main()
