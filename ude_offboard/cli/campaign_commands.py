"""`ude-offboard campaign SPEC.toml`: thousands of simulated flights, their statistics, and one
case flown alone (`--replay-case K`). The work is ude_offboard/campaign; this is its display."""

from __future__ import annotations

import argparse
from pathlib import Path

from ude_offboard.cli.exit_codes import EXIT_FAILED, EXIT_OK


def campaign_main(args: argparse.Namespace) -> int:
    # Imported here: the parser imports this module for add_campaign_parser, and the campaign
    # code (numpy batches, ray) is for this command only (cli/parser.py).
    from ude_offboard.campaign.replay import replay_case
    from ude_offboard.campaign.results import (
        format_summary,
        summary,
        write_figures,
        write_results,
    )
    from ude_offboard.campaign.run import run_campaign
    from ude_offboard.campaign.spec import load_campaign
    from ude_offboard.cli.display import Display

    spec = load_campaign(args.spec)
    out = Path(args.out) if args.out else Path("campaign_out") / spec.name
    display = Display.from_args(args)
    if args.replay_case is not None:
        for r in replay_case(spec, args.replay_case, out):
            figures = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}"
                                for k, v in sorted(r.results.items()))
            display.result(f"case {r.case} {r.controller}/{r.preset}: {figures}")
            display.message(f"log: {r.log_path}")
        return EXIT_OK
    with display.bars() as bars:
        task = bars.add(f"campaign {spec.name}")

        def progress(done: int, total: int) -> None:  # the library's callback -> the bar
            bars.update(task, completed=done, total=total, done=f"{done}/{total} flights")

        res = run_campaign(spec, backend=args.backend, workers=args.workers,
                           address=args.address, progress=progress)
        bars.finish(task)
    paths = write_results(res, out)
    figures: list[Path] = []
    if not args.no_figures:
        try:
            figures = write_figures(res, out / "figures")
        except ImportError:
            display.message("figures skipped: matplotlib is not installed (the plot extra)")
    s = summary(res)
    display.result(format_summary(s))
    display.message(f"results: {', '.join(str(p) for p in paths)}"
                    + (f"; {len(figures)} figures in {out / 'figures'}" if figures else ""))
    return EXIT_OK if all(g["success_rate"] == 1.0 for g in s["groups"]) or args.allow_failures \
        else EXIT_FAILED


def add_campaign_parser(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("campaign", help="thousands of simulated flights of one campaign file: "
                       "success rate, percentiles, worst cases, figures")
    c.add_argument("spec", help="campaign TOML, or a bundled campaign's name (recovery_10k, "
                   "robust_case2, ...)")
    c.add_argument("--out", default=None, metavar="DIR",
                   help="results.csv, summary.json, figures/ (default campaign_out/NAME)")
    c.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes (local) or CPUs (ray); default every core")
    c.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local processes (default) or Ray tasks (the ray extra)")
    c.add_argument("--address", default=None, metavar="ADDR",
                   help="a running Ray cluster (ray backend; default: start one here)")
    c.add_argument("--replay-case", type=int, default=None, metavar="K",
                   help="fly case K alone (every controller and preset of the file) and "
                   "write its MCAP log to DIR")
    c.add_argument("--no-figures", action="store_true", help="skip the figures")
    c.add_argument("--allow-failures", action="store_true",
                   help="exit 0 even when a case failed (default: exit 1)")
