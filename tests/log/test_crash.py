"""A SIGKILLed writer loses at most ~1 s of its log (docs/design.md §6); the rest is recovered.

FlightLogWriter's file is cut where the kill found it; the reader recovers its complete chunks.
BackgroundLogWriter's child outlives the killed process: it reads what was sent and finishes
the file, summary included, so only the calls not yet sent are lost (at most STATE_BATCH ticks
with the runner's state records, 64 frames without them), also when a process forked from the
killed one still holds copies of its descriptors.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from log_testkit import running

from ude_offboard.log import read_log
from ude_offboard.log.writer_process import STATE_BATCH

# The child logs a 200 Hz loop with the default flush policy and reports on stdout each tick it
# has finished writing. "full": 3 rx frames, state, 1 tx frame, 2 poses per tick (the runner);
# "frames": the frames only (flushed by write_frame's own, later, deadline). argv[4]: "sync"
# (FlightLogWriter), "background" (BackgroundLogWriter), "fork" (background, and a process
# forked from this one sleeps through the kill holding copies of the writer's descriptors).
_CHILD = textwrap.dedent(
    """
    import os, sys, time
    sys.path.insert(0, sys.argv[2])
    from log_testkit import Sender, companion_setpoint, vehicle_tick
    from ude_offboard.log import FlightLogWriter
    from ude_offboard.log.writer_process import BackgroundLogWriter

    vehicle, companion = Sender(1, 1), Sender(1, 191)
    writer = FlightLogWriter if sys.argv[4] == "sync" else BackgroundLogWriter
    with writer(sys.argv[1]) as log:
        if sys.argv[4] != "sync":
            print("writer", log.pid, flush=True)
        if sys.argv[4] == "fork":
            sleeper = os.fork()
            if sleeper == 0:
                time.sleep(60)
                os._exit(0)
            print("sleeper", sleeper, flush=True)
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
@pytest.mark.parametrize(("mode", "writer"), [("full", "sync"), ("frames", "sync"),
                                              ("full", "background"),
                                              ("frames", "background"), ("full", "fork")])
def test_sigkill_loses_at_most_about_one_second(tmp_path: Path, mode: str, writer: str) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), str(Path(__file__).parent), mode, writer],
        stdout=subprocess.PIPE,
        text=True,
    )
    pids: dict[str, int] = {}
    try:
        assert child.stdout is not None
        first_t = None
        last_k, last_t = -1, 0
        for line in child.stdout:
            word, value = line.split()
            if word in ("writer", "sleeper"):
                pids[word] = int(value)
                continue
            last_k, last_t = int(word), int(value)
            first_t = first_t or last_t
            if last_t - first_t >= 2_500_000_000 and last_k >= 100:
                break
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
        if child.stdout is not None:
            child.stdout.close()
    try:
        if "writer" in pids:  # the writer's child finishes the file on its own
            deadline = time.monotonic() + 10.0
            while running(pids["writer"]) and time.monotonic() < deadline:
                time.sleep(0.02)
            assert not running(pids["writer"]), "the writer process did not finish"
    finally:
        if "sleeper" in pids:
            os.kill(pids["sleeper"], signal.SIGKILL)
    assert last_k >= 100, "the child stopped early"
    c = read_log(path)
    # tick k's first frame is HIGHRES_IMU with time_usec = 5000 k: the ticks recovered
    imu = c.decoded("rx", "HIGHRES_IMU")
    ks = [m.value["time_usec"] // 5000 for m in imu]
    assert ks == list(range(len(ks))), "recovered ticks must be the contiguous start"
    newest = max(msgs[-1].log_time_ns for msgs in c.by_topic.values())
    if writer == "sync":
        assert c.truncated and c.expected_messages is None
        # the child had finished tick last_k at last_t; at most ~1 s before it may be lost
        assert last_t - newest <= 1_000_000_000, (last_k, ks[-1])
    else:
        # a finished file, with every batch sent: with states, a tick's frames and state go
        # with its state record, every STATE_BATCH-th one or one STATE_BATCH_S after the last
        # send (its poses with the next); frames alone go 64 at a time
        assert not c.truncated and c.expected_messages == c.recovered_messages
        lost = STATE_BATCH - 1 if mode == "full" else 16
        assert ks[-1] >= last_k - lost, (last_k, ks[-1])
        assert newest >= last_t - 100_000_000
    if mode == "full":
        assert [m.value["k"] for m in c.state()] == list(range(len(c.state())))
        assert len(c.state()) >= len(ks) - 1
    # every recovered frame is intact: it decodes from its exact bytes
    assert len(list(c.mavlink())) == len(c.frames("rx")) + len(c.frames("tx"))
