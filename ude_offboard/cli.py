"""`ude-offboard` command line: demo, fly, replay, report, analyze, experiment.

Exit codes (DESIGN.md §7): 0 ok, 1 flight or check failed, 2 usage or config error,
3 link error.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from ude_offboard import __version__
from ude_offboard.errors import ConfigError, LinkError, LogError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_LINK = 0, 1, 2, 3


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ude-offboard",
        description="UDE quaternion trajectory tracking from a MAVLink companion computer.",
    )
    p.add_argument("--version", action="version", version=f"ude-offboard {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    def flight_args(sp: argparse.ArgumentParser, default_duration: float,
                    default_output: str) -> None:
        sp.add_argument("--config", default=None,
                        help="vehicle + gains TOML (default: the bundled mambo.toml)")
        sp.add_argument("--preset", default="default", help="gain preset in the config")
        sp.add_argument("--controller", choices=("ude", "hybrid"), default=None)
        sp.add_argument("--output", choices=("attitude", "actuator"), default=default_output,
                        help="SET_ATTITUDE_TARGET (outer loop here; every PX4, ArduPilot) or "
                        "SET_ACTUATOR_CONTROL_TARGET (PX4 <= 1.13, sim-vehicle); default "
                        + default_output)
        sp.add_argument("--mission", default="lissajous",
                        help="hover | lissajous | toss | trajectory")
        sp.add_argument("--trajectory", default=None, metavar="FILE.csv",
                        help="CSV (t, x, y, z, yaw) for --mission trajectory")
        sp.add_argument("--duration", type=float, default=default_duration,
                        help="mission seconds, from the end of take-off and settle (6 s; the "
                        "Lissajous' 4 s start ramp counts in it)")
        sp.add_argument("--log", default=None, help="MCAP log path")

    d = sub.add_parser("demo", help="fly the bundled simulated vehicle over loopback UDP")
    flight_args(d, 60.0, "actuator")
    d.add_argument("--scenario", default=None, help="scenario TOML (default: case2_wind)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--realtime", action="store_true", help="realtime clock instead of lockstep")

    f = sub.add_parser("fly", help="fly a PX4/ArduPilot-like vehicle over MAVLink")
    flight_args(f, 60.0, "attitude")
    f.add_argument("--setup-timeout", type=float, default=30.0, metavar="S",
                   help="give up when the vehicle is not flying offboard after S s (default 30)")
    f.add_argument("--arm-order", choices=("mode_then_arm", "arm_then_mode"), default=None,
                   help="default: the profile's (mode, then arm)")
    f.add_argument("--connect", required=True, help="mavutil URL, e.g. udpin:0.0.0.0:14540")
    f.add_argument("--profile", choices=("px4", "ardupilot"), default="px4")

    r = sub.add_parser("replay", help="rerun the controller on a log, or resend it to a GCS")
    r.add_argument("log")
    g = r.add_mutually_exclusive_group(required=True)
    g.add_argument("--rerun", action="store_true")
    g.add_argument("--to", metavar="URL", help="udpout:HOST:PORT")
    r.add_argument("--speed", type=float, default=1.0)

    rp = sub.add_parser("report", help="Table II metrics of a flight log")
    rp.add_argument("log")
    rp.add_argument("--json", action="store_true")
    rp.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"))
    rp.add_argument("--plots", metavar="DIR", default=None)

    ex = sub.add_parser("export", help="write a log's MAVLink frames as a .tlog (MAVProxy, QGC)")
    ex.add_argument("log")
    ex.add_argument("--tlog", required=True, metavar="OUT")
    ex.add_argument("--rx-only", action="store_true", help="only the vehicle's frames")
    im = sub.add_parser("import", help="turn a .tlog into an MCAP log (raw and decoded topics)")
    im.add_argument("tlog")
    im.add_argument("--mcap", required=True, metavar="OUT")

    a = sub.add_parser("analyze", help="linearized closed-loop poles and phase margins")
    a.add_argument("config", nargs="?", default=None)
    a.add_argument("--preset", default="default")

    e = sub.add_parser("experiment", help="the paper's Cases I-III against the simulated vehicle")
    e.add_argument("case", choices=("case1", "case2", "case3"))
    e.add_argument("--noise", action="store_true",
                   help="IMU and position noise (seeded) and a one-sample sensor delay")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--output", choices=("attitude", "actuator"), default="actuator")
    e.add_argument("--out", default="experiments_out", metavar="DIR",
                   help="logs, tables and figures (default: ./experiments_out)")
    e.add_argument("--json", action="store_true", help="print the results as JSON")
    e.add_argument("--plots", action="store_true", help="write the figures (needs matplotlib)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "analyze":
            from ude_offboard.config import load_params
            from ude_offboard.control.analysis import analyze, format_analysis
            from ude_offboard.paths import default_config_path

            params = load_params(args.config or default_config_path(), preset=args.preset)
            result = analyze(params)
            print(format_analysis(result))
            # A gain set that is unstable or short of 40 deg phase margin fails the check.
            return EXIT_OK if result.meets(40.0) else EXIT_FAILED
        if args.command in ("export", "import"):
            from ude_offboard.log import export_tlog, import_tlog

            if args.command == "export":
                n = export_tlog(args.log, args.tlog,
                                directions=("rx",) if args.rx_only else ("rx", "tx"))
                print(f"wrote {n} frames to {args.tlog}")
            else:
                n = import_tlog(args.tlog, args.mcap)
                print(f"wrote {n} frames to {args.mcap}")
            return EXIT_OK
        if args.command == "report" and args.window is not None:
            t0, t1 = args.window
            if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
                raise ConfigError("--window", "finite T0 < T1 (seconds)", args.window)
        if args.command == "report":
            from ude_offboard.report_cli import report_main

            return report_main(args)
        if args.command == "replay":
            from ude_offboard.replay import replay_main

            return replay_main(args)
        if args.command == "experiment":
            from ude_offboard.experiments import experiment_main

            return experiment_main(args)
        from ude_offboard.runner import demo_main, fly_main

        return demo_main(args) if args.command == "demo" else fly_main(args)
    except ConfigError as e:
        print(f"ude-offboard: config error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except LinkError as e:
        print(f"ude-offboard: link error: {e}", file=sys.stderr)
        return EXIT_LINK
    except LogError as e:
        print(f"ude-offboard: log error: {e}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_FAILED


if __name__ == "__main__":
    raise SystemExit(main())
