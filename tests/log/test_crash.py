"""A SIGKILLed writer loses at most ~1 s of its log (docs/design.md §6); the rest is recovered."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ude_offboard.log import read_log

# The child logs a 200 Hz loop with the default flush policy and reports on stdout each tick it
# has finished writing. "full": 3 rx frames, state, 1 tx frame, 2 poses per tick (the runner);
# "frames": the frames only (flushed by write_frame's own, later, deadline).
_CHILD = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, sys.argv[2])
    from log_testkit import Sender, companion_setpoint, vehicle_tick
    from ude_offboard.log import FlightLogWriter

    vehicle, companion = Sender(1, 1), Sender(1, 191)
    with FlightLogWriter(sys.argv[1]) as log:
        k = 0
        while True:
            t = time.time_ns()
            for frame, msg in vehicle_tick(vehicle, k):
                log.write_frame("rx", t, frame, msg)
            log.write_frame("tx", t, *companion_setpoint(companion, k))
            if sys.argv[3] == "full":
                log.write_state(t, {"k": k})
                log.write_pose(t, "actual", (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
                log.write_pose(t, "reference", (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
            print(k, t, flush=True)
            k += 1
            time.sleep(0.005)
    """
)


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")
@pytest.mark.parametrize("mode", ["full", "frames"])
def test_sigkill_loses_at_most_about_one_second(tmp_path: Path, mode: str) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), str(Path(__file__).parent), mode],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        first_t = None
        last_k, last_t = -1, 0
        for line in child.stdout:
            last_k, last_t = (int(x) for x in line.split())
            first_t = first_t or last_t
            if last_t - first_t >= 2_500_000_000 and last_k >= 100:
                break
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
        if child.stdout is not None:
            child.stdout.close()
    assert last_k >= 100, "the child stopped early"
    c = read_log(path)
    assert c.truncated and c.expected_messages is None
    # tick k's first frame is HIGHRES_IMU with time_usec = 5000 k: the ticks recovered
    imu = c.decoded("rx", "HIGHRES_IMU")
    ks = [m.value["time_usec"] // 5000 for m in imu]
    assert ks == list(range(len(ks))), "recovered ticks must be the contiguous start"
    newest = max(msgs[-1].log_time_ns for msgs in c.by_topic.values())
    # the child had finished tick last_k at last_t; at most ~1 s before it may be lost
    assert last_t - newest <= 1_000_000_000, (last_k, ks[-1])
    if mode == "full":
        assert [m.value["k"] for m in c.state()] == list(range(len(c.state())))
        assert len(c.state()) >= len(ks) - 1
    # every recovered frame is intact: it decodes from its exact bytes
    assert len(list(c.mavlink())) == len(c.frames("rx")) + len(c.frames("tx"))
