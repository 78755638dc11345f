"""`ude-offboard demo` and `ude-offboard fly`: options to a FlightSpec, status lines, signals,
the closing report and the exit code."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from typing import Any

from ude_offboard.analysis.report import FlightReport, format_report, report_from_log
from ude_offboard.cli.display import Display, FlightView
from ude_offboard.cli.exit_codes import EXIT_FLIGHT_FAILED, EXIT_LINK, EXIT_OK
from ude_offboard.config import key_file_from, resolve_params
from ude_offboard.flight.runner import FlightResult, SessionClock, fly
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


def flight_fields(res: FlightResult, wall_s: float) -> dict[str, Any]:
    """How a flight ended, for --json (the closing line's figures)."""
    return {"reason": res.reason, "completed": res.completed, "passed": res.passed,
            "steps": res.steps, "active_steps": res.active_steps,
            "invalid_steps": res.invalid_steps, "unusable_samples": res.unusable_samples,
            "wall_s": wall_s}


def show_flight(display: Display, command: str, res: FlightResult, wall_s: float,
                log_path: str | None, rep: FlightReport | None) -> None:
    """The result: the report's table, or one JSON object holding the report's fields (as
    `report --json` prints them) and the flight's; without a log, the verdict."""
    if display.json:
        fields: dict[str, Any] = {"log": log_path, "flight": flight_fields(res, wall_s)}
        if rep is not None:
            fields.update(json.loads(rep.to_json()))
        elif res.verdict is not None:
            fields["verdict"] = res.verdict.as_dict()
        display.result_json(command, fields)
    elif rep is not None:
        display.result(format_report(rep))
    elif res.verdict is not None:
        display.result(res.verdict.line())


def demo_main(args: argparse.Namespace) -> int:
    display = Display.from_args(args)
    log_path = args.log or DEMO_LOG
    spec = spec_from_args(args, "")
    spec_args = {k: v for k, v in spec.as_dict().items() if k not in ("connect", "stale_s")}
    spec_args["log_path"] = log_path
    # A bad config or preset is an error before anything is said about the flight.
    params = resolve_params(spec.config_path, spec.preset, spec.controller)
    mode = "realtime" if args.realtime else "lockstep"
    display.message(f"demo: {spec.mission} mission, {spec.output} output, scenario "
                    f"{args.scenario}, {mode} clock, logging to {log_path}")
    t0 = time.monotonic()
    with display.bars() as bars:
        res = fly_simulated(spec_args, args.scenario, seed=args.seed,
                            lockstep=not args.realtime, params=params,
                            status=FlightView(display, bars, f"demo {spec.mission}"))
    wall = time.monotonic() - t0
    display.message(f"flight finished: {res.reason} ({res.active_steps} controlled steps, "
                    f"{wall:.1f} s wall)")
    rep = report_from_log(log_path)
    show_flight(display, "demo", res, wall, log_path, rep)
    return EXIT_OK if res.passed and rep.samples > 0 else EXIT_FLIGHT_FAILED


def fly_main(args: argparse.Namespace) -> int:
    """Ctrl-C (or SIGTERM) stops cleanly: streaming stops, the vehicle is told to land, the log
    is finished; that counts as success (exit 0) once the vehicle acknowledged the stop."""
    spec = spec_from_args(args, args.connect, profile=args.profile, arm_order=args.arm_order,
                          setup_timeout_s=args.setup_timeout, stale_s=args.stale_ms * 1e-3,
                          min_rate_hz=args.min_rate_hz, max_rtt_s=args.max_rtt_ms * 1e-3,
                          vehicle_sysid=args.vehicle_sysid, set_params=args.set_params,
                          arming_delay_s=args.arming_delay_s)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)

    display = Display.from_args(args)
    t0 = time.monotonic()
    with display.bars() as bars:
        res = fly(spec, status=FlightView(display, bars, f"fly {spec.mission}"),
                  stop_event=stop, session_clock=SessionClock.VEHICLE if args.vehicle_clock
                  else SessionClock.WALL)
    wall = time.monotonic() - t0
    if not res.vehicle_seen:  # nothing usable ever came from the vehicle: a link error
        if display.json:
            show_flight(display, "fly", res, wall, spec.log_path, None)
        print(f"ude-offboard: link error: {res.reason}", file=sys.stderr)
        return EXIT_LINK
    display.message(f"flight finished: {res.reason} ({res.active_steps} controlled steps, "
                    f"{wall:.1f} s wall)")
    rep = report_from_log(spec.log_path) if spec.log_path else None
    show_flight(display, "fly", res, wall, spec.log_path, rep)
    return EXIT_OK if res.passed else EXIT_FLIGHT_FAILED
