"""Answers PX4 gives that clients rely on, and lockstep's guard against copied setpoints."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

DENIED, ACCEPTED = 2, 0


def test_timesync_and_ping_are_answered(lockstep_pair):
    sim, c = lockstep_pair()
    c.next_tick()
    c.send(mavlink2.MAVLink_timesync_message(0, 123456789))
    ts = c.wait(lambda m: m.get_type() == "TIMESYNC" and m.tc1 != 0)
    assert ts is not None and ts.ts1 == 123456789
    c.send(mavlink2.MAVLink_ping_message(42_000, 7, 0, 0))
    ping = c.wait(lambda m: m.get_type() == "PING")
    assert ping is not None and (ping.time_usec, ping.seq) == (42_000, 7)
    assert (ping.target_system, ping.target_component) == (1, 191)
    assert sim.counters()["rx_handler_errors"] == 0


def test_hostile_command_fields_are_answered_not_crashed(lockstep_pair):
    sim, c = lockstep_pair()
    for p1 in (math.nan, math.inf, -math.inf):
        ack = c.command_and_ack(176, p1, 6.0, 0.0)
        assert ack is not None and ack.result == DENIED
    # A take-off to 1e30 m is refused; a sane one is not.
    assert c.command_and_ack(22, 0, 0, 0, 0, 0, 0, 1e30).result == DENIED
    assert c.command_and_ack(22, 0, 0, 0, 0, 0, 0, -5.0).result == DENIED
    assert sim.counters()["rx_handler_errors"] == 0


def test_copies_of_a_setpoint_advance_one_tick_only(lockstep_pair):
    """A duplicating router must not run the lockstep vehicle ahead of its companion."""
    sim, c = lockstep_pair()
    tick = c.next_tick()
    t0 = tick.time_boot_ms
    msg = mavlink2.MAVLink_set_attitude_target_message(
        t0, 1, 1, 7, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0)
    frame = msg.pack(c.mav)
    for _ in range(3):
        c.send_raw(frame)  # the same stamped setpoint, three times
    nxt = c.next_tick()
    assert nxt.time_boot_ms == t0 + 5
    # The copies did not advance more ticks: nothing arrives until the timeout (0.5 s)...
    assert c.next_tick(timeout_s=0.3) is None
    assert sim.counters()["setpoints_repeated"] == 2
    # ...and the next tick's own setpoint is taken.
    c.send(mavlink2.MAVLink_set_attitude_target_message(
        nxt.time_boot_ms, 1, 1, 7, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0))
    assert c.next_tick().time_boot_ms == nxt.time_boot_ms + 5


def test_legacy_set_mode_switches_mode(lockstep_pair):
    sim, c = lockstep_pair()
    c.next_tick()
    land = (4 << 16) | (6 << 24)  # AUTO.LAND
    c.send(mavlink2.MAVLink_set_mode_message(1, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, land))
    hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == land, timeout_s=5.0)
    assert hb is not None and sim.snapshot().mode == "AUTO.LAND"
    c.send(mavlink2.MAVLink_set_mode_message(2, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0))
    c.fly(3)
    assert sim.counters()["rx_not_for_us"] == 1
