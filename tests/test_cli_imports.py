"""The command line imports a command's code only when that command runs (cli/__init__.py,
cli/parser.py, docs/design.md §7.2): `ude-offboard --help` and `report` must not pay for
scipy (analyze, tune, identify), matplotlib (figures), ray (campaigns) or the simulator."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from ude_offboard.cli import _parser
from ude_offboard.cli.parser import build_parser

HEAVY = ("scipy", "matplotlib", "ray", "sim_vehicle")

# Runs main(argv) in a fresh interpreter and prints which of HEAVY it imported.
PROBE = """
import json, sys
from ude_offboard.cli import main
try:
    code = main(json.loads(sys.argv[1]))
except SystemExit as e:
    code = e.code
heavy = json.loads(sys.argv[2])
print(json.dumps({"code": code,
                  "heavy": sorted(h for h in heavy if h in sys.modules)}))
"""


def _imports_of(argv: list[str], heavy: tuple[str, ...] = HEAVY) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE, json.dumps(argv), json.dumps(heavy)],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ude_offboard.flight.simulated import fly_simulated

    log = tmp_path_factory.mktemp("cli_imports") / "flight.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 3.0, "log_path": str(log)},
                        "hover", seed=0, lockstep=True)
    assert res.passed, res.reason
    return log


def test_help_imports_no_command_code() -> None:
    r = _imports_of(["--help"])
    assert r == {"code": 0, "heavy": []}


def test_report_imports_neither_scipy_nor_matplotlib_nor_ray(flight_log: Path) -> None:
    r = _imports_of(["report", str(flight_log), "--quiet"])
    assert r == {"code": 0, "heavy": []}
    assert _imports_of(["report", "--help"]) == {"code": 0, "heavy": []}


def test_report_reads_a_log_without_the_link_or_the_writer(flight_log: Path) -> None:
    # The link's pymavlink and the runner are a fifth of the report's second
    # (link/__init__.py, flight/__init__.py and log/__init__.py import on first use).
    r = _imports_of(["report", str(flight_log), "--quiet"],
                    ("pymavlink", "ude_offboard.link.connection", "ude_offboard.flight.runner",
                     "ude_offboard.log.writer"))
    assert r["code"] == 0
    assert r["heavy"] == []


def test_a_command_that_needs_scipy_still_gets_it() -> None:
    # The probe can see an import: `analyze` is the linearized analysis (scipy.signal).
    r = _imports_of(["analyze", "--quiet"])
    assert r["code"] == 0 and "scipy" in r["heavy"]


def _commands(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_each_command_parses_and_helps_as_the_complete_parser_does() -> None:
    complete = _parser()
    argvs = {"experiment": ["experiment", "case1"], "report": ["report", "x.mcap"],
             "campaign": ["campaign", "x.toml"], "replay": ["replay", "x.mcap", "--rerun"],
             "export": ["export", "x.mcap", "--tlog", "x.tlog"], "import": ["import", "x.ulg"],
             "tune": ["tune", "mambo", "--output", "attitude"],
             "fly": ["fly", "--connect", "udpin:127.0.0.1:0"],
             "identify": ["identify", "--config", "mambo", "--connect", "udpin:127.0.0.1:0"]}
    for name, full in _commands(complete).items():
        # a fresh parser per command: only that command's arguments get built
        assert _commands(build_parser())[name].format_help() == full.format_help(), name
        argv = argvs.get(name, [name])
        assert vars(build_parser().parse_args(argv)) == vars(complete.parse_args(argv)), name
