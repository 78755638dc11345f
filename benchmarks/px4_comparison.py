"""The simulated PX4 SIH quadrotor against the real one: PX4's own position controller
flying the paper's Lissajous, the same way it was measured on PX4 v1.16 SITL.

The vehicle: configs/px4_sih_quadx.toml's (1 kg SIH airframe, PX4 v1.16's loops onboard),
scenario px4_sih_lissajous (SIH's drag and angular damper, EKF-like estimate errors), the
PX4 stack's protocol, in lockstep over loopback UDP. The companion, a plain pymavlink
socket: SET_POSITION_TARGET_LOCAL_NED with position, velocity and acceleration (type_mask:
only the yaw rate ignored) at 50 Hz, one per ATTITUDE_QUATERNION (PX4's 50 Hz default on
the offboard link), timed by the vehicle's stamps. It streams the start point, switches to
OFFBOARD and arms on the ground, climbs to it and holds for `settle_s`, then flies
xi_r(t) = [sin 0.5 t, sin 0.25 t, -1] m (paper Cases II/III). RMSE per axis over
[`skip_s`, `skip_s` + 2 periods of the slower axis] of the Lissajous, against the estimate
the vehicle reports (LOCAL_POSITION_NED, asked at 50 Hz) and against the truth (the
vehicle's own state at the same ticks).

    python benchmarks/px4_comparison.py [--seed N]

`fly_px4_lissajous` is importable (it returns the samples and the RMSEs); `format_table`
prints rows of any controller beside the real-PX4 reference.
"""

from __future__ import annotations

import argparse
import math
import select
import socket
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.endpoint import SimVehicle
from sim_vehicle.vehicle import vehicle_from_config
from ude_offboard.config import scenario_path

# Measured on PX4 v1.16.0 SITL (SIH quadrotor), PX4's own position controller,
# SET_POSITION_TARGET_LOCAL_NED with position, velocity and acceleration at 50 Hz, the
# Lissajous at 1 m: RMSE against its estimate (docs/px4-compat.md §9, /PX4_COMPAT.md).
REAL_PX4_RMSE_MM = (240.0, 325.0, 118.0)
PVA_MASK = 0b1000_0000_0000  # POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE only
OFFBOARD_MAIN = 6
SLOW_PERIOD_S = 2.0 * math.pi / 0.25  # the y axis of the Lissajous


def lissajous(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                 tuple[float, float, float]]:
    """xi_r = [sin 0.5 t, sin 0.25 t, -1] m and its first two derivatives (NED)."""
    return ((math.sin(0.5 * t), math.sin(0.25 * t), -1.0),
            (0.5 * math.cos(0.5 * t), 0.25 * math.cos(0.25 * t), 0.0),
            (-0.25 * math.sin(0.5 * t), -0.0625 * math.sin(0.25 * t), 0.0))


@dataclass
class LissajousFlight:
    """Samples of one flight: mission time (s), reference and estimate / truth (NED m)."""

    t_est: list[float] = field(default_factory=list)
    err_est: list[tuple[float, float, float]] = field(default_factory=list)
    t_truth: list[float] = field(default_factory=list)
    err_truth: list[tuple[float, float, float]] = field(default_factory=list)
    window_s: tuple[float, float] = (0.0, 0.0)
    setpoints: int = 0
    wall_s: float = 0.0

    @staticmethod
    def _rmse(t: list[float], err: list[tuple[float, float, float]],
              window: tuple[float, float]) -> tuple[float, float, float]:
        tt, e = np.array(t), np.array(err)
        keep = (tt >= window[0]) & (tt <= window[1])
        r = np.sqrt(np.mean(np.square(e[keep]), axis=0)) * 1000.0
        return (float(r[0]), float(r[1]), float(r[2]))

    @property
    def rmse_vs_estimate_mm(self) -> tuple[float, float, float]:
        return self._rmse(self.t_est, self.err_est, self.window_s)

    @property
    def rmse_vs_truth_mm(self) -> tuple[float, float, float]:
        return self._rmse(self.t_truth, self.err_truth, self.window_s)


class _Link:
    """A pymavlink peer on a loopback socket (system 1, component 191)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, 1, 191)
        self.parser = mavlink2.MAVLink(None)
        self.addr: tuple[str, int] | None = None

    def recv(self, timeout_s: float) -> list:
        out: list = []
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        while ready:
            data, self.addr = self.sock.recvfrom(65535)
            out.extend(self.parser.parse_buffer(data) or [])
            ready, _, _ = select.select([self.sock], [], [], 0.0)
        return out

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        if self.addr is not None:
            self.sock.sendto(msg.pack(self.mav), self.addr)

    def command(self, cmd: int, *p: float) -> None:
        q = [*p, *([0.0] * (7 - len(p)))]
        self.send(mavlink2.MAVLink_command_long_message(1, 1, cmd, 0, *q))

    def close(self) -> None:
        self.sock.close()


def fly_px4_lissajous(seed: int = 0, settle_s: float = 8.0, skip_s: float = 5.0,
                      periods: float = 2.0, wall_timeout_s: float = 300.0) -> LissajousFlight:
    """(a): fly the Lissajous with the simulated flight stack's own position controller (see
    the module docstring); the RMSE window is [skip_s, skip_s + periods x 25.1 s]."""
    vehicle = vehicle_from_config("px4_sih_quadx")
    flight = LissajousFlight(window_s=(skip_s, skip_s + periods * SLOW_PERIOD_S))
    duration_s = flight.window_s[1] + 0.5
    link = _Link()
    sim = SimVehicle(f"udpout:127.0.0.1:{link.port}", scenario=scenario_path("px4_sih_lissajous"),
                     vehicle=vehicle, stack="px4", lockstep=True, lockstep_timeout_s=0.5,
                     seed=seed)
    wall0 = time.monotonic()
    t_start: float | None = None  # vehicle time the Lissajous starts
    armed = offboard = asked_rates = False
    armed_at: float | None = None
    last_cmd_t = -1.0
    try:
        sim.start()
        while time.monotonic() - wall0 < wall_timeout_s:
            for m in link.recv(1.0):
                kind = m.get_type()
                if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                    offboard = (m.custom_mode >> 16) & 0xFF == OFFBOARD_MAIN
                    armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
                elif kind == "LOCAL_POSITION_NED" and t_start is not None:
                    tm = m.time_boot_ms * 1e-3 - t_start
                    ref = lissajous(tm)[0]
                    flight.t_est.append(tm)
                    flight.err_est.append((ref[0] - m.x, ref[1] - m.y, ref[2] - m.z))
                elif kind == "ATTITUDE_QUATERNION":
                    t = m.time_boot_ms * 1e-3
                    if not asked_rates:  # LOCAL_POSITION_NED at 50 Hz, as PX4 accepted
                        link.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                                     mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)
                        asked_rates = True
                    if t - last_cmd_t >= 0.5 and t >= 0.5 and not (armed and offboard):
                        last_cmd_t = t
                        if not offboard:
                            link.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, OFFBOARD_MAIN, 0)
                        else:
                            link.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                    if armed and offboard and armed_at is None:
                        armed_at = t
                    if armed_at is not None and t_start is None and t - armed_at >= settle_s:
                        t_start = t
                    tm = 0.0 if t_start is None else t - t_start
                    if t_start is not None:
                        s = sim.snapshot()  # the vehicle waits for this tick's answer
                        ref = lissajous(tm)[0]
                        flight.t_truth.append(tm)
                        flight.err_truth.append(tuple(ref[i] - s.pos_ned_m[i]
                                                      for i in range(3)))  # type: ignore[arg-type]
                    p, v, a = lissajous(tm)
                    link.send(mavlink2.MAVLink_set_position_target_local_ned_message(
                        m.time_boot_ms, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, PVA_MASK,
                        *p, *v, *a, 0.0, 0.0))
                    flight.setpoints += 1
                    if tm >= duration_s:
                        flight.wall_s = time.monotonic() - wall0
                        return flight
            if sim.error is not None:
                raise RuntimeError(f"the simulated vehicle stopped: {sim.error!r}")
        raise TimeoutError(f"the flight did not finish within {wall_timeout_s:.0f} s of wall time")
    finally:
        sim.stop()
        link.close()


@dataclass(frozen=True)
class Row:
    """One line of the comparison table: RMSE x / y / z (mm) against `against`."""

    controller: str
    against: str
    rmse_mm: tuple[float, float, float]


def format_table(rows: list[Row]) -> str:
    lines = [f"{'controller':<48} {'against':<9} {'x mm':>6} {'y mm':>6} {'z mm':>6}"]
    for r in rows:
        x, y, z = r.rmse_mm
        lines.append(f"{r.controller:<48} {r.against:<9} {x:6.0f} {y:6.0f} {z:6.0f}")
    return "\n".join(lines)


def rows_for(flight: LissajousFlight, name: str) -> list[Row]:
    return [Row(name, "estimate", flight.rmse_vs_estimate_mm),
            Row(name, "truth", flight.rmse_vs_truth_mm)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    f = fly_px4_lissajous(seed=args.seed)
    w0, w1 = f.window_s
    print(f"PX4 SIH quadrotor, Lissajous [sin 0.5t, sin 0.25t, -1] m by "
          f"SET_POSITION_TARGET_LOCAL_NED (position+velocity+acceleration, 50 Hz); RMSE over "
          f"mission time {w0:.1f}-{w1:.1f} s; seed {args.seed}; lockstep, {f.setpoints} "
          f"setpoints, {f.wall_s:.1f} s wall")
    rows = rows_for(f, "sim_vehicle: PX4 v1.16 position controller")
    for preset in UDE_PRESETS:
        rows.append(Row(f"companion UDE, --output attitude, preset {preset}", "estimate",
                        fly_ude_lissajous(preset, args.seed)))
    rows.append(Row("real PX4 v1.16 SIH: its position controller", "estimate",
                    REAL_PX4_RMSE_MM))
    rows.append(Row("real PX4 v1.16 SIH: companion UDE, T_xi 0.3, k1=k2=3", "estimate",
                    REAL_PX4_UDE_HAND_RMSE_MM))
    print(format_table(rows))
    return 0


UDE_PRESETS = ("hand", "tuned_attitude")
REAL_PX4_UDE_HAND_RMSE_MM = (150.0, 360.0, 132.0)  # measured on real PX4 v1.16 SITL


def fly_ude_lissajous(preset: str, seed: int = 0) -> tuple[float, float, float]:
    """The companion's UDE through SET_ATTITUDE_TARGET on the same vehicle and scenario:
    RMSE (mm) against the estimate over the Lissajous at full rate (the report's window)."""
    import tempfile

    from ude_offboard.analysis.report import report_from_log
    from ude_offboard.flight.simulated import fly_simulated

    with tempfile.TemporaryDirectory() as tmp:
        log = f"{tmp}/ude.mcap"
        res = fly_simulated({"mission": "lissajous", "duration_s": 60.0, "output": "attitude",
                             "config_path": "px4_sih_quadx", "preset": preset,
                             "log_path": log}, "px4_sih_lissajous", seed=seed, lockstep=True)
        if not res.passed:
            raise SystemExit(f"the {preset} flight failed: {res.verdict}")
        rep = report_from_log(log)
    x, y, z = rep.rmse_pos_m
    return (x * 1e3, y * 1e3, z * 1e3)


if __name__ == "__main__":
    sys.exit(main())
