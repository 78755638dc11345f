"""Cost of logging one 200 Hz control tick to MCAP (docs/design.md §6).

One tick = 4 received frames (HIGHRES_IMU, LOCAL_POSITION_NED, ATTITUDE_QUATERNION and a
slower-rate frame: ATTITUDE_TARGET), 1 sent frame (SET_ATTITUDE_TARGET), one /ude/state record
(~40 values, as the runner logs for the UDE cascade, paper eqs 5-31) and the actual and
reference poses. Prints, per compression: microseconds per tick (mean, p99, max: the max is a
tick that closed a chunk, every 0.5 s), the p99 of the part a runner's receive path pays (the 4
rx frames: chunk flushes are kept out of it), megabytes per minute of flight at 200 Hz, and
the seconds read_log takes per minute of flight.

    python benchmarks/log_write.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ude_offboard.log import FlightLogWriter, read_log

RATE_HZ = 200


def _frames(mav: mavlink.MAVLink, k: int) -> tuple[list[tuple[bytes, object]], tuple]:
    t_ms = k * 5
    t_us = k * 5000
    s = math.sin(0.5 * k / RATE_HZ)
    rx_msgs = [
        mav.highres_imu_encode(
            t_us, 0.1 * s, 0.2, -9.81, 0.01, 0.02 * s, 0.03, 0, 0, 0, 1013.0, 0, 0, 20.0, 0x1FFF
        ),
        mav.local_position_ned_encode(t_ms, s, 0.5 * s, -1.0, 0.1, 0.2 * s, 0.0),
        mav.attitude_quaternion_encode(
            t_ms, math.cos(0.1 * s), 0.0, 0.0, math.sin(0.1 * s), 0.01, 0.02, 0.03, [0.0] * 4
        ),
        mav.attitude_target_encode(t_ms, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5),
    ]
    out = []
    for m in rx_msgs:
        out.append((m.pack(mav), m))
    tx = mav.set_attitude_target_encode(t_ms, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, 0.3, 0.55)
    return out, (tx.pack(mav), tx)


def _state(k: int) -> dict[str, object]:
    s = math.sin(0.5 * k / RATE_HZ)
    v3 = [0.001 * s, -0.002 * s, 0.0005]
    return {
        "t_s": k / RATE_HZ,
        "stage": 2,
        "stage_name": "track",
        "pos_err_ned_m": v3,
        "vel_err_ned_m_s": v3,
        "F_xi_ned_n": [0.01, 0.02, 0.63],
        "d_hat_pos_n": v3,
        "q_r_wxyz": [1.0, 0.0, 0.0, s * 0.01],
        "q_m_wxyz": [1.0, 0.0, 0.0, s * 0.01],
        "omega_m_frd_rad_s": v3,
        "domega_m_frd_rad_s2": v3,
        "q_e_wxyz": [1.0, 0.0, 0.0, 0.0],
        "d_hat_att_nm": v3,
        "thrust_n": 0.63,
        "torque_frd_nm": v3,
        "saturated": False,
        "tilt_limited": False,
        "latency_us": 180.0 + 10 * s,
        "valid": True,
    }


def bench(compression: str, seconds: float) -> dict[str, float]:
    ticks = int(seconds * RATE_HZ)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    pre = [_frames(mav, k) for k in range(ticks)]
    states = [_state(k) for k in range(ticks)]
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.mcap")
        t0_ns = time.time_ns()
        durations = []
        rx_durations = []
        with FlightLogWriter(path, {"run": {"argv": "bench"}}, compression=compression) as log:
            for k in range(ticks):
                rx, (tx_bytes, tx_msg) = pre[k]
                t_ns = t0_ns + k * 5_000_000
                start = time.perf_counter_ns()
                for frame, msg in rx:
                    log.write_frame("rx", t_ns, frame, msg)
                rx_durations.append(time.perf_counter_ns() - start)
                log.write_state(t_ns + 100_000, states[k])
                log.write_frame("tx", t_ns + 200_000, tx_bytes, tx_msg)
                log.write_pose(t_ns, "actual", (0.1, 0.2, -1.0), (1.0, 0.0, 0.0, 0.0))
                log.write_pose(t_ns, "reference", (0.1, 0.2, -1.0), (1.0, 0.0, 0.0, 0.0))
                durations.append(time.perf_counter_ns() - start)
        size = os.path.getsize(path)
        start = time.perf_counter()
        contents = read_log(path)
        read_s = time.perf_counter() - start
        assert not contents.truncated
    us = [d / 1000 for d in durations]
    rx_us = [d / 1000 for d in rx_durations]
    return {
        "mean": statistics.fmean(us),
        "p99": statistics.quantiles(us, n=100)[98],
        "max": max(us),
        "rx_p99": statistics.quantiles(rx_us, n=100)[98],
        "mb_min": size / 1e6 * (60.0 / seconds),
        "read_s_min": read_s / seconds * 60.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated flight length")
    args = parser.parse_args()
    print(f"{args.seconds:g} s of 200 Hz ticks (4 rx + 1 tx frames, state, 2 poses per tick)")
    print(
        "| compression | us/tick mean | p99 | max | rx frames p99 us | MB/min "
        "| read_log s per flight-min |"
    )
    print("|---|---|---|---|---|---|---|")
    for compression in ("zstd", "lz4", "none"):
        r = bench(compression, args.seconds)
        print(
            f"| {compression} | {r['mean']:.0f} | {r['p99']:.0f} | {r['max']:.0f} "
            f"| {r['rx_p99']:.0f} | {r['mb_min']:.2f} | {r['read_s_min']:.2f} |"
        )


if __name__ == "__main__":
    main()
