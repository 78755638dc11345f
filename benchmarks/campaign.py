"""Wall time of a campaign, and the cost of one control period per vehicle against the
batch size (the structure-of-arrays core and plant, docs/design.md §14).

    python benchmarks/campaign.py [CAMPAIGN] [--workers N] [--sizes 1,100,1000,5000]

CAMPAIGN (default recovery_10k) is flown whole on the local backend and its wall time
printed with the flights per second; then, for each size, one shard of that many cases of
its first controller for 0.25 s of flight.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from ude_offboard.campaign.batch import fly_cases
from ude_offboard.campaign.cases import draw_cases
from ude_offboard.campaign.run import campaign_params, run_campaign
from ude_offboard.campaign.spec import load_campaign


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign", nargs="?", default="recovery_10k")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--sizes", default="1,100,1000,5000")
    ap.add_argument("--skip-full", action="store_true", help="only the per-size table")
    args = ap.parse_args()
    spec = load_campaign(args.campaign)
    if not args.skip_full:
        res = run_campaign(spec, workers=args.workers)
        flights = spec.cases * len(spec.controllers) * len(spec.presets)
        print(f"{spec.name}: {flights} flights of {spec.duration_s:g} s in {res.wall_s:.1f} s "
              f"wall on {res.workers} workers ({flights / res.wall_s:.0f} flights/s, "
              f"{flights * spec.duration_s / res.wall_s:.0f} simulated s per wall s)")
    short = dataclasses.replace(spec, duration_s=0.25)
    params = campaign_params(spec.config, spec.presets[0], spec.controllers[0])
    print(f"{'vehicles':>9} {'ms/period':>10} {'us/period/vehicle':>18}")
    for n in (int(s) for s in args.sizes.split(",")):
        cases = draw_cases(short, params.vehicle, 0, n)
        one = n == 1
        t0 = time.perf_counter()
        fly_cases(short, params, cases.scalar(0) if one else cases, scalar=one)
        dt = (time.perf_counter() - t0) / short.steps
        print(f"{n:9d} {dt * 1e3:10.3f} {dt * 1e6 / n:18.2f}")


if __name__ == "__main__":
    main()
