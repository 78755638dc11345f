"""How fast the simulated vehicle runs in lockstep with a trivial companion.

The companion answers every tick (the ATTITUDE_QUATERNION that ends it) with a level
SET_ATTITUDE_TARGET at hover thrust, doing nothing else, so the figure is the vehicle's own
cost: physics sub-steps (eqs (1)-(4) at 1 kHz), the autopilot, MAVLink packing and
parsing, and the UDP round trip. The vehicle runs either in this process (a thread, as the
runner and the tests use it) or in its own process (the `sim-vehicle` CLI).

    python benchmarks/sim_lockstep.py [--seconds S] [--scenario NAME ...]

Prints simulated seconds per wall second per configuration, the median of --repeat runs
(target: >= 20), and for the vehicle in this process the CPU time its thread spends per
control tick (time.thread_time in the thread: its work and its system calls, not the wait).
The machine's other load shows directly in the figures.
"""

from __future__ import annotations

import argparse
import select
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.endpoint import SimVehicle
from ude_offboard.config import bundled_params

ROOT = Path(__file__).resolve().parent.parent
TARGET = 20.0


def _tick_stamp(data: bytes) -> int | None:
    """time_boot_ms of the ATTITUDE_QUATERNION in a datagram of MAVLink 2 frames, if any."""
    i = 0
    while i + 12 <= len(data) and data[i] == 0xFD:
        n = data[i + 1]
        if data[i + 7] == 31 and data[i + 8] == 0 and data[i + 9] == 0:
            return struct.unpack_from("<I", data, i + 10)[0]
        i += 12 + n + (13 if data[i + 2] & 1 else 0)
    return None


def run_companion(sock: socket.socket, sim_seconds: float, timeout_s: float = 60.0
                  ) -> tuple[float, float]:
    """Answer ticks until `sim_seconds` of vehicle time passed; (sim s, wall s)."""
    v = bundled_params().vehicle
    hover = v.hover_thrust_n / v.thrust_max_n
    mav = mavlink2.MAVLink(None, 1, 191)
    first: tuple[int, float] | None = None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not select.select([sock], [], [], 1.0)[0]:
            continue
        data, addr = sock.recvfrom(65535)
        ms = _tick_stamp(data)
        if ms is None:
            continue
        now = time.perf_counter()
        if first is None:
            first = (ms, now)
        elif (ms - first[0]) * 1e-3 >= sim_seconds:
            return (ms - first[0]) * 1e-3, now - first[1]
        sock.sendto(mavlink2.MAVLink_set_attitude_target_message(
            ms, 1, 1, 7, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, hover).pack(mav), addr)
    raise TimeoutError("the vehicle stopped answering")


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


class _TimedVehicle(SimVehicle):
    """A SimVehicle that notes its thread's CPU time over its whole run."""

    cpu_s = 0.0

    def _run(self) -> None:
        t0 = time.thread_time()
        try:
            super()._run()
        finally:
            self.cpu_s = time.thread_time() - t0


def bench_inprocess(scenario: Path, sim_seconds: float) -> tuple[float, float, float | None]:
    """(sim s, wall s, the vehicle thread's CPU s per tick)."""
    with _socket() as sock:
        port = sock.getsockname()[1]
        sim = _TimedVehicle(f"udpout:127.0.0.1:{port}", scenario=scenario, lockstep=True,
                            lockstep_timeout_s=1.0)
        with sim:
            sim_s, wall_s = run_companion(sock, sim_seconds)
        return sim_s, wall_s, sim.cpu_s / max(1, sim.counters()["ticks"])


def bench_subprocess(scenario: Path, sim_seconds: float) -> tuple[float, float, float | None]:
    with _socket() as sock:
        port = sock.getsockname()[1]
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_vehicle", "--connect", f"udpout:127.0.0.1:{port}",
             "--scenario", str(scenario), "--lockstep", "--lockstep-timeout", "1.0",
             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
        try:
            return (*run_companion(sock, sim_seconds), None)
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    p.add_argument("--repeat", type=int, default=3, help="runs per row (the median is shown)")
    p.add_argument("--scenario", action="append", default=None,
                   help="scenario name in configs/scenarios (default: hover, hover_air, "
                        "case2_wind)")
    args = p.parse_args(argv)
    names = args.scenario or ["hover", "hover_air", "case2_wind"]
    rows = []
    for name in names:
        path = ROOT / "configs" / "scenarios" / f"{name}.toml"
        for where, fn in (("in-process", bench_inprocess), ("subprocess", bench_subprocess)):
            runs = sorted((fn(path, args.seconds) for _ in range(max(1, args.repeat))),
                          key=lambda r: r[0] / r[1])
            sim_s, wall_s, cpu = runs[len(runs) // 2]
            rows.append((name, where, sim_s, wall_s, sim_s / wall_s, cpu))
    print(f"{'scenario':<12} {'vehicle':<11} {'sim s':>7} {'wall s':>7} {'sim s/wall s':>13} "
          f"{'vehicle us/tick':>16}")
    for name, where, sim_s, wall_s, ratio, cpu in rows:
        us = "-" if cpu is None else f"{cpu * 1e6:.0f}"
        print(f"{name:<12} {where:<11} {sim_s:7.2f} {wall_s:7.2f} {ratio:13.1f} {us:>16}")
    worst = min(r[4] for r in rows)
    print(f"lockstep, 200 Hz control, 1 kHz physics; target >= {TARGET:.0f}: "
          f"{'met' if worst >= TARGET else 'NOT met'} (worst {worst:.1f})")
    return 0 if worst >= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
