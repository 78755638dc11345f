"""flight/cpu_placement.py: a lockstep flight's threads on one CPU, its log writer's child on
the others, and everything given back afterwards."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from ude_offboard.flight.cpu_placement import lockstep_placement
from ude_offboard.log import writer_process

pytestmark = pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2
    or not writer_process.SUPPORTED, reason="needs CPU affinity, two CPUs and the writer process")


def _child_cpus(path: Path) -> set[int]:
    log = writer_process.BackgroundLogWriter(path)
    try:
        assert log.pid is not None
        return set(os.sched_getaffinity(log.pid))
    finally:
        log.close()


def test_pinned_puts_the_threads_on_one_cpu_and_the_writer_on_the_others(tmp_path) -> None:
    before = set(os.sched_getaffinity(0))
    started: list[set[int]] = []
    with lockstep_placement("pinned") as cpu:
        assert cpu in before and set(os.sched_getaffinity(0)) == {cpu}
        t = threading.Thread(target=lambda: started.append(set(os.sched_getaffinity(0))))
        t.start()
        t.join()
        assert started == [{cpu}]  # the vehicle's thread, started during the flight
        assert _child_cpus(tmp_path / "in.mcap") == before - {cpu}
    assert set(os.sched_getaffinity(0)) == before
    assert _child_cpus(tmp_path / "after.mcap") == before


def test_pinning_is_undone_when_the_flight_raises() -> None:
    before = set(os.sched_getaffinity(0))
    with pytest.raises(RuntimeError), lockstep_placement("pinned"):
        raise RuntimeError("the flight failed")
    assert set(os.sched_getaffinity(0)) == before


def test_free_pins_nothing_and_a_bad_name_is_refused(tmp_path) -> None:
    before = set(os.sched_getaffinity(0))
    with lockstep_placement("free") as cpu:
        assert cpu is None and set(os.sched_getaffinity(0)) == before
        assert _child_cpus(tmp_path / "free.mcap") == before
    with pytest.raises(ValueError, match="placement"), lockstep_placement("everywhere"):  # type: ignore[arg-type]
        pass
