"""`sim-vehicle`: run the simulated Mambo (rigid body (1)-(4), PX4-like autopilot) on UDP.

The autopilot plays PX4 (`--stack mambo`, `px4`) or ArduCopter 4.6 (`--stack ardupilot`:
GUIDED_NOGPS, GUID_OPTIONS, ARMING_DELAY_SEC, docs/px4-compat.md §14), on any vehicle
(`--config`, e.g. ardupilot_sitl_quad, ArduCopter SITL's default quad).

    sim-vehicle --connect udpout:127.0.0.1:14540 --scenario configs/scenarios/case2_wind.toml
                [--lockstep] [--seed N] [--duration S] [--rate HZ] [--param NAME=VALUE ...]
                [--telemetry sim|px4|ardupilot] [--stack mambo|px4|ardupilot]
                [--px4-version X.Y[.Z]] [--config CONFIG]
                [--signing-key-file PATH] [--lock-peer]

Prints one status line (mode, armed, position, setpoint rate, counters) about once a second
and exits cleanly on SIGINT / SIGTERM or after --duration seconds of vehicle time.
Exit codes: 0 ok, 2 usage or configuration error (one line on stderr: a number that is not
finite or out of range included), 3 the UDP endpoint could not be opened.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from typing import NoReturn

from sim_vehicle.endpoint import SimVehicle
from sim_vehicle.flight_stack import STACK_NAMES
from sim_vehicle.vehicle import vehicle_from_config
from ude_offboard.config import KEY_FILE_ENV, key_file_from, read_signing_key, scenario_path
from ude_offboard.errors import ConfigError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        """A usage error is one line on stderr and exit 2 (argparse adds the usage)."""
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _finite(text: str, lo: float = -math.inf) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, found {text!r}") from None
    if not math.isfinite(x) or x < lo:
        bound = "" if lo == -math.inf else f" >= {lo:g}"
        raise argparse.ArgumentTypeError(f"expected a finite number{bound}, found {text!r}")
    return x


def _non_negative(text: str) -> float:
    return _finite(text, 0.0)


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, found {text!r}")
    return name.strip(), _finite(value)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sim-vehicle", description=__doc__.splitlines()[0])
    p.add_argument("--connect", default="udpout:127.0.0.1:14540",
                   help="mavutil-style udpout:HOST:PORT or udpin:HOST:PORT")
    p.add_argument("--scenario", default=None,
                   help="scenario TOML or a bundled scenario's name, e.g. px4_sih_lissajous "
                   "(default: on the ground)")
    p.add_argument("--config", default=None, metavar="CONFIG",
                   help="the vehicle: the [vehicle] table of a config (a path, or mambo, "
                        "px4_sih_quadx, ardupilot_sitl_quad); default the Mambo "
                        "(sim_vehicle/vehicle.py)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance one control period per setpoint (or per timeout)")
    p.add_argument("--lockstep-timeout", type=_non_negative, default=0.02, metavar="S",
                   help="wall-clock wait for a setpoint before advancing anyway (default 0.02)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=_finite, default=200.0, help="control rate, Hz (default 200)")
    p.add_argument("--duration", type=_non_negative, default=None, metavar="S",
                   help="stop after this much vehicle time")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="autopilot parameter override (repeatable), e.g. COM_OF_LOSS_T=0.5 "
                        "or, with --stack ardupilot, GUID_OPTIONS=8")
    p.add_argument("--telemetry", choices=("sim", "px4", "ardupilot"), default=None,
                   help="default stream rates: sim (200 Hz per tick), px4 (v1.16's offboard "
                        "link: 50/50/30 Hz until SET_MESSAGE_INTERVAL) or ardupilot (sim "
                        "without EXTENDED_SYS_STATE); default: the stack's")
    p.add_argument("--stack", choices=STACK_NAMES, default="mambo",
                   help="flight stack played: mambo (PX4 v1.13 rules, takes "
                        "SET_ACTUATOR_CONTROL_TARGET; default), px4 (v1.14+: ignores it, "
                        "telemetry at most 125 Hz, attitude-setpoint rates compete) or "
                        "ardupilot (ArduCopter 4.6.3: mode numbers, GUIDED_NOGPS, "
                        "GUID_OPTIONS thrust or climb rate, 2 s arming delay, GUID_TIMEOUT "
                        "hold, LAND; its parameter names)")
    p.add_argument("--px4-version", default=None, metavar="X.Y[.Z]",
                   help="with --stack px4: the version played and reported (default 1.16.0)")
    p.add_argument("--signing-key-file", default=None, metavar="PATH",
                   help="MAVLink 2 signing with the 32-byte key in PATH (64 hex digits; "
                        f"default ${KEY_FILE_ENV})")
    p.add_argument("--lock-peer", action="store_true",
                   help="hear and answer only the first peer that sends a valid frame")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        key_file = key_file_from(args.signing_key_file)
        key = read_signing_key(key_file) if key_file else None
        scenario = scenario_path(args.scenario) if args.scenario else None
        sim = SimVehicle(args.connect, scenario=scenario, lockstep=args.lockstep,
                         vehicle=vehicle_from_config(args.config) if args.config else None,
                         seed=args.seed, rate_hz=args.rate,
                         lockstep_timeout_s=args.lockstep_timeout, params=dict(args.param),
                         telemetry=args.telemetry, stack=args.stack,
                         px4_version=args.px4_version, signing_key=key,
                         lock_peer=args.lock_peer)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        print(f"sim-vehicle: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"sim-vehicle: cannot open {args.connect}: {e}", file=sys.stderr)
        return 3
    done = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        done.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    sim.start()
    print(f"sim-vehicle: {args.connect} ({'lockstep' if args.lockstep else 'realtime'}, "
          f"seed {args.seed}, scenario {args.scenario or 'default'}, {sim.stack.label}"
          f"{', signed' if key else ''}{', locked to one peer' if args.lock_peer else ''})",
          flush=True)
    next_print = time.monotonic() + 1.0
    try:
        while not done.is_set():
            done.wait(0.05)
            if not sim.running:
                break
            if args.duration is not None and sim.snapshot().t_s >= args.duration:
                break
            if not args.quiet and time.monotonic() >= next_print:
                next_print += 1.0
                print(sim.status_line(), flush=True)
    finally:
        sim.stop()
        for s, h in old.items():
            signal.signal(s, h)
    if sim.error is not None:
        print(f"sim-vehicle: stopped on an internal error: {sim.error!r}", file=sys.stderr)
        return 1
    print(sim.status_line(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
