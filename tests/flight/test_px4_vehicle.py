"""The companion on the PX4-class simulated vehicle: PX4 v1.16's attitude and rate loops, its
position controller, GPS-class estimator errors and 1 N/(m/s) drag (px4_sih_lissajous), the
paper's Lissajous at 1 m through `--output attitude`, in lockstep over loopback UDP.

The README quotes these figures (`python benchmarks/px4_comparison.py`): the UDE with the
`hand` preset tracks to 60 / 65 / 91 mm against the estimate, the `tune`d preset to
75 / 70 / 65 mm, the simulated flight stack's own position controller to 177 / 108 / 80 mm.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from ude_offboard.analysis.report import report_from_log
from ude_offboard.flight.simulated import fly_simulated

pytestmark = pytest.mark.slow
BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "px4_comparison.py"


def _ude(tmp_path: Path, preset: str) -> tuple[float, float, float]:
    log = tmp_path / f"{preset}.mcap"
    res = fly_simulated({"mission": "lissajous", "duration_s": 60.0, "output": "attitude",
                         "config_path": "px4_sih_quadx", "preset": preset,
                         "log_path": str(log)}, "px4_sih_lissajous", lockstep=True)
    assert res.passed, res.verdict
    return tuple(v * 1e3 for v in report_from_log(str(log)).rmse_pos_m)  # type: ignore


@pytest.fixture(scope="module")
def px4_own() -> tuple[float, float, float]:
    """The simulated flight stack's own position controller on the same trajectory."""
    spec = importlib.util.spec_from_file_location("px4_comparison", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["px4_comparison"] = mod  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod.fly_px4_lissajous().rmse_vs_estimate_mm


@pytest.fixture(scope="module")
def tuned(tmp_path_factory: pytest.TempPathFactory) -> tuple[float, float, float]:
    """`tune --output attitude`'s preset (designed for 45 deg and 6 dB on the model)."""
    return _ude(tmp_path_factory.mktemp("tuned"), "tuned_attitude")


def test_the_tuned_preset_tracks_on_the_px4_vehicle(tuned) -> None:
    x, y, z = tuned
    assert x < 1.5 * 75 and y < 1.5 * 70 and z < 1.5 * 65
    # ... and beats what real PX4's own position controller did (240 / 325 / 118 mm).
    assert x < 240 and y < 325 and z < 118


@pytest.mark.parametrize("preset", ["tuned_attitude", "hand"])
def test_the_ude_beats_the_flight_stacks_own_position_controller(tmp_path: Path, px4_own,
                                                                 tuned, preset) -> None:
    """Same vehicle, same estimator errors: the companion's UDE (the tuned preset, which
    analyze accepts at 45 deg, and `hand`) against the simulated PX4 position controller,
    per horizontal axis (target <= 0.7x)."""
    ude = tuned if preset == "tuned_attitude" else _ude(tmp_path, preset)
    assert ude[0] <= 0.7 * px4_own[0] and ude[1] <= 0.7 * px4_own[1], (ude, px4_own)
