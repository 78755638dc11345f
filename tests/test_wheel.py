"""The package as users install it: a wheel (not this source tree) runs from any directory.

The bundled configs and scenarios are package data, found through importlib.resources; the
wheel is built from this checkout, unpacked into a temporary directory and imported from
there (the test's own environment supplies numpy, scipy, pymavlink and mcap).
"""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out),
                    str(ROOT)], check=True, timeout=600, capture_output=True)
    wheel = next(out.glob("ude_offboard-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "ude_offboard/configs/mambo.toml" in names
    assert "ude_offboard/configs/scenarios/case2_wind.toml" in names
    assert "ude_offboard/py.typed" in names
    target = out / "site"
    zipfile.ZipFile(wheel).extractall(target)
    return target


def _run(target: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(target)}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_the_wheel_runs_the_demo_analyze_and_sim_vehicle_from_elsewhere(installed: Path,
                                                                         tmp_path: Path) -> None:
    where = _run(installed, tmp_path, "-c", "import ude_offboard, sim_vehicle; "
                 "print(ude_offboard.__file__); print(sim_vehicle.__file__)")
    assert where.returncode == 0, where.stderr
    assert all(line.startswith(str(installed)) for line in where.stdout.split())
    demo = _run(installed, tmp_path, "-m", "ude_offboard.cli", "demo", "--duration", "10",
                "--log", str(tmp_path / "demo.mcap"))
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-2000:]
    assert "Tracking (Table II metrics)" in demo.stdout and "verdict: passed" in demo.stdout
    analyze = _run(installed, tmp_path, "-m", "ude_offboard.cli", "analyze")
    assert analyze.returncode == 0, analyze.stdout + analyze.stderr
    sim = _run(installed, tmp_path, "-m", "sim_vehicle", "--help")
    assert sim.returncode == 0 and "--connect" in sim.stdout
