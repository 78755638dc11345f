"""Companion and vehicle together, lockstep, same seed: the same flight, bit for bit."""

from __future__ import annotations

from ude_offboard.flight.simulated import fly_simulated
from ude_offboard.log import read_log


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


def test_the_first_setpoint_answers_the_tick_that_brought_prestream(tmp_path) -> None:
    # The CONFIGURE replies arrive while the lockstep vehicle waits on its first tick: the
    # session answers that tick on entering PRESTREAM (docs/design.md §9) instead of leaving
    # the vehicle to wait out its timeout.
    path = tmp_path / "h.mcap"
    res = fly_simulated({"mission": "hover", "duration_s": 1.0, "log_path": str(path)},
                        "hover", seed=0, lockstep=True)
    assert res.passed, res.reason
    log = read_log(str(path))
    entered = next(e["t_s"] for e in log.events()
                   if e["kind"] == "state" and e["text"].endswith("-> PRESTREAM"))
    first = log.decoded("tx", "SET_ATTITUDE_TARGET")[0].value["time_boot_ms"]
    assert first == round(entered * 1000)
