"""`ude-offboard demo` and `ude-offboard fly`: options to a FlightSpec, status lines, signals,
the closing report and the exit code."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from typing import Any

from ude_offboard.analysis.report import format_report, report_from_log
from ude_offboard.cli.exit_codes import EXIT_FLIGHT_FAILED, EXIT_LINK, EXIT_OK
from ude_offboard.config import key_file_from
from ude_offboard.flight.runner import fly
from ude_offboard.flight.simulated import fly_simulated
from ude_offboard.flight.spec import FlightSpec

DEMO_LOG = "demo.mcap"


def spec_from_args(args: argparse.Namespace, connect: str, **extra: Any) -> FlightSpec:
    return FlightSpec(
        connect=connect, output=args.output, mission=args.mission,
        trajectory_csv=args.trajectory, duration_s=args.duration, config_path=args.config,
        preset=args.preset, controller=args.controller, log_path=args.log,
        max_error_m=args.max_error_m, signing_key_file=key_file_from(args.signing_key_file),
        origin=args.origin, altitude_m=args.altitude, center_ne_m=args.center, **extra)


def demo_main(args: argparse.Namespace) -> int:
    log_path = args.log or DEMO_LOG
    spec = spec_from_args(args, "")
    spec_args = {k: v for k, v in spec.as_dict().items() if k not in ("connect", "stale_s")}
    spec_args["log_path"] = log_path
    mode = "realtime" if args.realtime else "lockstep"
    print(f"demo: {spec.mission} mission, {spec.output} output, scenario {args.scenario}, "
          f"{mode} clock, logging to {log_path}")
    t0 = time.monotonic()
    res = fly_simulated(spec_args, args.scenario, seed=args.seed, lockstep=not args.realtime,
                        status=print)
    wall = time.monotonic() - t0
    print(f"flight finished: {res.reason} ({res.active_steps} controlled steps, "
          f"{wall:.1f} s wall)")
    rep = report_from_log(log_path)
    print(format_report(rep))
    return EXIT_OK if res.passed and rep.samples > 0 else EXIT_FLIGHT_FAILED


def fly_main(args: argparse.Namespace) -> int:
    """Ctrl-C (or SIGTERM) stops cleanly: streaming stops, the vehicle is told to land, the log
    is finished; that counts as success (exit 0) once the vehicle acknowledged the stop."""
    spec = spec_from_args(args, args.connect, profile=args.profile, arm_order=args.arm_order,
                          setup_timeout_s=args.setup_timeout, stale_s=args.stale_ms * 1e-3,
                          min_rate_hz=args.min_rate_hz, max_rtt_s=args.max_rtt_ms * 1e-3,
                          vehicle_sysid=args.vehicle_sysid)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)

    live = sys.stdout.isatty()

    def status(line: str) -> None:
        # On a terminal the periodic status rewrites one line; events get lines of their own.
        if live and not line.startswith("["):
            print("\r" + line.ljust(100), end="", flush=True)
        else:
            print(("\n" if live else "") + line, flush=True)

    res = fly(spec, status=status, stop_event=stop)
    if live:
        print()
    print(f"flight finished: {res.reason}", flush=True)
    if not res.vehicle_seen:
        return EXIT_LINK  # nothing usable ever came from the vehicle
    if spec.log_path:
        print(format_report(report_from_log(spec.log_path)))
    elif res.verdict is not None:
        print(res.verdict.line())
    return EXIT_OK if res.passed else EXIT_FLIGHT_FAILED
