"""`ude-offboard demo` as a user runs it: a subprocess, default arguments, a fresh folder."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from ude_offboard.config import bundled_config
from ude_offboard.log import read_log


def _cli() -> list[str]:
    exe = shutil.which("ude-offboard")
    return [exe] if exe else [sys.executable, "-m", "ude_offboard.cli"]


def test_demo_exits_0_and_prints_the_table(tmp_path: Path) -> None:
    p = subprocess.run([*_cli(), "demo"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    out = p.stdout
    assert "Tracking (Table II metrics)" in out
    assert "position RMSE (m)" in out and "attitude RMSE vs q_m (deg)" in out
    row = next(ln for ln in out.splitlines() if ln.startswith("position RMSE (m)"))
    rmse = [float(x) for x in row.split()[-3:]]
    assert all(0.0 < v < 0.01 for v in rmse)
    log = tmp_path / "demo.mcap"
    contents = read_log(str(log))
    assert not contents.truncated and contents.summary["/ude/state"] > 60 * 200


def test_cli_errors_map_to_exit_codes(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    # The bundled config with one bad value (a partial config is an error of its own).
    bad.write_text(bundled_config().read_text().replace("mass_kg = 0.063", "mass_kg = -1"))
    p = subprocess.run([*_cli(), "analyze", str(bad)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and "vehicle.mass_kg" in p.stderr
    partial = tmp_path / "partial.toml"
    partial.write_text("[vehicle]\nmass_kg = 1.0\n[presets.default]\n")
    p = subprocess.run([*_cli(), "analyze", str(partial)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and "missing" in p.stderr and "vehicle." in p.stderr
    p = subprocess.run([*_cli(), "fly", "--connect", "nonsense:1:2", "--duration", "1"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 3 and "link error" in p.stderr
    p = subprocess.run([*_cli(), "report", str(bad)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 1 and "log error" in p.stderr
    p = subprocess.run([*_cli(), "demo", "--duration", "-3"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and "duration" in p.stderr


def test_analyze_passes_default_and_fails_paper() -> None:
    ok = subprocess.run([*_cli(), "analyze", "--preset", "default"], capture_output=True,
                        text=True, timeout=120)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    bad = subprocess.run([*_cli(), "analyze", "--preset", "paper"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 1
    x_row = next(ln for ln in bad.stdout.splitlines() if ln.startswith("x "))
    assert "NO" in x_row


def test_fly_without_a_vehicle_is_a_link_error(tmp_path: Path) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "none.mcap"
    p = subprocess.run([*_cli(), "fly", "--connect", f"udpin:127.0.0.1:{port}",
                        "--setup-timeout", "1.5", "--log", str(log)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 3, p.stdout + p.stderr
    # A link error, as the other link errors: on stderr, with nothing on stdout.
    assert "link error: no vehicle heard" in p.stderr and p.stdout == ""


def test_bad_inputs_are_usage_errors_and_leave_logs_alone(tmp_path: Path) -> None:
    old = tmp_path / "demo.mcap"
    old.write_bytes(b"an earlier flight")
    traj = tmp_path / "t.csv"
    traj.write_bytes(b"\xff\xfe\x00garbage")
    p = subprocess.run([*_cli(), "demo", "--mission", "trajectory", "--trajectory", str(traj),
                        "--log", str(old)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "trajectory" in p.stderr
    assert old.read_bytes() == b"an earlier flight"
    p = subprocess.run([*_cli(), "report", str(old), "--window", "5", "1"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--window" in p.stderr
