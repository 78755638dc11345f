"""Run a campaign: its shards over local processes or Ray tasks, gathered in case order.

A shard is a fixed range of cases of one (controller, preset): `spec.shard_cases` cases,
whatever the number of workers, so every worker count and both backends fly the same arrays
and give the same bits (docs/design.md §14). Progress goes to a callback,
`progress(cases_done, cases_total)`, called in the caller's process as shards finish; the
display (and its ETA) is the CLI's.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from ude_offboard.campaign.batch import fly_cases
from ude_offboard.campaign.cases import draw_cases
from ude_offboard.campaign.spec import CampaignSpec
from ude_offboard.config import resolve_params
from ude_offboard.control.params import ControllerParams
from ude_offboard.errors import ConfigError

BACKENDS = ("local", "ray")
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Shard:
    controller: str
    preset: str
    first: int
    n: int


def shards(spec: CampaignSpec) -> list[Shard]:
    out = []
    for controller in spec.controllers:
        for preset in spec.presets:
            for first in range(0, spec.cases, spec.shard_cases):
                out.append(Shard(controller, preset, first,
                                 min(spec.shard_cases, spec.cases - first)))
    return out


@lru_cache(maxsize=16)
def campaign_params(config: str, preset: str, controller: str) -> ControllerParams:
    return resolve_params(config, preset, controller)


def fly_shard(spec: CampaignSpec, shard: Shard) -> dict[str, np.ndarray]:
    """The results of one shard, with the case numbers and what was varied per case."""
    params = campaign_params(spec.config, shard.preset, shard.controller)
    cases = draw_cases(spec, params.vehicle, shard.first, shard.n)
    out = fly_cases(spec, params, cases)
    out["case"] = np.arange(shard.first, shard.first + shard.n)
    out.update(cases.varied())
    return out


@dataclass
class CampaignResults:
    """Per (controller, preset): the columns of its rows, in case order."""

    spec: CampaignSpec
    tables: dict[tuple[str, str], dict[str, np.ndarray]]
    wall_s: float
    workers: int
    backend: str


def _gather(spec: CampaignSpec, done: list[tuple[Shard, dict[str, np.ndarray]]]
            ) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    tables: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for controller in spec.controllers:
        for preset in spec.presets:
            parts = sorted((s.first, r) for s, r in done
                           if (s.controller, s.preset) == (controller, preset))
            cols = parts[0][1].keys()
            tables[(controller, preset)] = {c: np.concatenate([r[c] for _, r in parts])
                                            for c in cols}
    return tables


def run_campaign(spec: CampaignSpec, *, backend: str = "local", workers: int | None = None,
                 address: str | None = None, progress: Progress | None = None
                 ) -> CampaignResults:
    """Fly every shard; `workers` None: every core (local) or the cluster's (ray)."""
    if backend not in BACKENDS:
        raise ConfigError("backend", "one of " + ", ".join(BACKENDS), backend)
    if workers is not None and workers < 1:
        raise ConfigError("workers", "an integer >= 1", workers)
    for preset in spec.presets:  # a bad config or preset fails here, before any worker
        for controller in spec.controllers:
            campaign_params(spec.config, preset, controller)
    todo = shards(spec)
    t0 = time.monotonic()
    if backend == "ray":
        done, used = _run_ray(spec, todo, workers, address, progress)
    else:
        done, used = _run_local(spec, todo, workers, progress)
    return CampaignResults(spec, _gather(spec, done), time.monotonic() - t0, used, backend)


def _report(progress: Progress | None, done: int, total: int) -> None:
    if progress is not None:
        progress(done, total)


def _run_local(spec: CampaignSpec, todo: list[Shard], workers: int | None,
               progress: Progress | None) -> tuple[list, int]:
    n = workers or os.cpu_count() or 1
    n = max(1, min(n, len(todo)))
    total = sum(s.n for s in todo)
    done: list[tuple[Shard, dict[str, np.ndarray]]] = []
    count = 0
    _report(progress, 0, total)
    if n == 1:
        for s in todo:
            done.append((s, fly_shard(spec, s)))
            count += s.n
            _report(progress, count, total)
        return done, 1
    with ProcessPoolExecutor(max_workers=n) as pool:
        futures = {pool.submit(fly_shard, spec, s): s for s in todo}
        for f in as_completed(futures):
            s = futures[f]
            done.append((s, f.result()))
            count += s.n
            _report(progress, count, total)
    return done, n


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _run_ray(spec: CampaignSpec, todo: list[Shard], workers: int | None, address: str | None,
             progress: Progress | None) -> tuple[list, int]:
    try:
        import ray
    except ImportError:
        raise ConfigError("backend", "the ray extra installed (pip install "
                          "'ude-offboard[ray]')", "ray") from None
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"address": address, "include_dashboard": False,
                                  "log_to_driver": False}
        if address is None and workers is not None:
            kwargs["num_cpus"] = workers
        ray.init(**kwargs)
    try:
        task = ray.remote(num_cpus=1)(fly_shard)
        spec_ref = ray.put(spec)
        pending = {task.remote(spec_ref, s): s for s in todo}
        total = sum(s.n for s in todo)
        done: list[tuple[Shard, dict[str, np.ndarray]]] = []
        count = 0
        _report(progress, 0, total)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for r in ready:
                s = pending.pop(r)
                done.append((s, ray.get(r)))
                count += s.n
                _report(progress, count, total)
        used = int(ray.cluster_resources().get("CPU", 1))
    finally:
        if started:
            ray.shutdown()
    return done, used
