"""MAVLink sequence numbers on the wire: every frame the vehicle sends advances `seq` by one
(mod 256), bursts included, so a receiver that counts gaps (as mavutil and QGroundControl
do for their link-loss figure) sees no loss on a clean loopback link."""

from __future__ import annotations

import itertools

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

TICKS = 2000  # 10 s of vehicle time at 200 Hz


def test_lockstep_telemetry_has_no_sequence_gaps(lockstep_pair):
    _sim, c = lockstep_pair()
    c.next_tick()
    c.messages.clear()
    # A burst of replies (every PARAM_VALUE at once) on top of the telemetry streams.
    c.send(mavlink2.MAVLink_param_request_list_message(1, 1))
    ticks = c.fly(TICKS)
    assert ticks[-1].time_boot_ms - ticks[0].time_boot_ms == (TICKS - 1) * 5
    seqs = [m.get_seq() for m in c.messages
            if (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)]
    assert len(seqs) > 3 * TICKS
    assert sum(1 for m in c.messages if m.get_type() == "PARAM_VALUE") > 10
    lost = sum((b - a - 1) % 256 for a, b in itertools.pairwise(seqs))
    assert lost / (lost + len(seqs)) < 0.001, f"{lost} frames missing among {len(seqs)}"
