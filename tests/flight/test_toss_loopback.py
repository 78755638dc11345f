"""Case I over MAVLink: the hand toss from the paper's attitude, all five stages."""

from __future__ import annotations

import itertools

from ude_offboard.control import quaternion as qm
from ude_offboard.flight.simulated import fly_simulated
from ude_offboard.log import read_log


def test_toss_recovery_passes_all_five_stages(tmp_path) -> None:
    log = tmp_path / "toss.mcap"
    res = fly_simulated({"mission": "toss", "duration_s": 12.0, "output": "actuator",
                         "log_path": str(log)}, "case1_toss", seed=0, lockstep=True)
    assert res.completed, res.reason
    states = [m.value for m in read_log(str(log)).messages("/ude/state")]
    active = [r for r in states if r["active"]]
    stages = [r["stage"] for r in active]
    # Entered in order 1 -> 5, never going back.
    firsts = [stages.index(k) for k in (1, 2, 3, 4, 5)]
    assert firsts == sorted(firsts)
    assert all(b >= a for a, b in itertools.pairwise(stages))
    # At launch detection the vehicle is still upside down (the paper's release attitude).
    launch = active[firsts[1]]
    assert qm.tilt_rad(tuple(launch["q_wxyz"])) > 2.0  # > 115 deg from level
    # It never reached the ground, and ends hovering level at the captured position.
    after = active[firsts[1]:]
    assert max(r["pos_ned_m"][2] for r in after) < -0.05
    last = active[-200:]
    hold = last[-1]["pos_ref_ned_m"]
    assert abs(hold[2] + 1.0) < 1e-9
    for r in last:
        assert max(abs(a - b) for a, b in zip(r["pos_ned_m"], hold, strict=True)) < 0.02
        assert qm.tilt_rad(tuple(r["q_wxyz"])) < 0.05
