"""Flights of the companion against the bundled simulated vehicle over loopback UDP.

Flown once per session and shared: each Case II flight is 60 s of mission (plus take-off)
in lockstep, a dozen seconds of wall time.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ude_offboard.analysis.report import report_from_log
from ude_offboard.flight.simulated import fly_simulated

CASE2 = {"mission": "lissajous", "duration_s": 60.0, "preset": "default"}


def _fly(tmp: Path, output: str, **kw: object) -> tuple[Path, object, object]:
    log = tmp / f"case2_{output}.mcap"
    args = {**CASE2, "output": output, "log_path": str(log), **kw}
    res = fly_simulated(args, "case2_wind", seed=0, lockstep=True)
    return log, res, report_from_log(str(log))


@pytest.fixture(scope="session")
def case2_actuator(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object, object]:
    return _fly(tmp_path_factory.mktemp("flight"), "actuator")


@pytest.fixture(scope="session")
def case2_attitude(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object, object]:
    return _fly(tmp_path_factory.mktemp("flight"), "attitude")
