"""The `ude-offboard` argument parser. Defaults come from where they are declared
(flight/spec.py, flight/simulated.py, config.py), never a second copy here."""

from __future__ import annotations

import argparse

from ude_offboard import __version__
from ude_offboard.analysis.experiments import CASES
from ude_offboard.cli.analysis_commands import ANALYZE_MARGIN_DEG
from ude_offboard.config import DEFAULT_PRESET, DEFAULT_SCENARIO, KEY_FILE_ENV
from ude_offboard.control.analysis import OUTPUTS as ANALYSIS_OUTPUTS
from ude_offboard.control.params import CONTROLLERS
from ude_offboard.control.tuning import GAIN_MARGIN_MIN_DB, PHASE_MARGIN_DEG
from ude_offboard.flight.simulated import DEMO_OUTPUT
from ude_offboard.flight.spec import MISSIONS, ORIGINS, flight_default
from ude_offboard.link.profiles import ARM_ORDERS, OUTPUTS, PROFILES


def _north_east(text: str) -> tuple[float, float]:
    try:
        n, e = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,E in metres, found {text!r}") from None
    return n, e


def _flight_args(sp: argparse.ArgumentParser, default_output: str) -> None:
    sp.add_argument("--config", default=None,
                    help="vehicle + gains TOML, or a bundled config's name (default: mambo)")
    sp.add_argument("--preset", default=DEFAULT_PRESET,
                    help=f"gain preset in the config (default {DEFAULT_PRESET})")
    sp.add_argument("--controller", choices=CONTROLLERS, default=None,
                    help="position and attitude laws (default: the preset's)")
    sp.add_argument("--output", choices=OUTPUTS, default=str(default_output),
                    help="SET_ATTITUDE_TARGET (outer loop here; every PX4, ArduPilot) or "
                    "SET_ACTUATOR_CONTROL_TARGET (PX4 <= 1.13, sim-vehicle); default "
                    f"{default_output}")
    sp.add_argument("--mission", choices=MISSIONS, default=str(flight_default("mission")),
                    help=f"what to fly (default {flight_default('mission')})")
    sp.add_argument("--trajectory", default=None, metavar="FILE.csv",
                    help="CSV (t, x, y, z, yaw) for --mission trajectory")
    duration = flight_default("duration_s")
    sp.add_argument("--duration", type=float, default=duration, metavar="S",
                    help=f"mission seconds after take-off and settle (default {duration:g}; "
                    "the Lissajous' start ramp counts in it)")
    sp.add_argument("--log", default=None, help="MCAP log path")
    sp.add_argument("--origin", choices=ORIGINS, default=str(flight_default("origin")),
                    help="the mission's (0, 0, 0): where the vehicle is when the flight starts "
                    "(takeoff; altitude above it) or the flight stack's local origin "
                    f"(default {flight_default('origin')})")
    sp.add_argument("--altitude", type=float, default=None, metavar="M",
                    help="hover / Lissajous altitude above the origin (default 1)")
    sp.add_argument("--center", type=_north_east, default=None, metavar="N,E",
                    help="hover / Lissajous centre from the origin, metres (default 0,0)")
    sp.add_argument("--signing-key-file", default=None, metavar="PATH",
                    help="MAVLink 2 signing with the 32-byte key in PATH (64 hex digits; "
                    f"default: ${KEY_FILE_ENV} if set)")
    max_err = flight_default("max_error_m")
    sp.add_argument("--max-error-m", type=float, default=max_err, metavar="M",
                    help=f"a position error beyond M fails the flight (default {max_err:g})")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ude-offboard",
        description="UDE quaternion trajectory tracking from a MAVLink companion computer.",
    )
    p.add_argument("--version", action="version", version=f"ude-offboard {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="fly the bundled simulated vehicle over loopback UDP")
    _flight_args(d, DEMO_OUTPUT)
    d.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"scenario TOML or bundled name (default: {DEFAULT_SCENARIO})")
    d.add_argument("--seed", type=int, default=0, help="random seed of the simulation")
    d.add_argument("--realtime", action="store_true", help="realtime clock instead of lockstep")

    f = sub.add_parser("fly", help="fly a PX4/ArduPilot-like vehicle over MAVLink")
    _flight_args(f, flight_default("output"))
    timeout = flight_default("setup_timeout_s")
    f.add_argument("--setup-timeout", type=float, default=timeout, metavar="S",
                   help=f"give up when the vehicle is not flying offboard after S s "
                   f"(default {timeout:g})")
    f.add_argument("--arm-order", choices=ARM_ORDERS, default=None,
                   help="default: the profile's (mode, then arm)")
    f.add_argument("--connect", required=True, help="mavutil URL, e.g. udpin:0.0.0.0:14540")
    f.add_argument("--profile", choices=sorted(PROFILES), default=flight_default("profile"),
                   help=f"flight stack (default {flight_default('profile')})")
    # The supervised link's bounds and the vehicle's identity: (option, FlightSpec field,
    # type, shown scale, metavar, what exceeding it does).
    for opt, field, kind, scale, meta, what in (
            ("--vehicle-sysid", "vehicle_sysid", int, 1, "ID",
             "the vehicle's MAVLink system id; 0: the first autopilot heard"),
            ("--stale-ms", "stale_s", float, 1e3, "MS",
             "fail-stop when the vehicle's time stops advancing for MS"),
            ("--min-rate-hz", "min_rate_hz", float, 1, "HZ",
             "fail-stop when new telemetry ticks over the last second fall below HZ"),
            ("--max-rtt-ms", "max_rtt_s", float, 1e3, "MS",
             "fail-stop when the TIMESYNC round trip exceeds MS")):
        default = kind(flight_default(field) * scale)
        f.add_argument(opt, type=kind, default=default, metavar=meta,
                       help=f"{what} (default {default:g})")

    r = sub.add_parser("replay", help="rerun the controller on a log, or resend it to a GCS")
    r.add_argument("log", help="MCAP flight log")
    g = r.add_mutually_exclusive_group(required=True)
    g.add_argument("--rerun", action="store_true",
                   help="feed the logged telemetry to a fresh controller, compare commands")
    g.add_argument("--to", metavar="URL", help="resend the vehicle's frames to udpout:HOST:PORT")
    r.add_argument("--speed", type=float, default=1.0, help="resend pace (default 1.0)")

    rp = sub.add_parser("report", help="Table II metrics of a flight log")
    rp.add_argument("log", help="MCAP flight log")
    rp.add_argument("--json", action="store_true", help="print the report as JSON")
    rp.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                    help="vehicle-time window (s; default: the mission after take-off)")
    rp.add_argument("--plots", metavar="DIR", default=None, help="write figures to DIR")

    ex = sub.add_parser("export", help="write a log's MAVLink frames as a .tlog (MAVProxy, QGC)")
    ex.add_argument("log", help="MCAP flight log")
    ex.add_argument("--tlog", required=True, metavar="OUT", help="the .tlog to write")
    ex.add_argument("--rx-only", action="store_true", help="only the vehicle's frames")
    im = sub.add_parser("import", help="turn a .tlog into an MCAP log (raw and decoded topics)")
    im.add_argument("tlog", help="the .tlog to read")
    im.add_argument("--mcap", required=True, metavar="OUT", help="the MCAP log to write")

    a = sub.add_parser("analyze", help="linearized closed-loop poles and phase margins")
    a.add_argument("config", nargs="?", default=None,
                   help="vehicle + gains TOML or a bundled name (default: mambo)")
    a.add_argument("--preset", default=DEFAULT_PRESET, help="gain preset")
    a.add_argument("--output", choices=ANALYSIS_OUTPUTS, default="actuator",
                   help="the loop to analyze: actuator (the whole cascade on the companion; "
                   "default) or attitude (position law, (13), (14) around the flight stack's "
                   "attitude loop, from the config's [flight_stack])")
    a.add_argument("--margin-deg", type=float, default=None, metavar="DEG",
                   help=f"phase margin asked (default {ANALYZE_MARGIN_DEG['actuator']:g} for "
                   f"actuator, {ANALYZE_MARGIN_DEG['attitude']:g} for attitude)")
    a.add_argument("--gain-margin-db", type=float, default=None, metavar="DB",
                   help=f"gain margin asked, both ways (default {GAIN_MARGIN_MIN_DB:g} for "
                   "attitude; actuator checks it only when given)")

    t = sub.add_parser("tune", help="design gains for a vehicle and flight stack, print the "
                       "design table, optionally write it as a preset")
    t.add_argument("config", help="vehicle + gains TOML or a bundled name")
    t.add_argument("--output", choices=ANALYSIS_OUTPUTS, required=True,
                   help="the loop to design for: attitude (SET_ATTITUDE_TARGET: the position "
                   "law and (14) around [flight_stack]) or actuator (the whole cascade)")
    t.add_argument("--margin-deg", type=float, default=PHASE_MARGIN_DEG, metavar="DEG",
                   help=f"phase margin asked of every loop (default {PHASE_MARGIN_DEG:g}); "
                   f"the gain margin is {GAIN_MARGIN_MIN_DB:g} dB")
    t.add_argument("--preset", default=None, metavar="BASE",
                   help=f"preset whose limits (tilt, thrust, init) and toss thresholds the "
                   f"design keeps (default {DEFAULT_PRESET}, or the config's first preset "
                   "when it has none of that name)")
    t.add_argument("--write", default=None, metavar="PRESET",
                   help="add or replace [presets.PRESET] in CONFIG (its comments and other "
                   "presets kept), only when the design meets the margins")

    e = sub.add_parser("experiment", help="the paper's Cases I-III against the simulated vehicle")
    e.add_argument("case", choices=CASES, help="which of the paper's experiments")
    e.add_argument("--noise", action="store_true",
                   help="IMU and position noise (seeded) and a one-sample sensor delay")
    e.add_argument("--seed", type=int, default=0, help="random seed of the simulation")
    e.add_argument("--output", choices=OUTPUTS, default=str(DEMO_OUTPUT),
                   help=f"what the companion sends (default {DEMO_OUTPUT})")
    e.add_argument("--out", default="experiments_out", metavar="DIR",
                   help="logs, tables and figures (default: ./experiments_out)")
    e.add_argument("--json", action="store_true", help="print the results as JSON")
    e.add_argument("--plots", action="store_true", help="write the figures (needs matplotlib)")
    return p
