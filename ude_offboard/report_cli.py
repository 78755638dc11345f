"""`ude-offboard report LOG`: read a (possibly truncated) log and print its metrics."""

from __future__ import annotations

import argparse

from ude_offboard.log import read_log
from ude_offboard.report import FlightReport, build_report, format_report


def report_from_log(path: str, window: tuple[float, float] | None = None) -> FlightReport:
    contents = read_log(path)
    records = contents.state_records()
    events = contents.events()
    sent = [r["t_s"] for r in records if r.get("sent")]
    rep = build_report(records, sent, events, window)
    if contents.truncated:
        note = (f"log truncated: recovered {contents.recovered_messages} messages"
                + (f" ({contents.error})" if contents.error else ""))
        rep = FlightReport(**{**rep.__dict__, "recovered_note": note})
    return rep


def report_main(args: argparse.Namespace) -> int:
    rep = report_from_log(args.log, tuple(args.window) if args.window else None)
    if args.json:
        print(rep.to_json())
    else:
        print(format_report(rep))
    if args.plots:
        from ude_offboard.plots import plot_log

        for p in plot_log(args.log, args.plots):
            print(f"wrote {p}")
    return 0 if rep.samples > 0 else 1
