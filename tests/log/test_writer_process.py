"""BackgroundLogWriter (log/writer_process.py, docs/design.md §6): the same calls make the same
file as FlightLogWriter, byte for byte; the child's errors reach the caller as LogErrors; no
process is left behind."""

from __future__ import annotations

import copy
import enum
import math
import os
import signal
import time
from pathlib import Path
from typing import Any

import pytest
from log_testkit import T0_NS, Sender, companion_setpoint, running, vehicle_tick
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ude_offboard.errors import LogError
from ude_offboard.log import FlightLogWriter, read_log, writer_zygote
from ude_offboard.log import writer_process as wp
from ude_offboard.log.foxglove import LogLevel
from ude_offboard.log.writer_process import BackgroundLogWriter

pytestmark = pytest.mark.skipif(not wp.SUPPORTED, reason="needs fork and Unix sockets")


class Kind(enum.StrEnum):  # as the session's EventKind and the cascade's modes
    STAGE = "stage"
    TRACK = "track"


class Clock:
    """A wall clock the script sets between calls (the same readings for both writers)."""

    def __init__(self) -> None:
        self.t = 0

    def __call__(self) -> int:
        return self.t


def _script(log: Any, clock: Clock, ticks: int) -> None:
    """Every kind of call, as a flight makes them, with the odd cases among them."""
    vehicle, companion = Sender(1, 1), Sender(1, 191)
    for k in range(ticks):
        clock.t = k * 3_000_000  # 3 ms of wall time a tick: chunks closed on either clock
        t = T0_NS + k * 5_000_000
        for frame, msg in vehicle_tick(vehicle, k):
            # the test kit's messages are the encoded ones: their floats are the caller's,
            # not the float32 the frame carries, and the log keeps the caller's
            log.write_frame("rx", t, frame, msg)
        if k % 7 == 0:
            log.write_frame("rx", t + 10, frame)  # no message: the writer decodes it
        if k % 11 == 0:
            log.write_frame("rx", t + 20, b"\xfd\x01junk")  # does not decode: raw only
            log.write_frame("rx", t + 30, b"\x00", mavlink.MAVLink_bad_data(b"\x00", "bad"))
        state = {"k": k, "mode": Kind.TRACK, "err": [0.001 * k, math.nan, -0.5],
                 "t_mission_s": None if k < 5 else (k - 5) * 0.005, "ok": k % 2 == 0,
                 "controller": {"q": [1.0, 0.0, 0.0, math.inf * (k % 3 == 0 or 0)],
                                "hybrid_jumps": k // 10}}
        log.write_state(t + 1000, state, publish_time_ns=k * 5_000_000)
        state["k"] = -1  # the caller's record, changed after the call: the log has k
        log.write_frame("tx", t + 2000, *companion_setpoint(companion, k))
        pos = [0.01 * k, -0.02 * k, -1.0]
        log.write_pose(t, "actual", pos, (1.0, 0.0, 0.0, 0.0))
        pos[0] = 99.0  # likewise
        log.write_pose(t, "reference", (0.0, 0.1 * k, -1.0), (0.9, 0.1, 0.0, 0.0))
        if k == 3:
            log.write_path(t, [((0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0)),
                               ((1.0, 0.5, -1.0), (0.7, 0.0, 0.0, 0.7))])
        if k % 60 == 10:
            log.write_event(t, Kind.STAGE, f"stage {k}", level=LogLevel.WARNING, t_s=k * 0.005)
    log.write_json_metadata("verdict", {"passed": True, "why": Kind.TRACK, "n": [1, 2.5]})


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_the_same_calls_write_the_same_bytes(tmp_path: Path, compression: str) -> None:
    files = {}
    for name, writer in (("sync", FlightLogWriter), ("background", BackgroundLogWriter)):
        clock = Clock()
        path = files[name] = tmp_path / f"{name}.mcap"
        log = writer(path, {"run": {"argv": "test", Kind.STAGE: Kind.TRACK}},
                     json_metadata={"config": {"gains": [1.0, 2.0], "mode": Kind.TRACK}},
                     flush_interval_s=0.05, compression=compression, clock_ns=clock)
        _script(log, clock, 400)
        log.close()
        assert log.message_count > 400 * 9
    assert files["sync"].read_bytes() == files["background"].read_bytes()
    c = read_log(files["background"])
    assert not c.truncated and c.expected_messages == c.recovered_messages
    assert [m.value["k"] for m in c.state()] == list(range(400))
    assert c.messages("/pose/actual")[0].value["pose"]["position"]["x"] == 0.0
    assert c.metadata_json("verdict") == {"passed": True, "why": "track", "n": [1, 2.5]}


def test_a_lockstep_flight_s_calls_write_the_same_bytes(tmp_path: Path, monkeypatch) -> None:
    """The runner's own calls (telemetry the link decoded, setpoints it packed), recorded
    from a flight with FlightLogWriter and made again to a BackgroundLogWriter."""
    from ude_offboard.flight.simulated import fly_simulated

    calls: list[tuple[str, tuple, dict]] = []

    class Recording(FlightLogWriter):
        def __getattribute__(self, name: str) -> Any:
            value = super().__getattribute__(name)
            if name in ("write_frame", "write_state", "write_event", "write_path",
                        "write_pose", "write_json_metadata", "flush"):
                def record(*args: Any, **kwargs: Any) -> Any:
                    calls.append((name, copy.deepcopy(args), copy.deepcopy(kwargs)))
                    return value(*args, **kwargs)
                return record
            return value

    opened: list[dict] = []

    def open_recording(path: str, metadata: Any = None, **options: Any) -> FlightLogWriter:
        opened.append(options)
        return Recording(path, metadata, clock_ns=lambda: 0, **options)

    monkeypatch.setattr(wp, "open_log_writer", open_recording)
    flown = tmp_path / "flown.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 2.0, "output": "actuator",
                         "log_path": str(flown)}, "hover", lockstep=True)
    assert res.passed, res.reason
    assert len(opened) == 1 and {n for n, _, _ in calls} >= {
        "write_frame", "write_state", "write_pose", "write_event", "write_json_metadata",
        "flush"}
    again = tmp_path / "again.mcap"
    with BackgroundLogWriter(again, clock_ns=lambda: 0, **opened[0]) as log:
        for name, args, kwargs in calls:
            getattr(log, name)(*args, **kwargs)
    assert again.read_bytes() == flown.read_bytes()


def test_a_flight_logs_each_received_message_as_the_link_decoded_it(tmp_path: Path,
                                                                    monkeypatch) -> None:
    """The runner writes received frames without their messages (the child decodes them, off
    the control thread): the decoded rx topics hold what the link's messages would give, with
    their times."""
    from ude_offboard.flight import runner
    from ude_offboard.flight.simulated import fly_simulated
    from ude_offboard.log import schemas
    from ude_offboard.log.writer import _vehicle_time_ns

    seen: list[tuple[bytes, str, bytes, int]] = []  # frame, name, JSON, publish time
    on_frame = runner.Runner._on_frame

    def spy(self: Any, direction: str, t_ns: int, raw: bytes, msg: Any) -> None:
        if direction == "rx" and msg is not None:
            vehicle_ns = _vehicle_time_ns(msg)
            seen.append((raw, msg.get_type(),
                         schemas.encode_json(schemas.mavlink_to_json_obj(msg)),
                         t_ns if vehicle_ns is None else vehicle_ns))
        on_frame(self, direction, t_ns, raw, msg)

    monkeypatch.setattr(runner.Runner, "_on_frame", spy)
    path = tmp_path / "rx.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 2.0, "output": "actuator",
                         "log_path": str(path)}, "hover", lockstep=True)
    assert res.passed, res.reason
    c = read_log(path)
    raw = [m.data for m in c.frames("rx")]
    logged = seen[:len(raw)]  # those after the flight's end are not logged
    assert len(raw) > 1000 and raw == [r for r, _, _, _ in logged]
    for name in {n for _, n, _, _ in logged}:
        msgs = c.decoded("rx", name)
        assert [(m.data, m.publish_time_ns) for m in msgs] == [
            (payload, pub) for _, n, payload, pub in logged if n == name], name


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="procfs")
def test_a_flight_logs_in_the_background_and_leaves_no_process(tmp_path: Path) -> None:
    from ude_offboard.flight.simulated import fly_simulated

    log = tmp_path / "hover.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 2.0, "output": "actuator",
                         "log_path": str(log)}, "hover", lockstep=True)
    assert res.passed, res.reason
    c = read_log(log)
    assert not c.truncated and c.expected_messages == c.recovered_messages
    assert len(c.state()) > 400
    assert writer_zygote._zygote is not None  # the runner's writer was a background one
    zygote = writer_zygote._zygote[0].pid
    with open(f"/proc/{zygote}/task/{zygote}/children") as f:
        assert f.read().split() == []  # its child has ended: close() waited for it


def test_close_joins_the_child_and_shutdown_stops_the_zygote(tmp_path: Path) -> None:
    log = BackgroundLogWriter(tmp_path / "a.mcap")
    pid = log.pid
    assert pid is not None and running(pid)
    log.write_state(T0_NS, {"x": 1})
    log.close()
    assert not running(pid)
    assert writer_zygote._zygote is not None
    zygote = writer_zygote._zygote[0]
    writer_zygote.shutdown()
    assert zygote.returncode is not None and writer_zygote._zygote is None
    with BackgroundLogWriter(tmp_path / "b.mcap") as log:  # a new zygote
        log.write_state(T0_NS, {"x": 2})
    assert [m.value["x"] for m in read_log(tmp_path / "b.mcap").state()] == [2]


def test_shutdown_closes_writers_left_open(tmp_path: Path) -> None:
    log = BackgroundLogWriter(tmp_path / "open.mcap")
    log.write_state(T0_NS, {"x": 1})
    pid = log.pid
    writer_zygote.shutdown()  # what runs at exit
    assert log.closed and pid is not None and not running(pid)
    assert not read_log(tmp_path / "open.mcap").truncated


def test_arguments_are_checked_at_the_call_as_by_flightlogwriter(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="metadata 'run'"):
        BackgroundLogWriter(tmp_path / "a.mcap", {"run": {"argv": 3}})  # type: ignore[dict-item]
    with pytest.raises(LogError, match="compression"):
        BackgroundLogWriter(tmp_path / "b.mcap", compression="bz2")
    with pytest.raises(LogError, match="dialect"):
        BackgroundLogWriter(tmp_path / "b.mcap", dialect="no_such_dialect")
    with pytest.raises(LogError, match="finite JSON-able"):
        BackgroundLogWriter(tmp_path / "b.mcap", json_metadata={"x": math.nan})
    with pytest.raises(LogError, match="cannot create"):
        BackgroundLogWriter(tmp_path / "missing-dir" / "c.mcap")
    log = BackgroundLogWriter(tmp_path / "d.mcap")
    with pytest.raises(LogError, match="direction"):
        log.write_frame("up", T0_NS, b"")  # type: ignore[arg-type]
    with pytest.raises(LogError, match="JSON-able"):
        log.write_state(T0_NS, {"x": object()})
    with pytest.raises(LogError, match="int nanoseconds"):
        log.write_state(1.5, {"x": 1})  # type: ignore[arg-type]
    with pytest.raises(LogError, match="int nanoseconds"):
        log.write_frame("rx", -1, b"")
    with pytest.raises(LogError, match="pose"):
        log.write_pose(T0_NS, "planned", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))  # type: ignore[arg-type]
    log.close()
    log.close()  # idempotent
    assert log.closed
    with pytest.raises(LogError, match="closed"):
        log.write_state(T0_NS, {"x": 1})
    assert not read_log(tmp_path / "d.mcap").truncated


def test_an_error_in_the_child_is_raised_at_the_next_batch(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    log = BackgroundLogWriter(path)
    log.write_state(T0_NS, {"k": 0})
    log.write_pose(T0_NS, "actual", (1j, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))  # type: ignore[arg-type]
    log.write_pose(T0_NS, "reference", (0.0,), (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(LogError, match=r"JSON-able|IndexError") as raised:
        log.write_state(T0_NS + 1, {"k": 1})
        log.flush()  # waits for the child: its report is in by then
    assert "1 more" in str(raised.value)
    log.write_state(T0_NS + 2, {"k": 2})  # the writer goes on
    log.close()  # raised already: nothing new
    c = read_log(path)
    assert not c.truncated
    assert [m.value["k"] for m in c.state()] == [0, 1, 2]
    assert c.messages("/pose/actual") == [] and c.messages("/pose/reference") == []


def test_a_value_that_cannot_reach_the_child_costs_only_its_record(tmp_path: Path) -> None:
    path = tmp_path / "odd.mcap"
    log = BackgroundLogWriter(path)
    log.write_pose(T0_NS, "actual", (lambda: 0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(LogError, match="the writer process can receive"):
        log.write_state(T0_NS, {"k": 0})
        log.flush()  # the batch goes, without the pose
    log.close()
    c = read_log(path)
    assert [m.value["k"] for m in c.state()] == [0] and c.messages("/pose/actual") == []


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="/dev/full")
def test_a_full_disk_is_a_log_error_at_the_next_batch_and_at_close() -> None:
    log = BackgroundLogWriter("/dev/full")
    with pytest.raises(LogError, match="No space left"):
        log.write_state(T0_NS, {"k": 0})
        log.flush()
    with pytest.raises(LogError, match="No space left"):
        log.close()


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="/dev/full")
def test_a_flight_whose_log_fails_does_not_return_a_result() -> None:
    from ude_offboard.flight.simulated import fly_simulated

    with pytest.raises(LogError, match="No space left") as raised:
        fly_simulated({"mission": "hover", "duration_s": 2.0, "output": "actuator",
                       "log_path": "/dev/full"}, "hover", lockstep=True)
    # raised before the vehicle armed (the runner flushes the log then, and a background
    # writer's error cannot lag behind a flush), the flight stopped; close() raised the rest
    assert isinstance(raised.value.__context__, LogError)


def test_the_caller_waits_for_a_child_that_lags(tmp_path: Path) -> None:
    import threading

    path = tmp_path / "lag.mcap"
    log = BackgroundLogWriter(path, clock_ns=lambda: 0)  # batches by count alone
    log.write_state(T0_NS, {"k": 0})
    pid = log.pid  # read before the calls wait (it takes the writer's lock)
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)  # a child that gets no CPU
    written: list[int] = []
    per_batch = wp.STATE_BATCH  # the state records a batch holds
    n = 3 * per_batch * wp.MAX_LAG_BATCHES

    def flight() -> None:
        for k in range(1, n):
            log.write_state(T0_NS + k, {"k": k})
            written.append(k)

    calls = threading.Thread(target=flight)
    calls.start()
    time.sleep(0.5)
    held = len(written)
    os.kill(pid, signal.SIGCONT)
    calls.join(10.0)
    log.close()
    assert per_batch * wp.MAX_LAG_BATCHES - 2 <= held <= per_batch * (wp.MAX_LAG_BATCHES + 1)
    assert [m.value["k"] for m in read_log(path).state()] == list(range(n))


def test_a_stalled_child_is_a_log_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(wp, "FLUSH_TIMEOUT_S", 0.3)
    log = BackgroundLogWriter(tmp_path / "stalled.mcap")
    log.write_state(T0_NS, {"k": 0})
    pid = log.pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    try:
        with pytest.raises(LogError, match="stalled"):
            for k in range(1, 2 * wp.STATE_BATCH * wp.MAX_LAG_BATCHES):
                log.write_state(T0_NS + k, {"k": k})
    finally:
        os.kill(pid, signal.SIGCONT)
    log.close()


def test_the_child_ignores_ctrl_c_and_the_parent_closes_it(tmp_path: Path) -> None:
    path = tmp_path / "int.mcap"
    with BackgroundLogWriter(path) as log:
        log.write_state(T0_NS, {"k": 0})
        assert log.pid is not None
        os.kill(log.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the process group
        os.kill(log.pid, signal.SIGTERM)
        time.sleep(0.05)
        log.write_state(T0_NS + 1, {"k": 1})
    assert [m.value["k"] for m in read_log(path).state()] == [0, 1]


def test_a_dead_child_is_a_log_error(tmp_path: Path) -> None:
    log = BackgroundLogWriter(tmp_path / "dead.mcap")
    log.write_state(T0_NS, {"k": 0})
    assert log.pid is not None
    os.kill(log.pid, signal.SIGKILL)
    deadline = time.monotonic() + 5.0
    with pytest.raises(LogError, match="writer process"):
        while time.monotonic() < deadline:
            log.write_state(T0_NS, {"k": 1})
            time.sleep(0.01)
    with pytest.raises(LogError, match="writer process"):
        log.close()


def test_flush_waits_until_the_file_has_it(tmp_path: Path) -> None:
    path = tmp_path / "flushed.mcap"
    with BackgroundLogWriter(path) as log:
        vehicle = Sender(1, 1)
        for k in range(10):
            for frame, msg in vehicle_tick(vehicle, k):
                log.write_frame("rx", T0_NS + k, frame, msg)
        log.flush()
        c = read_log(path)  # while it is open: the closed chunks
        assert c.truncated and len(c.frames("rx")) == 30


def test_open_log_writer_falls_back_to_flightlogwriter(tmp_path: Path, monkeypatch) -> None:
    with wp.open_log_writer(tmp_path / "a.mcap") as log:
        assert isinstance(log, BackgroundLogWriter)
    monkeypatch.setattr(wp, "SUPPORTED", False)
    with wp.open_log_writer(tmp_path / "b.mcap") as log:
        assert isinstance(log, FlightLogWriter)
