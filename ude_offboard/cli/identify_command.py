"""`ude-offboard identify`: the identification flight (flight/identify.py) over a real link,
its table, and with `--write` the fitted model into the config's `[flight_stack]`."""

from __future__ import annotations

import argparse
import signal
import threading
import time
from pathlib import Path
from typing import Any

from ude_offboard.cli.config_write import write_table_values
from ude_offboard.cli.display import Display, FlightView
from ude_offboard.cli.exit_codes import EXIT_FLIGHT_FAILED, EXIT_LINK, EXIT_OK
from ude_offboard.config import key_file_from, resolve_params
from ude_offboard.control.params import ControllerParams
from ude_offboard.errors import ConfigError
from ude_offboard.flight.identify import format_identification, identify
from ude_offboard.flight.runner import FlightResult, SessionClock, fly
from ude_offboard.flight.spec import FlightSpec


def identify_main(args: argparse.Namespace) -> int:
    spec = FlightSpec(
        connect=args.connect, config_path=args.config, preset=args.preset, log_path=args.log,
        altitude_m=args.altitude, identify_amplitude_deg=args.amplitude_deg,
        signing_key_file=key_file_from(args.signing_key_file), profile=args.profile,
        arm_order=args.arm_order, setup_timeout_s=args.setup_timeout,
        stale_s=args.stale_ms * 1e-3, min_rate_hz=args.min_rate_hz,
        max_rtt_s=args.max_rtt_ms * 1e-3, vehicle_sysid=args.vehicle_sysid,
        set_params=args.set_params, arming_delay_s=args.arming_delay_s)
    if args.write and not _writable(args.config):
        raise ConfigError("--write", "a config file of yours (a bundled config is not written)",
                          args.config)
    params = resolve_params(spec.config_path, spec.preset, None)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    clock = SessionClock.VEHICLE if args.vehicle_clock else SessionClock.WALL
    display = Display.from_args(args)
    display.message(f"identify: hover at {spec.altitude_m:g} m, doublets of "
                    f"+-{spec.identify_amplitude_deg:g} deg roll/pitch, logging to {spec.log_path}")
    t0 = time.monotonic()
    with display.bars() as bars:
        view = FlightView(display, bars, "identify")

        def fly_fn(s: FlightSpec, p: ControllerParams) -> FlightResult:
            return fly(s, p, status=view, stop_event=stop, session_clock=clock)
        res = identify(spec, params, fly_fn, max_offset_m=args.max_offset_m)
    wall = time.monotonic() - t0
    if not res.flight.vehicle_seen:
        display.message(f"link error: {res.flight.reason}")
        return EXIT_LINK
    display.message(f"flight finished: {res.flight.reason} ({wall:.1f} s wall); "
                    f"verdict {res.flight.verdict.word if res.flight.verdict else '-'}")
    values = res.flight_stack_values(params.flight_stack)
    if display.json:
        display.result_json("identify", {**res.as_dict(), "flight_stack": values,
                                         "log": spec.log_path, "written": args.write and
                                         res.complete})
    else:
        display.result(format_identification(res))
    if not res.complete:
        return EXIT_FLIGHT_FAILED
    if args.write:
        write_table_values(args.config, "flight_stack", values,
                           comment="Identified by `ude-offboard identify` (docs/design.md §13).")
        display.message(f"wrote [flight_stack] {', '.join(values)} into {args.config}")
    return EXIT_OK


def _writable(config: str) -> bool:
    """A file the user named (a bundled config's name is not written)."""
    return Path(config).is_file()
