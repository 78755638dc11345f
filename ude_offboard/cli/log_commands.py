"""`ude-offboard report | replay | export | import`: commands on MCAP logs."""

from __future__ import annotations

import argparse
import math

from ude_offboard.analysis.plots import plot_log
from ude_offboard.analysis.report import format_report, report_from_log
from ude_offboard.cli.exit_codes import EXIT_FAILED, EXIT_OK
from ude_offboard.errors import ConfigError
from ude_offboard.flight.replay import rerun, resend
from ude_offboard.log import export_tlog, import_tlog


def report_main(args: argparse.Namespace) -> int:
    window = None
    if args.window is not None:
        t0, t1 = args.window
        if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
            raise ConfigError("--window", "finite T0 < T1 (seconds)", args.window)
        window = (t0, t1)
    rep = report_from_log(args.log, window)
    print(rep.to_json() if args.json else format_report(rep))
    if args.plots:
        for p in plot_log(args.log, args.plots):
            print(f"wrote {p}")
    return EXIT_OK if rep.samples > 0 else EXIT_FAILED


def replay_main(args: argparse.Namespace) -> int:
    if args.to:
        n = resend(args.log, args.to, args.speed)
        print(f"resent {n} vehicle frames to {args.to}")
        return EXIT_OK
    res = rerun(args.log)
    if res.note:
        print(res.note)
    if res.compared == 0 and res.mismatch_count == 0:
        print(f"replayed {res.steps} steps: no controlled step in the log, nothing to compare")
        return EXIT_FAILED
    print(f"replayed {res.steps} steps, compared {res.compared} commands and "
          f"{res.frames_compared} setpoint frames: "
          + ("all identical" if res.ok else f"{res.mismatch_count} mismatching fields"))
    for line in res.mismatches:
        print("  " + line)
    return EXIT_OK if res.ok else EXIT_FAILED


def export_main(args: argparse.Namespace) -> int:
    n = export_tlog(args.log, args.tlog, directions=("rx",) if args.rx_only else ("rx", "tx"))
    print(f"wrote {n} frames to {args.tlog}")
    return EXIT_OK


def import_main(args: argparse.Namespace) -> int:
    n = import_tlog(args.tlog, args.mcap)
    print(f"wrote {n} frames to {args.mcap}")
    return EXIT_OK
