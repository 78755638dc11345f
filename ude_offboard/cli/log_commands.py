"""`ude-offboard report | replay | export | import`: commands on MCAP logs.

Each handler imports what only it needs when it runs: `report` of a 60 s log is meant to take
under a second, and the replay's link and pymavlink would be a tenth of it (docs/design.md §7.2)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ude_offboard.analysis.plots import PLOT_FIELDS, plot_flight
from ude_offboard.analysis.report import (
    REPORT_FIELDS,
    format_report,
    read_flight,
    report_from_flight,
)
from ude_offboard.cli.display import Display
from ude_offboard.cli.exit_codes import EXIT_FAILED, EXIT_OK
from ude_offboard.errors import ConfigError


def report_main(args: argparse.Namespace) -> int:
    window = None
    if args.window is not None:
        t0, t1 = args.window
        if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
            raise ConfigError("--window", "finite T0 < T1 (seconds)", args.window)
        window = (t0, t1)
    display = Display.from_args(args)
    # One read of the log for the report and its figures (analysis/report.py read_flight).
    fields = (*REPORT_FIELDS, *PLOT_FIELDS) if args.plots else REPORT_FIELDS
    flight = read_flight(args.log, fields, estimate=args.estimate)
    rep = report_from_flight(flight, window, estimate=args.estimate)
    if display.json:
        display.result_json("report", {"log": args.log, **json.loads(rep.to_json())})
    else:
        display.result(format_report(rep))
    if args.plots:
        with display.spinner("writing figures"):
            paths = plot_flight(flight, args.plots)
        for p in paths:
            display.message(f"wrote {p}")
    return EXIT_OK if rep.samples > 0 else EXIT_FAILED


def replay_main(args: argparse.Namespace) -> int:
    from ude_offboard.flight.replay import rerun, resend

    display = Display.from_args(args)
    with display.bars() as bars:
        task = bars.add(f"resend to {args.to}" if args.to else "rerun")
        unit = "frames" if args.to else "steps"

        def progress(done: int, total: int) -> None:
            bars.update(task, completed=done, total=total, done=f"{done}/{total} {unit}")

        if args.to:
            n = resend(args.log, args.to, args.speed, progress=progress)
        else:
            res = rerun(args.log, progress=progress)
    if args.to:
        display.result(f"resent {n} vehicle frames to {args.to}")
        return EXIT_OK
    if res.note:
        display.result(res.note)
    if res.compared == 0 and res.mismatch_count == 0:
        display.result(f"replayed {res.steps} steps: no controlled step in the log, nothing "
                       "to compare")
        return EXIT_FAILED
    display.result(f"replayed {res.steps} steps, compared {res.compared} commands and "
                   f"{res.frames_compared} setpoint frames: "
                   + ("all identical" if res.ok else f"{res.mismatch_count} mismatching fields"))
    for line in res.mismatches:
        display.result("  " + line)
    return EXIT_OK if res.ok else EXIT_FAILED


def export_main(args: argparse.Namespace) -> int:
    from ude_offboard.log import export_tlog

    display = Display.from_args(args)
    with display.spinner(f"writing {args.tlog}"):
        n = export_tlog(args.log, args.tlog,
                        directions=("rx",) if args.rx_only else ("rx", "tx"))
    display.result(f"wrote {n} frames to {args.tlog}")
    return EXIT_OK


def import_main(args: argparse.Namespace) -> int:
    """A .tlog (`--mcap OUT`) becomes an MCAP log; a .ulg (`--into LOG`) is added to one."""
    from ude_offboard.log import import_tlog
    from ude_offboard.log.ulog_import import import_ulog

    display = Display.from_args(args)
    if args.into is not None or Path(args.source).suffix.lower() == ".ulg":
        if args.into is None:
            raise ConfigError("--into", "the companion's MCAP log to add the ULog to", None)
        topics = None if args.topics.strip() == "all" else \
            [t.strip() for t in args.topics.split(",") if t.strip()]
        with display.spinner(f"adding {args.source} to {args.mcap or args.into}"):
            res = import_ulog(args.source, args.into, out_path=args.mcap, topics=topics)
        display.result(res.describe())
        return EXIT_OK
    if args.mcap is None:
        raise ConfigError("--mcap", "the MCAP log to write the .tlog to", None)
    n = import_tlog(args.source, args.mcap)
    display.result(f"wrote {n} frames to {args.mcap}")
    return EXIT_OK
