"""Companion and vehicle together, lockstep, same seed: the same flight, bit for bit."""

from __future__ import annotations

import pytest

from ude_offboard.flight.simulated import fly_simulated
from ude_offboard.log import FlightLogContents, read_log


def _flight(path, seed: int, placement: str = "free") -> tuple[list[dict], list[bytes]]:
    res = fly_simulated({"mission": "lissajous", "duration_s": 6.0, "output": "attitude",
                         "log_path": str(path)}, "case2_wind", seed=seed, lockstep=True,
                        placement=placement)
    assert res.completed, res.reason
    contents = read_log(str(path))
    states = [{k: v for k, v in m.value.items() if k != "latency_s"}  # wall-clock timing
              for m in contents.messages("/ude/state")]
    setpoints = [m.data for m in contents.frames("tx")
                 if m.data[7:10] == (82).to_bytes(3, "little")]  # SET_ATTITUDE_TARGET
    return states, setpoints


def test_same_seed_same_flight_other_seed_other_wind(tmp_path) -> None:
    a_states, a_sp = _flight(tmp_path / "a.mcap", seed=3)
    b_states, b_sp = _flight(tmp_path / "b.mcap", seed=3, placement="pinned")  # one CPU
    assert len(a_states) == len(b_states) and a_states == b_states
    assert len(a_sp) > 1000 and a_sp == b_sp  # byte-identical setpoint frames
    c_states, _ = _flight(tmp_path / "c.mcap", seed=4)  # other gusts
    assert c_states != a_states


@pytest.fixture(scope="module")
def hover_log(tmp_path_factory: pytest.TempPathFactory) -> FlightLogContents:
    """One lockstep hover with its log, read by the tests below."""
    path = tmp_path_factory.mktemp("hover") / "h.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 1.0, "log_path": str(path)},
                        "hover", seed=0, lockstep=True)
    assert res.passed, res.reason
    return read_log(str(path))


def _entered(log: FlightLogContents, state: str) -> float:
    """The vehicle time at which the session entered `state`."""
    return next(e["t_s"] for e in log.events()
                if e["kind"] == "state" and e["text"].endswith(f"-> {state}"))


def test_the_first_setpoint_answers_the_tick_that_brought_prestream(hover_log) -> None:
    # The CONFIGURE replies arrive while the lockstep vehicle waits on its first tick: the
    # session answers that tick on entering PRESTREAM (docs/design.md §9) instead of leaving
    # the vehicle to wait out its timeout.
    first = hover_log.decoded("tx", "SET_ATTITUDE_TARGET")[0].value["time_boot_ms"]
    assert first == round(_entered(hover_log, "PRESTREAM") * 1000)


def test_the_landing_after_the_stop_is_answered_tick_by_tick(hover_log) -> None:
    # The vehicle lands by itself after the companion's LAND, its ticks ending at the next
    # datagram: a heartbeat answers each of them (docs/design.md §10), so the landing runs
    # at the loop's pace. Every tick the companion received while STOPPING has its answer.
    stopping = _entered(hover_log, "STOPPING")
    landing = [m.value["t_s"] for m in hover_log.messages("/ude/state")
               if m.value["t_s"] > stopping]
    assert len(landing) > 200  # the touchdown and the disarm take a few seconds
    publish_s = [m.publish_time_ns * 1e-9 for m in hover_log.decoded("tx", "HEARTBEAT")]
    answered = [t for t in publish_s if t > stopping]
    assert len(answered) >= len(landing) - 1  # the last record may be the one that ends it
