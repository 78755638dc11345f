"""The scripts in examples/ run as a user runs them (`python examples/X.py`, a subprocess in a
scratch directory, short durations by their options) and do what their docstrings say: the
figures they print are checked, and every process they start is gone when they end."""

from __future__ import annotations

import ast
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ude_offboard.control import load_params
from ude_offboard.log import read_log

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
TESTED = {"own_control_loop.py", "csv_trajectory.py", "mavsdk_offboard.py", "new_vehicle.py"}


def run_example(name: str, *args: str, cwd: Path, timeout_s: float) -> subprocess.CompletedProcess:
    """Run an example in its own process group; afterwards (or on a timeout) nothing of the
    group may be left running."""
    proc = subprocess.Popen([sys.executable, str(EXAMPLES / name), *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"{name} did not finish in {timeout_s} s:\n{out}\n{err}")
    try:
        os.killpg(proc.pid, 0)  # anything of the example's process group still there?
    except ProcessLookupError:
        pass
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"{name} left processes running")
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{out}\n{err}"
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def report_rmse_m(text: str) -> list[float]:
    """The position RMSE row of a printed report."""
    m = re.search(r"^position RMSE \(m\)\s+(\S+)\s+(\S+)\s+(\S+)$", text, re.MULTILINE)
    assert m, text
    return [float(v) for v in m.groups()]


def test_every_example_has_a_docstring_is_in_the_readme_and_is_run_here() -> None:
    scripts = {p.name for p in EXAMPLES.glob("*.py")}
    assert scripts == TESTED
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for name in scripts:
        doc = ast.get_docstring(ast.parse((EXAMPLES / name).read_text(encoding="utf-8")))
        assert doc and f"python examples/{name}" in doc, name
        assert f"(examples/{name})" in readme, f"README does not link examples/{name}"


def test_own_control_loop_tracks_the_lissajous_in_the_wind(tmp_path: Path) -> None:
    res = run_example("own_control_loop.py", "--duration", "10", cwd=tmp_path, timeout_s=120)
    m = re.search(r"position RMSE x ([\d.]+) mm, y ([\d.]+) mm, z ([\d.]+) mm over ([\d.]+) s "
                  r"of the Lissajous; wind force estimated ([-\d.]+) N north", res.stdout)
    assert m, res.stdout
    x, y, z, span, wind = (float(v) for v in m.groups())
    assert span == pytest.approx(10.0, abs=0.01)
    # the MAVLink flights' targets (tests/flight), on the plant directly
    assert 0.0 < x <= 10.0 and 0.0 < y <= 5.0 and 0.0 < z <= 2.0
    assert 0.015 < wind < 0.05  # the fan's mean drag, about 0.028 N along +x


def test_csv_trajectory_flies_the_file_it_wrote(tmp_path: Path) -> None:
    res = run_example("csv_trajectory.py", "--period", "10", "--out", "out", cwd=tmp_path,
                      timeout_s=180)
    assert "flight finished: mission complete" in res.stdout
    assert "verdict: passed" in res.stdout
    assert max(report_rmse_m(res.stdout)) < 0.02
    csv, log = tmp_path / "out" / "eight.csv", tmp_path / "out" / "eight.mcap"
    assert re.search(r"eight\.csv: 25 knots over 10\.0 s", res.stdout)
    # the log keeps the trajectory flown: the file written
    assert read_log(log).metadata_json("trajectory") == csv.read_text(encoding="utf-8")
    stages = {r.get("stage_name") for r in read_log(log).state_records()}
    assert {"trajectory", "hold end"} <= stages


def test_mavsdk_flies_a_square_against_sim_vehicle(tmp_path: Path) -> None:
    pytest.importorskip("mavsdk")
    res = run_example("mavsdk_offboard.py", "--side", "0.5", "--hold", "0.3", cwd=tmp_path,
                      timeout_s=60)
    corners = re.findall(r"^corner \(([\d.]+), ([\d.]+)\) m: after 0\.3 s there, ([\d.]+) cm "
                         r"off horizontally, ([\d.]+) cm vertically$", res.stdout, re.MULTILINE)
    assert [(n, e) for n, e, _, _ in corners] == [("0.5", "0"), ("0.5", "0.5"), ("0", "0.5"),
                                                  ("0", "0")], res.stdout
    assert all(float(h) < 15.0 and float(v) < 20.0 for _, _, h, v in corners), res.stdout
    assert "landed and disarmed" in res.stdout


def test_new_vehicle_is_tuned_analyzed_and_flown(tmp_path: Path) -> None:
    res = run_example("new_vehicle.py", "--duration", "8", "--out", "out", cwd=tmp_path,
                      timeout_s=240)
    config = tmp_path / "out" / "myquad.toml"
    tuned = load_params(config, preset="tuned_actuator")
    assert tuned.vehicle.name == "my-quad-500g" and tuned.vehicle.mass_kg == 0.5
    assert load_params(ROOT / "configs" / "template.toml").vehicle.mass_kg == 1.0  # untouched
    assert "meets stability with >= 40 deg phase margin on every axis" in res.stdout
    assert "verdict: passed" in res.stdout
    assert max(report_rmse_m(res.stdout)) < 0.02
    assert "tuned, analyzed and flown" in res.stdout
