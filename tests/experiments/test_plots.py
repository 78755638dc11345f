"""The figures: non-empty PNG files of the expected size (skipped without matplotlib)."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

from ude_offboard.analysis.plots import FIG_SIZE_PX, plot_experiment
from ude_offboard.cli import main

pytestmark = pytest.mark.slow


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    w, h = struct.unpack(">II", data[16:24])
    return w, h


def _check(paths: list[Path]) -> None:
    assert paths
    for p in paths:
        assert p.suffix == ".png" and p.stat().st_size > 10_000, p
        assert _png_size(p) == FIG_SIZE_PX, p


def test_report_plots_one_flight(case1, tmp_path, capsys) -> None:
    log = case1.flights["case1_ude"]["log"]
    assert main(["report", log, "--plots", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    paths = sorted(tmp_path.glob("*.png"))
    assert {p.name.split("_s0_")[1] for p in paths} == {
        "positions_euler.png", "quaternion.png", "inputs.png", "errors.png"}
    assert all(f"wrote {p}" in out for p in paths)
    _check(paths)


def test_case3_overlays(case3, tmp_path) -> None:
    paths = plot_experiment(case3, tmp_path)
    names = {p.name for p in paths}
    for sc in ("nominal", "coin_step"):
        for kind in ("positions_euler", "errors", "inputs"):
            assert f"case3_overlay_{sc}_{kind}.png" in names
    assert len(paths) == 4 * 4 + 2 * 3
    _check(paths)
