"""`sim-vehicle`: run the simulated Mambo (rigid body (1)-(4), PX4-like autopilot) on UDP.

    sim-vehicle --connect udpout:127.0.0.1:14540 --scenario configs/scenarios/case2_wind.toml
                [--lockstep] [--seed N] [--duration S] [--rate HZ] [--param NAME=VALUE ...]
                [--telemetry sim|px4]

Prints one status line (mode, armed, position, setpoint rate, counters) about once a second
and exits cleanly on SIGINT / SIGTERM or after --duration seconds of vehicle time.
Exit codes: 0 ok, 2 usage or configuration error, 3 the UDP endpoint could not be opened.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from ude_offboard.errors import ConfigError


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, found {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number after '=', found {value!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim-vehicle", description=__doc__.splitlines()[0])
    p.add_argument("--connect", default="udpout:127.0.0.1:14540",
                   help="mavutil-style udpout:HOST:PORT or udpin:HOST:PORT")
    p.add_argument("--scenario", default=None, help="scenario TOML (default: on the ground)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance one control period per setpoint (or per timeout)")
    p.add_argument("--lockstep-timeout", type=float, default=0.02, metavar="S",
                   help="wall-clock wait for a setpoint before advancing anyway (default 0.02)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=200.0, help="control rate, Hz (default 200)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this much vehicle time")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="autopilot parameter override (repeatable), e.g. COM_OF_LOSS_T=0.5")
    p.add_argument("--telemetry", choices=("sim", "px4"), default="sim",
                   help="default stream rates: sim (200 Hz per tick) or px4 (v1.16's offboard "
                        "link: 50/50/30 Hz until SET_MESSAGE_INTERVAL)")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from sim_vehicle.endpoint import SimVehicle

    try:
        sim = SimVehicle(args.connect, scenario=args.scenario, lockstep=args.lockstep,
                         seed=args.seed, rate_hz=args.rate,
                         lockstep_timeout_s=args.lockstep_timeout, params=dict(args.param),
                         telemetry=args.telemetry)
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
          f"seed {args.seed}, scenario {args.scenario or 'default'})", flush=True)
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
