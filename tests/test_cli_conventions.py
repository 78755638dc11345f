"""The command line's conventions (docs/design.md §7.1): help on every argument, --json,
--quiet, progress on a terminal only, and mission time in what the flight commands print."""

from __future__ import annotations

import argparse
import json
import os
import pty
import re
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ude_offboard import __version__
from ude_offboard.analysis.experiments import case2_metrics
from ude_offboard.analysis.report import report_from_log
from ude_offboard.cli import _parser, main
from ude_offboard.cli.display import Display, FlightView
from ude_offboard.flight.runner import StatusLine
from ude_offboard.flight.spec import FlightSpec
from ude_offboard.log import read_log

BAR = "\u2501"  # rich's bar segment
ESC = "\x1b"


def _cli() -> list[str]:
    exe = shutil.which("ude-offboard")
    return [exe] if exe else [sys.executable, "-m", "ude_offboard.cli"]


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _in_pty(argv: list[str], cwd: Path, timeout_s: float = 240.0) -> tuple[int, str]:
    """Run a command with stdout and stderr on a pseudo-terminal; its exit code and output."""
    master, slave = pty.openpty()
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "120", "LINES": "40"}
    proc = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.DEVNULL, stdout=slave,
                            stderr=slave, env=env, close_fds=True)
    os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
        rc = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    return rc, b"".join(chunks).decode("utf-8", "replace")


# -- help --------------------------------------------------------------------------------
def test_every_argument_of_every_command_has_help() -> None:
    p = _parser()
    missing = []
    for name, sp in {"": p, **_subparsers(p)}.items():
        for a in sp._actions:
            if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            if not a.help or a.help == argparse.SUPPRESS or not a.help.strip():
                missing.append(f"{name} {a.option_strings or a.dest}")
    assert missing == []
    # Every command takes --quiet; the flight commands and the ones with figures --json.
    for name, sp in _subparsers(p).items():
        opts = {o for a in sp._actions for o in a.option_strings}
        assert "--quiet" in opts, name
    for name in ("demo", "fly", "report", "analyze", "experiment"):
        assert "--json" in {o for a in _subparsers(p)[name]._actions for o in a.option_strings}


def test_numeric_defaults_are_the_ones_the_help_states() -> None:
    p = _parser()
    for name, sp in _subparsers(p).items():
        for a in sp._actions:
            d = a.default
            if isinstance(d, bool) or not isinstance(d, (int, float)):
                continue
            assert a.help and re.search(rf"default:? {re.escape(format(d, 'g'))}\b", a.help), \
                f"{name} {a.option_strings}: default {d!r}, help {a.help!r}"
    # --duration: the help's figure is what a flight without the option flies.
    demo = _subparsers(p)["demo"]
    dur = next(a for a in demo._actions if "--duration" in a.option_strings)
    stated = float(re.search(r"default ([0-9.]+)", dur.help).group(1))
    assert stated == FlightSpec(connect="").duration_s == p.parse_args(["demo"]).duration


@pytest.mark.parametrize("argv", [["demo"], ["analyze"], ["tune", "mambo", "--output",
                                                          "attitude"]])
def test_an_unknown_preset_is_named_as_given(argv: list[str], capsys) -> None:
    assert main([*argv, "--preset", "nope"]) == 2
    out = capsys.readouterr()
    assert "'nope'" in out.err and "none" not in out.err.lower()
    assert out.out == ""  # nothing said about a flight that cannot start


def test_analyze_explains_its_columns() -> None:
    help_text = _subparsers(_parser())["analyze"].format_help()
    for s in ("PM act", "PM cmd", "w_c", "rad/s", "torque", "theta_r"):
        assert s in help_text


# -- --json ------------------------------------------------------------------------------
def _actuator_rows(text: str) -> dict[tuple[str, str], list[str]]:
    rows, model = {}, None
    for ln in text.splitlines():
        m = re.match(r"\[(\w+)\]", ln)
        if m:
            model = m.group(1)
        elif model and re.match(r"(x|y|z|yaw)\s+(yes|NO)\s", ln):
            f = ln.split()
            rows[(model, f[0])] = f[1:5]
    return rows


def test_analyze_json_has_the_table_figures(capsys) -> None:
    assert main(["analyze", "--preset", "paper"]) == 1
    text = capsys.readouterr().out
    assert "PM act  phase margin, deg" in text  # the legend under the table
    assert main(["analyze", "--preset", "paper", "--json"]) == 1  # exit code unchanged
    doc = json.loads(capsys.readouterr().out)
    assert doc["version"] == __version__ and doc["command"] == "analyze"
    assert doc["meets"] is False and doc["preset"] == "paper"
    rows = _actuator_rows(text)
    assert len(rows) == 8
    for m in doc["models"]:
        for a in m["axes"]:
            stable, pm_a, pm_c, wc = rows[(m["name"], a["axis"])]
            assert (stable == "yes") == a["stable"]
            for shown, value in ((pm_a, a["pm_actuator_deg"]), (pm_c, a["pm_command_deg"])):
                assert shown == "-" if value is None else float(shown) == round(value, 1)
            assert float(wc) == pytest.approx(a["crossover_rad_s"], rel=5e-3)


@pytest.fixture(scope="module")
def hover_json(tmp_path_factory: pytest.TempPathFactory
               ) -> tuple[Path, subprocess.CompletedProcess]:
    tmp = tmp_path_factory.mktemp("hover_json")
    log = tmp / "hover.mcap"
    p = subprocess.run([*_cli(), "demo", "--mission", "hover", "--duration", "3", "--log",
                        str(log), "--json", "--quiet"], cwd=tmp, capture_output=True,
                       text=True, timeout=300)
    return log, p


def test_demo_json_is_one_object_with_the_logs_figures(hover_json, capsys) -> None:
    log, p = hover_json
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stderr == ""  # --quiet: no messages, no progress
    doc = json.loads(p.stdout)  # the whole of stdout is one object
    assert doc["version"] == __version__ and doc["command"] == "demo"
    assert doc["log"] == str(log) and doc["flight"]["reason"] == "mission complete"
    assert doc["flight"]["passed"] is True and doc["verdict"]["verdict"] == "passed"
    rep = report_from_log(str(log))
    assert doc["samples"] == rep.samples > 0
    assert doc["rmse_pos_m"] == pytest.approx(list(rep.rmse_pos_m), rel=1e-12)
    assert doc["flight"]["active_steps"] == sum(
        1 for r in read_log(str(log)).state_records() if r["active"])
    # `report --json` of the same log: the same keys for the same figures.
    assert main(["report", str(log), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["version"] == __version__ and again["command"] == "report"
    for k in ("window_s", "samples", "rmse_pos_m", "rmse_att_vs_qm_deg", "verdict"):
        assert again[k] == doc[k], k


def test_fly_json_without_a_vehicle_keeps_its_exit_code(tmp_path: Path) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = subprocess.run([*_cli(), "fly", "--connect", f"udpin:127.0.0.1:{port}",
                        "--setup-timeout", "1", "--json"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 3
    doc = json.loads(p.stdout)
    assert doc["version"] == __version__ and "no vehicle heard" in doc["flight"]["reason"]
    assert "link error" in p.stderr


# -- --quiet, progress, the time base ----------------------------------------------------
@pytest.fixture(scope="module")
def lissajous_piped(tmp_path_factory: pytest.TempPathFactory
                    ) -> tuple[Path, subprocess.CompletedProcess]:
    tmp = tmp_path_factory.mktemp("lissajous")
    log = tmp / "l.mcap"
    p = subprocess.run([*_cli(), "demo", "--duration", "20", "--log", str(log)], cwd=tmp,
                       capture_output=True, text=True, timeout=300)
    return log, p


def test_in_a_pipe_there_is_no_progress(lissajous_piped) -> None:
    _, p = lissajous_piped
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert p.stderr == ""
    assert ESC not in p.stdout and "\r" not in p.stdout and BAR not in p.stdout
    lines = p.stdout.splitlines()
    # The default: what is flown, how it ended, the table; no event stream.
    assert lines[0].startswith("demo: lissajous mission")
    assert any(ln.startswith("flight finished: mission complete") for ln in lines)
    assert not any("[state]" in ln for ln in lines)
    assert "Tracking (Table II metrics)" in p.stdout


def test_demo_window_is_the_mission_time_window_of_the_experiment(lissajous_piped) -> None:
    log, p = lissajous_piped
    m = re.search(r"window ([0-9.]+)-([0-9.]+) s", p.stdout)
    assert m, p.stdout
    # What `experiment case2` reports for this flight (the same code, on the same log).
    expected = case2_metrics(read_log(str(log)).state_records())["window_mission_s"]
    assert [float(m.group(1)), float(m.group(2))] == pytest.approx(expected, abs=0.006)


def test_quiet_prints_the_table_alone(tmp_path: Path) -> None:
    p = subprocess.run([*_cli(), "demo", "--mission", "hover", "--duration", "2", "--quiet"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stderr == ""
    assert p.stdout.startswith("Tracking (Table II metrics)")


def test_verbose_shows_the_event_stream_in_mission_time(tmp_path: Path) -> None:
    p = subprocess.run([*_cli(), "demo", "--mission", "hover", "--duration", "2", "-v"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    events = [ln for ln in p.stdout.splitlines() if "] " in ln and "(vehicle" in ln]
    active = next(ln for ln in events if "-> ACTIVE" in ln)
    # ACTIVE is mission time 0; the set-up before it has no mission time yet.
    assert re.match(r"\s+0\.00 s \(vehicle\s+[0-9.]+ s\)", active), active
    assert re.match(r"\s+- s \(vehicle", events[0]), events[0]
    assert any("[verdict] verdict: passed" in ln for ln in events)


def test_on_a_terminal_a_flight_shows_a_progress_bar(tmp_path: Path) -> None:
    rc, out = _in_pty([*_cli(), "demo", "--mission", "hover", "--duration", "3"], tmp_path)
    assert rc == 0, out[-2000:]
    assert BAR in out and "ETA" in out and "demo hover" in out
    assert re.search(r"\d+\.\d/\d+ s", out)  # mission seconds against the plan
    assert "Tracking (Table II metrics)" in out


def test_the_flight_view_draws_only_on_a_terminal(monkeypatch) -> None:
    line = StatusLine("  12.00 s (vehicle 15.00 s)  stage hover", event="", t_s=15.0,
                      t_mission_s=12.0, plan_s=24.0, stage="hover", error_m=0.004)
    event = StatusLine("  12.00 s (vehicle 15.00 s)  [mode] x", event="mode", t_s=15.0,
                       t_mission_s=12.0, plan_s=24.0, stage="hover")
    landing = StatusLine("  26.50 s (vehicle 29.50 s)  STOPPING", event="", t_s=29.5,
                         t_mission_s=26.5, plan_s=24.0, stage="STOPPING")
    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "w", closefd=False) as tty:
            monkeypatch.setenv("TERM", "xterm")
            monkeypatch.setattr(sys, "stderr", tty)
            monkeypatch.setattr(sys, "stdout", tty)
            d = Display(verbose=True)
            assert d.live
            with d.bars() as bars:
                view = FlightView(d, bars, "flight")
                view(line)
                view(event)
                bars._p.refresh()  # type: ignore[union-attr]
                first = os.read(master, 65536).decode("utf-8", "replace")
                view(landing)  # the landing after the mission: the bar does not read past it
                bars._p.refresh()  # type: ignore[union-attr]
            tty.flush()
        out = first + os.read(master, 65536).decode("utf-8", "replace")
    finally:
        os.close(master)
        os.close(slave)
    assert BAR in out and "12.0/24 s" in out and "|e| 4.0 mm" in out
    assert "24.0/24 s" in out and "STOPPING" in out and "26.5/24" not in out
    assert "[mode] x" in out  # --verbose: the event above the bar
    assert not Display(quiet=True).live
