"""The package as users install it: a wheel (not this source tree) runs from any directory.

The bundled configs and scenarios are package data, found through importlib.resources; the
wheel is built from this checkout and installed into a fresh virtual environment with its
dependencies, and its commands run from an unrelated directory.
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
    """The wheel built from this checkout, installed with its dependencies into a fresh
    virtual environment (pip resolves them from the package index, as a user's would):
    returns that environment's python."""
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out),
                    str(ROOT)], check=True, timeout=600, capture_output=True)
    wheel = next(out.glob("ude_offboard-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "ude_offboard/configs/mambo.toml" in names
    assert "ude_offboard/configs/scenarios/case2_wind.toml" in names
    assert "ude_offboard/py.typed" in names
    venv = out / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    done = subprocess.run([str(python), "-m", "pip", "install", "-q", str(wheel)],
                          capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    return python


def _run(python: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(python), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_the_wheel_runs_the_demo_analyze_and_sim_vehicle_from_elsewhere(installed: Path,
                                                                         tmp_path: Path) -> None:
    where = _run(installed, tmp_path, "-c", "import ude_offboard, sim_vehicle; "
                 "print(ude_offboard.__file__); print(sim_vehicle.__file__)")
    assert where.returncode == 0, where.stderr
    site = installed.parent.parent  # the fresh environment, not this checkout
    assert all(line.startswith(str(site)) for line in where.stdout.split()), where.stdout
    demo = _run(installed, tmp_path, "-m", "ude_offboard.cli", "demo", "--duration", "10",
                "--log", str(tmp_path / "demo.mcap"))
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-2000:]
    assert "Tracking (Table II metrics)" in demo.stdout and "verdict: passed" in demo.stdout
    analyze = _run(installed, tmp_path, "-m", "ude_offboard.cli", "analyze")
    assert analyze.returncode == 0, analyze.stdout + analyze.stderr
    sim = _run(installed, tmp_path, "-m", "sim_vehicle", "--help")
    assert sim.returncode == 0 and "--connect" in sim.stdout
