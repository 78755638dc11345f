"""The simulated vehicle of `fly_simulated` in a child process of its own (realtime default)."""

from __future__ import annotations

import multiprocessing

import pytest

from ude_offboard.flight import simulated
from ude_offboard.flight.simulated import fly_simulated
from ude_offboard.log import read_log

pytestmark = pytest.mark.skipif(not simulated._fork_available(), reason="needs fork")


def test_a_flight_with_the_vehicle_in_a_process_passes_and_leaves_no_child(tmp_path) -> None:
    log = tmp_path / "proc.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 3.0, "output": "actuator",
                         "log_path": str(log)}, "hover", lockstep=True, vehicle_process=True)
    assert res.completed and res.passed, res.reason
    assert multiprocessing.active_children() == []
    assert len(read_log(str(log)).state_records()) > 600  # 3 s of 200 Hz control, and more


def test_a_vehicle_that_cannot_be_built_raises_its_error_and_leaves_no_child(tmp_path) -> None:
    with pytest.raises(ValueError, match="NO_SUCH"):
        fly_simulated({"mission": "hover", "duration_s": 3.0, "output": "actuator",
                       "log_path": str(tmp_path / "bad.mcap")}, "hover", lockstep=True,
                      vehicle_process=True, vehicle_params={"NO_SUCH": 1.0})
    assert multiprocessing.active_children() == []


def test_touchdowns_are_reported_once_each_and_only_after_flight() -> None:
    """What the child sends over the pipe at the end of a tick (the physics' truth)."""
    from sim_vehicle.dynamics import Touchdown
    from sim_vehicle.endpoint import SimVehicle

    sim = SimVehicle("udpout:127.0.0.1:9", scenario=simulated.scenario("hover"))
    try:
        watch = simulated._TouchdownWatch(sim)
        body = sim.plant.body
        assert body.landed and watch.poll() is None  # on the ground from the start
        body.landed = False
        assert watch.poll() is None  # airborne now
        body.touchdown = Touchdown(1.5, (0.0, 0.0, 2.0), 0.1)
        body.landed = True
        t_s, speed, _ = watch.poll()
        assert (t_s, speed) == (1.5, pytest.approx(2.0))
        assert watch.poll() is None  # the same touchdown once
    finally:
        sim.stop()
