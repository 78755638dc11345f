"""Experiment flights, flown once per session and shared by the tests of this folder.

Shorter than `ude-offboard experiment` where the claims still hold: Case II 40 s of
Lissajous (the command: 60 s), Case III 40 s (the command: 60 s; the step still comes 20 s
into the Lissajous clock, leaving 18 s after it). Case I flies its full 36 s (the Table II
window needs 32.6 s after the launch).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ude_offboard.analysis.experiments import ExperimentResult, run_experiment

DURATIONS = {"case2": 40.0, "case3": 40.0}


def _run(tmp: Path, case: str, **kw: object) -> ExperimentResult:
    return run_experiment(case, tmp, seed=0, output="actuator", durations=DURATIONS, **kw)


@pytest.fixture(scope="session")
def case1(tmp_path_factory: pytest.TempPathFactory) -> ExperimentResult:
    return _run(tmp_path_factory.mktemp("case1"), "case1")


@pytest.fixture(scope="session")
def case2_progress(tmp_path_factory: pytest.TempPathFactory
                   ) -> tuple[ExperimentResult, list[tuple[str, str]]]:
    """Case II with what its `progress` callback was given: (flight, status line) pairs."""
    lines: list[tuple[str, str]] = []
    res = _run(tmp_path_factory.mktemp("case2"), "case2",
               progress=lambda flight, line: lines.append((flight, line)))
    return res, lines


@pytest.fixture(scope="session")
def case2(case2_progress: tuple[ExperimentResult, list[tuple[str, str]]]) -> ExperimentResult:
    return case2_progress[0]


@pytest.fixture(scope="session")
def case3(tmp_path_factory: pytest.TempPathFactory) -> ExperimentResult:
    return _run(tmp_path_factory.mktemp("case3"), "case3")


@pytest.fixture(scope="session")
def case1_noisy(tmp_path_factory: pytest.TempPathFactory) -> ExperimentResult:
    return _run(tmp_path_factory.mktemp("case1_noisy"), "case1", noise=True)
