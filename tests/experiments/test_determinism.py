"""Two runs of an experiment with the same seed give identical tables (Case I here: the
toss carries IMU noise in its scenario, so the noise draws must line up too)."""

from __future__ import annotations

import json

import pytest

from ude_offboard.analysis.experiments import format_result
from ude_offboard.cli import main

pytestmark = pytest.mark.slow


def test_cli_rerun_gives_the_same_table(case1, tmp_path, capsys) -> None:
    rc = main(["experiment", "case1", "--seed", "0", "--out", str(tmp_path), "--json"])
    assert rc == 0
    again = json.loads(capsys.readouterr().out)
    # A stall of this process long enough for the vehicle to advance on its own would
    # make any run irreproducible: say so rather than report a spurious difference.
    for run in (again, case1.as_dict()):
        assert all(f["unanswered_ticks"] == 0 for f in run["flights"].values())
    assert again["metrics"] == case1.as_dict()["metrics"]
    # The text table too (the log lines name different directories).
    text = (tmp_path / "case1_ideal_actuator_s0.txt").read_text()
    strip = lambda t: [ln for ln in t.splitlines() if not ln.startswith("log ")]  # noqa: E731
    assert strip(text) == strip(format_result(case1) + "\n")
