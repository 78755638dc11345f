"""A campaign's results: the summary (success rate, percentiles, worst cases), the rows as
CSV (Parquet too when pyarrow is installed), the summary as JSON, and the figures.

Success (campaign/batch.py): every command valid, never below the ground, and for a recovery
the tilt below success.tilt_deg by success.within_s, for a mission the peak position error
after metrics_from_s below success.max_error_m. The worst cases are the failures first, then
the longest times to level (recovery) or the largest peak errors (missions); each names its
case number, which `ude-offboard campaign SPEC --replay-case K` flies alone.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ude_offboard.campaign.run import CampaignResults
from ude_offboard.campaign.spec import CampaignSpec

PERCENTILES = (50, 90, 99, 100)
# What each figure plots against; the first entry the histogram.
RECOVERY_METRICS = ("t_level_s", "tilt_final_deg")
TRACKING_METRICS = ("rmse_m", "peak_error_m")
VARIED = ("tilt0_deg", "rate0_rad_s", "mass_kg", "inertia_x_kg_m2", "com_offset_m",
          "motor_time_constant_s", "thrust_scale", "wind_m_s", "torque_nm")


def metrics_of(spec: CampaignSpec) -> tuple[str, ...]:
    return RECOVERY_METRICS if spec.mode == "recovery" else TRACKING_METRICS


def _percentiles(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {f"p{p}": None for p in PERCENTILES}
    return {f"p{p}": float(np.percentile(x, p)) for p in PERCENTILES}


def _worst(spec: CampaignSpec, t: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    key = t["t_level_s"] if spec.mode == "recovery" else t["peak_error_m"]
    badness = np.where(np.isfinite(key), key, np.inf)
    order = np.lexsort((t["case"], -badness, t["success"]))  # failures, then the worst
    out = []
    for i in order[:spec.worst_cases]:
        row = {"case": int(t["case"][i]), "success": bool(t["success"][i])}
        for m in (*metrics_of(spec), "sign_flips", "valid", "below_ground"):
            if m in t:
                row[m] = _json_value(t[m][i])
        row["varied"] = {v: _json_value(t[v][i]) for v in VARIED if v in t}
        out.append(row)
    return out


def _json_value(x: Any) -> Any:
    x = x.item() if hasattr(x, "item") else x
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def summary(res: CampaignResults) -> dict[str, Any]:
    spec = res.spec
    groups = []
    for (controller, preset), t in res.tables.items():
        n = int(t["case"].size)
        g: dict[str, Any] = {
            "controller": controller, "preset": preset, "cases": n,
            "success_rate": float(np.mean(t["success"])),
            "failures": int(n - np.sum(t["success"])),
            "invalid": int(n - np.sum(t["valid"])),
            "below_ground": int(np.sum(t["below_ground"])),
        }
        for m in metrics_of(spec):
            g[m] = _percentiles(t[m])
        if "sign_flips" in t:
            g["sign_flips_total"] = int(np.sum(t["sign_flips"]))
            g["cases_with_sign_flips"] = int(np.sum(t["sign_flips"] > 0))
        g["worst"] = _worst(spec, t)
        groups.append(g)
    crit = (f"tilt < {spec.success.tilt_deg:g} deg within {spec.success.within_s:g} s"
            if spec.mode == "recovery" else
            f"peak position error <= {spec.success.max_error_m:g} m after "
            f"{spec.metrics_from_s:g} s")
    return {"campaign": spec.name, "mode": spec.mode, "cases": spec.cases,
            "duration_s": spec.duration_s, "seed": spec.seed,
            "success_criterion": crit + ", every command valid, never below the ground",
            "wall_s": round(res.wall_s, 2), "workers": res.workers, "backend": res.backend,
            "groups": groups, "spec": spec.as_dict()}


def rows(res: CampaignResults) -> tuple[list[str], list[list[Any]]]:
    """The table of every case: controller, preset, then the columns in a fixed order."""
    header: list[str] = []
    body: list[list[Any]] = []
    for (controller, preset), t in res.tables.items():
        cols = ["case", *sorted(c for c in t if c != "case")]
        if not header:
            header = ["controller", "preset", *cols]
        for i in range(t["case"].size):
            body.append([controller, preset, *(_json_value(t[c][i]) for c in cols)])
    return header, body


def write_results(res: CampaignResults, out_dir: Path) -> list[Path]:
    """results.csv (and results.parquet with pyarrow), summary.json; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    header, body = rows(res)
    written = [out_dir / "results.csv", out_dir / "summary.json"]
    with open(written[0], "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(["" if v is None else repr(v) if isinstance(v, float) else v
                     for v in r] for r in body)
    written[1].write_text(json.dumps(summary(res), indent=2, default=str) + "\n",
                          encoding="utf-8")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    table = pa.table({h: [r[i] for r in body] for i, h in enumerate(header)})
    pq.write_table(table, out_dir / "results.parquet")
    return [*written, out_dir / "results.parquet"]


def write_figures(res: CampaignResults, out_dir: Path) -> list[Path]:
    """Histograms of each metric, and success and each metric against each varied
    parameter (per controller and preset); needs matplotlib (the `plot` extra)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = res.spec
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for m in metrics_of(spec):
        fig, ax = plt.subplots(figsize=(6, 4))
        for (controller, preset), t in res.tables.items():
            x = t[m][np.isfinite(t[m])]
            if x.size:
                ax.hist(x, bins=50, histtype="step", label=f"{controller} / {preset}")
        ax.set_xlabel(m)
        ax.set_ylabel("cases")
        ax.set_title(f"{spec.name}: {m}")
        ax.legend()
        p = out_dir / f"hist_{m}.png"
        fig.savefig(p, dpi=100, bbox_inches="tight")
        plt.close(fig)
        paths.append(p)
    first = next(iter(res.tables.values()))
    varied = [v for v in VARIED if v in first and np.ptp(first[v]) > 0.0]
    for v in varied:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for (controller, preset), t in res.tables.items():
            label = f"{controller} / {preset}"
            axes[0].plot(t[v], t[metrics_of(spec)[0]], ".", ms=2, alpha=0.5, label=label)
            edges = np.linspace(t[v].min(), t[v].max(), 11)
            idx = np.clip(np.digitize(t[v], edges) - 1, 0, 9)
            rate = [np.mean(t["success"][idx == b]) if np.any(idx == b) else np.nan
                    for b in range(10)]
            axes[1].plot(0.5 * (edges[1:] + edges[:-1]), rate, "o-", label=label)
        axes[0].set_xlabel(v)
        axes[0].set_ylabel(metrics_of(spec)[0])
        axes[1].set_xlabel(v)
        axes[1].set_ylabel("success rate")
        axes[1].set_ylim(-0.05, 1.05)
        axes[1].legend()
        fig.suptitle(f"{spec.name}: against {v}")
        p = out_dir / f"vs_{v}.png"
        fig.savefig(p, dpi=100, bbox_inches="tight")
        plt.close(fig)
        paths.append(p)
    return paths


def format_summary(s: dict[str, Any]) -> str:
    """The summary as text tables (the CLI prints it; README holds one)."""
    lines = [f"campaign {s['campaign']}: {s['cases']} cases x {len(s['groups'])} "
             f"(controller, preset), {s['duration_s']:g} s each, seed {s['seed']}; "
             f"{s['wall_s']:.1f} s wall on {s['workers']} {s['backend']} worker(s)",
             f"success: {s['success_criterion']}"]
    metrics = [k for k in (*RECOVERY_METRICS, *TRACKING_METRICS) if k in s["groups"][0]]
    head = f"{'controller':<10} {'preset':<9} {'success':>8} {'fail':>5}"
    for m in metrics:
        head += "".join(f" {m + ' p' + str(p):>20}" for p in PERCENTILES)
    if "sign_flips_total" in s["groups"][0]:
        head += f" {'sign flips':>10}"
    lines.append(head)
    for g in s["groups"]:
        line = (f"{g['controller']:<10} {g['preset']:<9} {100 * g['success_rate']:7.2f}% "
                f"{g['failures']:5d}")
        for m in metrics:
            line += "".join(f" {_fmt(g[m][f'p{p}']):>20}" for p in PERCENTILES)
        if "sign_flips_total" in g:
            line += f" {g['sign_flips_total']:10d}"
        lines.append(line)
    for g in s["groups"]:
        worst = ", ".join(f"case {w['case']} ({_fmt(w.get(metrics[0]))}"
                          f"{'' if w['success'] else ', failed'})" for w in g["worst"])
        lines.append(f"worst {g['controller']}/{g['preset']}: {worst}")
    return "\n".join(lines)


def _fmt(x: Any) -> str:
    return "-" if x is None else f"{x:.4g}"
