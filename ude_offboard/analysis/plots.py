"""Figures like the paper's Figs. 5-15 from flight logs (matplotlib, the optional `[plot]` extra).

Per flight (`plot_log`, used by `ude-offboard report LOG --plots DIR`), against mission time
(s since the vehicle became armed in OFFBOARD):
- `<log>_positions_euler.png`: (a) x, y, z (m) with the position reference, (b) roll, pitch,
  yaw (deg) with those of q_r (Figs. 5, 9, 14); the toss recovery's five stages marked;
- `<log>_quaternion.png`: q0..q3 with the reference model's q_m (eq 14) (Figs. 6, 10);
- `<log>_inputs.png`: thrust F (N) and torques tau (N m) (Figs. 7, 11, 15);
- `<log>_errors.png`: position errors E_x, E_y, E_z (m) and Euler errors E_Roll, E_Pitch,
  E_Yaw (deg, against q_m) (Figs. 8, 12). For the toss, as in the paper, position errors
  from stage 3 (height control) and attitude errors from stage 2 (attitude control) on, and
  0-20 s only.
Case III overlays (`plot_overlay`): both controllers over each other, UDE thick blue,
hybrid thin red, as in Figs. 14 and 15.

matplotlib is imported only when a figure is drawn, with the Agg backend (no display). A log
is read once (`report.read_flight` with `PLOT_FIELDS`; `report LOG --plots` shares that read
with the report), and the Euler angles are converted for the whole flight in one array call.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ude_offboard.analysis.report import (
    FlightLog,
    euler_deg,
    euler_errors_deg,
    read_flight,
)
from ude_offboard.control.toss_recovery import STAGE_NAMES
from ude_offboard.errors import ConfigError

# The /ude/state fields the figures read.
PLOT_FIELDS: tuple[str, ...] = (
    "t_mission_s", "active", "stage", "stage_name", "pos_ned_m", "pos_ref_ned_m", "q_wxyz",
    "q_m_wxyz", "q_r_wxyz", "thrust_n", "torque_frd_nm",
)

FIG_SIZE_IN = (10.0, 7.0)
DPI = 100
FIG_SIZE_PX = (int(FIG_SIZE_IN[0] * DPI), int(FIG_SIZE_IN[1] * DPI))
TOSS_PLOT_S = 20.0  # the paper plots Case I's first 20 s
STAGE_LABELS = {k: f"{k} {name}" for k, name in STAGE_NAMES.items()}
STYLE = {"ude": {"color": "tab:blue", "lw": 2.2, "label": "UDE"},
         "hybrid": {"color": "tab:red", "lw": 0.9, "label": "hybrid [1]"}}


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise ConfigError("plots", "matplotlib (pip install 'ude-offboard[plot]')",
                          "not installed") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


class _Series:
    """Arrays of one flight's active records."""

    def __init__(self, records: Sequence[Mapping[str, Any]]) -> None:
        act = [r for r in records if r.get("active")]
        self.n = len(act)
        self.t = np.array([r["t_mission_s"] for r in act], dtype=float)
        self.stage = np.array([r["stage"] for r in act], dtype=int)
        self.stage_name = [str(r.get("stage_name", "")) for r in act]
        self.pos = np.array([r["pos_ned_m"] for r in act], dtype=float).reshape(-1, 3)
        self.pos_ref = np.array([r["pos_ref_ned_m"] for r in act], dtype=float).reshape(-1, 3)
        self.q = np.array([r["q_wxyz"] for r in act], dtype=float).reshape(-1, 4)
        self.q_m = np.array([r["q_m_wxyz"] for r in act], dtype=float).reshape(-1, 4)
        self.q_r = np.array([r["q_r_wxyz"] for r in act], dtype=float).reshape(-1, 4)
        self.thrust = np.array([r["thrust_n"] for r in act], dtype=float)
        self.torque = np.array([r["torque_frd_nm"] for r in act], dtype=float).reshape(-1, 3)
        self.euler = euler_deg(self.q)
        self.euler_r = euler_deg(self.q_r)
        self.toss = "launch detection" in self.stage_name
        self.err_pos = self.pos_ref - self.pos
        self.err_att = euler_errors_deg(self.q, self.q_m)

    def stage_starts(self) -> list[tuple[int, float]]:
        out: list[tuple[int, float]] = []
        seen: set[int] = set()
        for k, t in zip(self.stage, self.t, strict=True):
            if int(k) not in seen:
                seen.add(int(k))
                out.append((int(k), float(t)))
        return out

    def first_time_of_stage(self, k: int) -> float:
        idx = np.nonzero(self.stage >= k)[0]
        return float(self.t[idx[0]]) if idx.size else math.inf


def _mark_stages(ax: Any, s: _Series, label: bool) -> None:
    if not s.toss:
        return
    for k, t in s.stage_starts():
        ax.axvline(t, color="0.5", lw=0.8, ls=":")
        if label:
            ax.text(t, 1.0, f" {k}", transform=ax.get_xaxis_transform(), va="bottom",
                    ha="left", fontsize=8, color="0.3")


def _finish(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def _xlim(ax: Any, s: _Series) -> None:
    if s.toss and s.n and s.t[-1] > TOSS_PLOT_S:
        ax.set_xlim(0.0, TOSS_PLOT_S)


def _finish_panels(fig: Any, axes: Sequence[Any], s: _Series, path: Path) -> Path:
    """Stage markers (labelled on the first panel), the toss' time range, grid; save."""
    for ax in axes:
        _mark_stages(ax, s, ax is axes[0])
        _xlim(ax, s)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _finish(fig, path)


def _stage_note(s: _Series) -> str:
    if not s.toss:
        return ""
    return "  stages: " + ", ".join(STAGE_LABELS.get(k, str(k)) for k, _ in s.stage_starts())


def plot_positions_euler(s: _Series, path: Path, title: str) -> Path:
    plt = _pyplot()
    fig, (a, b) = plt.subplots(2, 1, figsize=FIG_SIZE_IN, sharex=True)
    keep = s.stage >= 2 if s.toss else np.ones(s.n, dtype=bool)  # paper: none before stage 2
    for i, (name, c) in enumerate(zip("xyz", ("tab:blue", "tab:orange", "tab:green"),
                                      strict=True)):
        a.plot(s.t[keep], s.pos[keep, i], color=c, lw=1.4, label=name)
        a.plot(s.t[keep], s.pos_ref[keep, i], color=c, lw=0.9, ls="--", label=f"{name} ref")
    a.set_ylabel("position NED (m)")
    a.set_title(f"(a) positions  {title}", fontsize=10, pad=14 if s.toss else 6)
    a.legend(ncol=6, fontsize=8, loc="best")
    for i, (name, c) in enumerate(zip(("roll", "pitch", "yaw"),
                                      ("tab:blue", "tab:orange", "tab:green"), strict=True)):
        b.plot(s.t, s.euler[:, i], color=c, lw=1.4, label=name)
        b.plot(s.t, s.euler_r[:, i], color=c, lw=0.9, ls="--", label=f"{name} of q_r")
    b.set_ylabel("Euler angles ZYX (deg)")
    b.set_xlabel("mission time (s)")
    b.set_title("(b) Euler angles" + _stage_note(s), fontsize=10)
    b.legend(ncol=6, fontsize=8, loc="best")
    return _finish_panels(fig, (a, b), s, path)


def plot_quaternion(s: _Series, path: Path, title: str) -> Path:
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=FIG_SIZE_IN, sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(s.t, s.q[:, i], color="tab:blue", lw=1.4, label=f"q{i}")
        ax.plot(s.t, s.q_m[:, i], color="tab:red", lw=0.9, ls="--", label=f"q_m{i}")
        ax.set_ylabel(f"q{i} (-)")
        if s.toss:  # the whole unit range is visited; elsewhere autoscale to show detail
            ax.set_ylim(-1.05, 1.05)
        ax.legend(fontsize=8, loc="upper right")
    axes[0].set_title(f"unit quaternion (body FRD -> NED) and reference model q_m  {title}",
                      fontsize=10, pad=14 if s.toss else 6)
    axes[-1].set_xlabel("mission time (s)")
    return _finish_panels(fig, list(axes), s, path)


def plot_inputs(s: _Series, path: Path, title: str) -> Path:
    plt = _pyplot()
    fig, (a, b) = plt.subplots(2, 1, figsize=FIG_SIZE_IN, sharex=True)
    a.plot(s.t, s.thrust, color="tab:blue", lw=1.2, label="F")
    a.set_ylabel("thrust F (N)")
    a.set_title(f"control inputs  {title}", fontsize=10, pad=14 if s.toss else 6)
    a.legend(fontsize=8)
    for i, (name, c) in enumerate(zip(("tau1 (roll)", "tau2 (pitch)", "tau3 (yaw)"),
                                      ("tab:blue", "tab:orange", "tab:green"), strict=True)):
        b.plot(s.t, s.torque[:, i], color=c, lw=1.0, label=name)
    b.set_ylabel("torque FRD (N m)")
    b.set_xlabel("mission time (s)")
    b.legend(ncol=3, fontsize=8)
    return _finish_panels(fig, (a, b), s, path)


def plot_errors(s: _Series, path: Path, title: str) -> Path:
    plt = _pyplot()
    fig, (a, b) = plt.subplots(2, 1, figsize=FIG_SIZE_IN, sharex=True)
    pos_keep = s.t >= s.first_time_of_stage(3) if s.toss else np.ones(s.n, dtype=bool)
    att_keep = s.t >= s.first_time_of_stage(2) if s.toss else np.ones(s.n, dtype=bool)
    for i, (name, c) in enumerate(zip(("E_x", "E_y", "E_z"),
                                      ("tab:blue", "tab:orange", "tab:green"), strict=True)):
        a.plot(s.t[pos_keep], s.err_pos[pos_keep, i], color=c, lw=1.0, label=name)
        b.plot(s.t[att_keep], s.err_att[att_keep, i], color=c, lw=1.0,
               label=("E_Roll", "E_Pitch", "E_Yaw")[i])
    a.set_ylabel("position error (m)")
    a.set_title(f"(a) position tracking errors  {title}", fontsize=10,
                pad=14 if s.toss else 6)
    b.set_ylabel("Euler error vs q_m (deg)")
    b.set_xlabel("mission time (s)")
    b.set_title("(b) Euler angle tracking errors (against the reference model q_m)",
                fontsize=10)
    for ax in (a, b):
        ax.legend(ncol=3, fontsize=8)
    return _finish_panels(fig, (a, b), s, path)


def plot_records(records: Sequence[Mapping[str, Any]], out_dir: str | Path, stem: str,
                 title: str = "") -> list[Path]:
    """The four per-flight figures from `/ude/state` records."""
    _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = _Series(records)
    if s.n == 0:
        return []
    return [
        plot_positions_euler(s, out / f"{stem}_positions_euler.png", title),
        plot_quaternion(s, out / f"{stem}_quaternion.png", title),
        plot_inputs(s, out / f"{stem}_inputs.png", title),
        plot_errors(s, out / f"{stem}_errors.png", title),
    ]


def plot_flight(flight: FlightLog, out_dir: str | Path) -> list[Path]:
    """The per-flight figures of a log read by `report.read_flight` with `PLOT_FIELDS`
    (`ude-offboard report LOG --plots DIR`)."""
    stem = Path(flight.contents.path).stem
    cfg = flight.contents.metadata_json("config") or {}
    return plot_records(flight.records, out_dir, stem,
                        f"[{stem}, {cfg.get('controller', '?')}]")


def plot_log(log_path: str | Path, out_dir: str | Path) -> list[Path]:
    """The per-flight figures of a log file."""
    _pyplot()
    return plot_flight(read_flight(str(log_path), PLOT_FIELDS), out_dir)


def plot_overlay(flights: Mapping[str, Sequence[Mapping[str, Any]]], out_dir: str | Path,
                 stem: str, title: str, step_t_mission_s: float | None = None) -> list[Path]:
    """Case III: controllers over each other (Figs. 14, 15). `flights`: controller -> records."""
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    series = {c: _Series(r) for c, r in flights.items()}
    paths: list[Path] = []

    def style(c: str) -> dict[str, Any]:
        return dict(STYLE.get(c, {"color": "k", "lw": 1.0, "label": c}))

    def finish(fig: Any, axes: Any, suptitle: str, path: Path, legend_size: int = 7) -> Path:
        """Step marker and grid on every panel, a legend on the first, x labels below."""
        for ax in axes.flat:
            if step_t_mission_s is not None:
                ax.axvline(step_t_mission_s, color="0.3", lw=0.8, ls=":")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=legend_size, loc="upper right")
        for ax in axes[-1]:
            ax.set_xlabel("mission time (s)")
        fig.suptitle(suptitle, fontsize=10)
        fig.tight_layout()
        return _finish(fig, path)

    fig, axes = plt.subplots(3, 2, figsize=FIG_SIZE_IN, sharex=True)
    for i in range(3):
        pa, ea = axes[i, 0], axes[i, 1]
        ref_drawn = False
        for c, s in series.items():
            st = style(c)
            pa.plot(s.t, s.pos[:, i], **st)
            ea.plot(s.t, s.euler[:, i], **st)
            if not ref_drawn:
                pa.plot(s.t, s.pos_ref[:, i], color="k", lw=0.8, ls="--", label="reference")
                ref_drawn = True
            ea.plot(s.t, s.euler_r[:, i], color=st["color"], lw=0.5, ls="--", alpha=0.6,
                    label=f"{st['label']}: of q_r")
        pa.set_ylabel(f"{'xyz'[i]} (m)")
        ea.set_ylabel(f"{('roll', 'pitch', 'yaw')[i]} (deg)")
    axes[0, 1].legend(fontsize=7, loc="upper right")
    paths.append(finish(fig, axes, f"positions and Euler angles  {title}",
                        out / f"{stem}_positions_euler.png"))

    fig, axes = plt.subplots(3, 2, figsize=FIG_SIZE_IN, sharex=True)
    for i in range(3):
        pa, ea = axes[i, 0], axes[i, 1]
        for c, s in series.items():
            st = style(c)
            pa.plot(s.t, s.err_pos[:, i] * 1000.0, **st)
            ea.plot(s.t, s.err_att[:, i], **st)
        pa.set_ylabel(f"E_{'xyz'[i]} (mm)")
        ea.set_ylabel(f"E_{('Roll', 'Pitch', 'Yaw')[i]} vs q_m (deg)")
    paths.append(finish(fig, axes, f"tracking errors  {title}", out / f"{stem}_errors.png"))

    fig, axes = plt.subplots(4, 1, figsize=FIG_SIZE_IN, sharex=True)
    for c, s in series.items():
        st = style(c)
        axes[0].plot(s.t, s.thrust, **st)
        for i in range(3):
            axes[i + 1].plot(s.t, s.torque[:, i], **st)
    axes[0].set_ylabel("F (N)")
    for i, name in enumerate(("tau1 roll", "tau2 pitch", "tau3 yaw")):
        axes[i + 1].set_ylabel(f"{name} (N m)")
    paths.append(finish(fig, axes.reshape(-1, 1), f"control inputs  {title}",
                        out / f"{stem}_inputs.png", legend_size=8))
    return paths


def plot_experiment(res: Any, out_dir: str | Path) -> list[Path]:
    """Every flight's figures and, for Case III, the overlays (`experiment ... --plots`)."""
    _pyplot()
    out = Path(out_dir)
    paths: list[Path] = []
    by_scenario: dict[str, dict[str, Any]] = {}
    for info in res.flights.values():
        flight = read_flight(str(info["log"]), PLOT_FIELDS)  # once per log
        paths += plot_flight(flight, out)
        if res.case == "case3":
            by_scenario.setdefault(info["scenario"], {})[info["controller"]] = flight.records
    for sc, flights in by_scenario.items():
        per = res.metrics.get("per_flight", {}).get(f"ude_{sc}", {})
        step = per.get("step_t_mission_s") if sc.endswith("coin_step") else None
        what = "coin from t = 0, 0.002 N m step" if step is not None else "nominal"
        paths += plot_overlay(flights, out, f"case3_overlay_{sc.removeprefix('case3_')}",
                              f"[Case III, {what}; UDE thick blue, hybrid thin red]", step)
    return paths
