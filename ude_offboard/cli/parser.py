"""The `ude-offboard` argument parser. Defaults come from where they are declared
(flight/spec.py, flight/simulated.py, config.py), never a second copy here.

A command's arguments are added when that command is parsed or its help printed (`Command`),
each builder importing the modules that declare its defaults: those of `analyze`, `tune`,
`identify` and `experiment` pull in scipy, so `ude-offboard --help` and `report` must not
build them (docs/design.md §7.2)."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

from ude_offboard import __version__


class Command(argparse.ArgumentParser):
    """A command's parser that adds its arguments on first use: before it parses (its own
    `--help` included) or formats its help or usage."""

    def __init__(self, *args: Any, add_arguments: Callable[[Command], None] | None = None,
                 **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._pending: list[Callable[[Command], None]] = \
            [add_arguments] if add_arguments else []

    def defer(self, add_arguments: Callable[[Command], None]) -> None:
        self._pending.append(add_arguments)

    def complete(self) -> Command:
        while self._pending:
            self._pending.pop(0)(self)
        return self

    def parse_known_args(self, args: Sequence[str] | None = None,
                         namespace: argparse.Namespace | None = None
                         ) -> tuple[argparse.Namespace, list[str]]:
        self.complete()
        return super().parse_known_args(args, namespace)

    def format_usage(self) -> str:
        self.complete()
        return super().format_usage()

    def format_help(self) -> str:
        self.complete()
        return super().format_help()


def _north_east(text: str) -> tuple[float, float]:
    try:
        n, e = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,E in metres, found {text!r}") from None
    return n, e


def _flight_args(sp: argparse.ArgumentParser, default_output: str) -> None:
    from ude_offboard.config import DEFAULT_PRESET, KEY_FILE_ENV
    from ude_offboard.control.params import CONTROLLERS
    from ude_offboard.flight.spec import MISSIONS, ORIGINS, flight_default
    from ude_offboard.link.profiles import OUTPUTS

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


# The output options (cli/display.py, docs/design.md §7.1): --quiet on every command; --json
# where the result has figures; --verbose where a flight's event stream can be shown.
JSON_COMMANDS = ("demo", "fly", "identify", "report", "analyze", "experiment")
VERBOSE_COMMANDS = ("demo", "fly", "identify", "experiment")


def _output_args(name: str, sp: argparse.ArgumentParser) -> None:
    if name in JSON_COMMANDS:
        sp.add_argument("--json", action="store_true",
                        help="print the result as one JSON object on stdout (with the "
                        "package's version); other messages go to stderr")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true",
                   help="print only the result (table or JSON) and errors: no messages, "
                   "no progress")
    if name in VERBOSE_COMMANDS:
        g.add_argument("-v", "--verbose", action="store_true",
                       help="also print the flight's events and status lines (mission "
                       "time, vehicle time beside it)")


def _link_args(sp: argparse.ArgumentParser) -> None:
    """The options of a flight over a real link (`fly`, `identify`)."""
    from ude_offboard.flight.spec import flight_default
    from ude_offboard.link.profiles import ARM_ORDERS, PROFILES

    timeout = flight_default("setup_timeout_s")
    sp.add_argument("--setup-timeout", type=float, default=timeout, metavar="S",
                    help=f"give up when the vehicle is not flying offboard after S s "
                    f"(default {timeout:g})")
    sp.add_argument("--arm-order", choices=ARM_ORDERS, default=None,
                    help="default: the profile's (mode, then arm)")
    sp.add_argument("--connect", required=True, help="mavutil URL, e.g. udpin:0.0.0.0:14540")
    sp.add_argument("--profile", choices=sorted(PROFILES), default=flight_default("profile"),
                    help=f"flight stack (default {flight_default('profile')})")
    sp.add_argument("--set-params", action="store_true",
                    help="set the vehicle parameters that would change what the setpoint means "
                    "(ArduPilot: GUID_OPTIONS bit 3, ATC_ANGLE_BOOST 0) instead of refusing")
    sp.add_argument("--vehicle-clock", action="store_true",
                    help="clock the session by the vehicle's time, for a lockstep simulation "
                    "(sim-vehicle --lockstep): its timeouts then count simulated seconds and "
                    "the log's times are simulated time (docs/design.md §10)")
    sp.add_argument("--arming-delay-s", type=float, default=None, metavar="S",
                    help="motors idle for S s after arming; the mission starts after it "
                    "(default: the profile's, 2 for ArduPilot, 0 for PX4)")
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
        sp.add_argument(opt, type=kind, default=default, metavar=meta,
                        help=f"{what} (default {default:g})")


def _demo(d: Command) -> None:
    from ude_offboard.config import DEFAULT_SCENARIO
    from ude_offboard.flight.simulated import DEMO_OUTPUT

    _flight_args(d, DEMO_OUTPUT)
    d.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"scenario TOML or bundled name (default: {DEFAULT_SCENARIO})")
    d.add_argument("--seed", type=int, default=0, help="random seed of the simulation (default 0)")
    d.add_argument("--realtime", action="store_true", help="realtime clock instead of lockstep")


def _fly(f: Command) -> None:
    from ude_offboard.flight.spec import flight_default

    _flight_args(f, flight_default("output"))
    _link_args(f)


def _identify(i: Command) -> None:
    from ude_offboard.config import DEFAULT_PRESET, KEY_FILE_ENV
    from ude_offboard.flight.identify import DEFAULT_ALTITUDE_M as IDENTIFY_ALTITUDE_M
    from ude_offboard.flight.identify import MAX_OFFSET_M as IDENTIFY_MAX_OFFSET_M
    from ude_offboard.flight.spec import flight_default

    i.add_argument("--config", required=True,
                   help="vehicle + gains TOML (or a bundled config's name) to fly and, with "
                   "--write, to update")
    i.add_argument("--preset", default=DEFAULT_PRESET,
                   help=f"gain preset the hover is flown with (default {DEFAULT_PRESET})")
    i.add_argument("--log", default="identify.mcap",
                   help="MCAP log of the flight (default identify.mcap)")
    i.add_argument("--altitude", type=float, default=IDENTIFY_ALTITUDE_M, metavar="M",
                   help="hover altitude above the take-off point "
                   f"(default {IDENTIFY_ALTITUDE_M:g})")
    i.add_argument("--amplitude-deg", type=float, default=flight_default("identify_amplitude_deg"),
                   metavar="DEG", help="roll and pitch doublets of +-DEG, yaw twice that "
                   f"(default {flight_default('identify_amplitude_deg'):g}, at most 15)")
    i.add_argument("--max-offset-m", type=float, default=IDENTIFY_MAX_OFFSET_M, metavar="M",
                   help="stop and land when the vehicle leaves a box of +-M about the hover "
                   f"point (default {IDENTIFY_MAX_OFFSET_M:g})")
    i.add_argument("--write", action="store_true",
                   help="write the fitted model into CONFIG's [flight_stack] (comments kept), "
                   "only when the flight passed and every axis was fitted")
    i.add_argument("--signing-key-file", default=None, metavar="PATH",
                   help="MAVLink 2 signing with the 32-byte key in PATH (64 hex digits; "
                   f"default: ${KEY_FILE_ENV} if set)")
    _link_args(i)


def _replay(r: Command) -> None:
    r.add_argument("log", help="MCAP flight log")
    g = r.add_mutually_exclusive_group(required=True)
    g.add_argument("--rerun", action="store_true",
                   help="feed the logged telemetry to a fresh controller, compare commands")
    g.add_argument("--to", metavar="URL", help="resend the vehicle's frames to udpout:HOST:PORT")
    r.add_argument("--speed", type=float, default=1.0, help="resend pace (default 1.0)")


def _report(rp: Command) -> None:
    from ude_offboard.log.topics import ESTIMATES

    rp.add_argument("log", help="MCAP flight log")
    rp.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                    help="mission-time window (s since the vehicle became armed in offboard; "
                    "default: the mission after take-off)")
    rp.add_argument("--plots", metavar="DIR", default=None, help="write figures to DIR")
    rp.add_argument("--estimate", choices=ESTIMATES, default=ESTIMATES[0],
                    help="whose position and attitude estimate to score: the telemetry the "
                    "companion received (default) or PX4's onboard log, added by `import "
                    "FLIGHT.ulg --into LOG`")


def _export(ex: Command) -> None:
    ex.add_argument("log", help="MCAP flight log")
    ex.add_argument("--tlog", required=True, metavar="OUT", help="the .tlog to write")
    ex.add_argument("--rx-only", action="store_true", help="only the vehicle's frames")


def _import(im: Command) -> None:
    from ude_offboard.log.topics import ULOG_TOPICS

    im.add_argument("source", metavar="FILE",
                    help="a .tlog to convert, or a PX4 ULog (.ulg) to add to --into")
    im.add_argument("--mcap", default=None, metavar="OUT",
                    help="the MCAP log to write (required for a .tlog; for a .ulg: write the "
                    "merged log here and leave --into unchanged)")
    im.add_argument("--into", default=None, metavar="LOG.mcap",
                    help="for a .ulg: the companion's flight log to add PX4's topics to, "
                    "aligned by the vehicle's boot clock (rewritten in place unless --mcap)")
    im.add_argument("--topics", default=",".join(ULOG_TOPICS), metavar="T1,T2,...",
                    help="for a .ulg: the uORB topics to add, or 'all' (default "
                    f"{','.join(ULOG_TOPICS)})")


def _analyze(a: Command) -> None:
    from ude_offboard.cli.analysis_commands import (
        ACTUATOR_COLUMNS,
        ANALYZE_MARGIN_DEG,
        ATTITUDE_COLUMNS,
    )
    from ude_offboard.config import DEFAULT_PRESET
    from ude_offboard.control.analysis import OUTPUTS as ANALYSIS_OUTPUTS
    from ude_offboard.control.tuning import GAIN_MARGIN_MIN_DB

    a.epilog = ACTUATOR_COLUMNS + "\n\n" + ATTITUDE_COLUMNS
    a.formatter_class = argparse.RawDescriptionHelpFormatter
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


def _tune(t: Command) -> None:
    from ude_offboard.config import DEFAULT_PRESET
    from ude_offboard.control.analysis import OUTPUTS as ANALYSIS_OUTPUTS
    from ude_offboard.control.tuning import GAIN_MARGIN_MIN_DB, PHASE_MARGIN_DEG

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


def _experiment(e: Command) -> None:
    from ude_offboard.analysis.experiments import CASES
    from ude_offboard.flight.simulated import DEMO_OUTPUT
    from ude_offboard.link.profiles import OUTPUTS

    e.add_argument("case", choices=CASES, help="which of the paper's experiments")
    e.add_argument("--noise", action="store_true",
                   help="IMU and position noise (seeded) and a one-sample sensor delay")
    e.add_argument("--seed", type=int, default=0, help="random seed of the simulation (default 0)")
    e.add_argument("--output", choices=OUTPUTS, default=str(DEMO_OUTPUT),
                   help=f"what the companion sends (default {DEMO_OUTPUT})")
    e.add_argument("--out", default="experiments_out", metavar="DIR",
                   help="logs, tables and figures (default: ./experiments_out)")
    e.add_argument("--plots", action="store_true", help="write the figures (needs matplotlib)")


# (name, the one-line help of `ude-offboard --help`, the builder of its arguments)
COMMANDS: tuple[tuple[str, str, Callable[[Command], None]], ...] = (
    ("demo", "fly the bundled simulated vehicle over loopback UDP", _demo),
    ("fly", "fly a PX4/ArduPilot-like vehicle over MAVLink", _fly),
    ("identify", "identification flight: fit the flight stack's attitude loop (wn, zeta, "
     "delay per axis), telemetry rate, round trip, hover thrust", _identify),
    ("replay", "rerun the controller on a log, or resend it to a GCS", _replay),
    ("report", "Table II metrics of a flight log", _report),
    ("export", "write a log's MAVLink frames as a .tlog (MAVProxy, QGC)", _export),
    ("import", "turn a .tlog into an MCAP log (raw and decoded topics), or add a PX4 onboard "
     "log (.ulg) to a flight's MCAP log", _import),
    ("analyze", "linearized closed-loop poles and phase margins", _analyze),
    ("tune", "design gains for a vehicle and flight stack, print the design table, "
     "optionally write it as a preset", _tune),
    ("experiment", "the paper's Cases I-III against the simulated vehicle", _experiment),
)


def build_parser(complete: bool = False) -> argparse.ArgumentParser:
    """The parser; each command's arguments are added on first use, or at once with
    `complete` (for tests and documentation tools that read every command's actions)."""
    from ude_offboard.cli.campaign_commands import add_campaign_parser

    p = argparse.ArgumentParser(
        prog="ude-offboard",
        description="UDE quaternion trajectory tracking from a MAVLink companion computer.",
    )
    p.add_argument("--version", action="version", version=f"ude-offboard {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Command)
    for name, text, add_arguments in COMMANDS:
        sub.add_parser(name, help=text, add_arguments=add_arguments)
    add_campaign_parser(sub)
    for name, sp in sub.choices.items():
        sp.defer(partial(_output_args, name))
        if complete:
            sp.complete()
    return p
