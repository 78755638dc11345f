"""Lockstep determinism: two runs with the same seed and the same scripted companion give
byte-identical telemetry (every datagram the companion receives, in order); a different
seed gives a different run (the gusts are seeded)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ude_offboard.config import bundled_params

V = bundled_params().vehicle
HOVER = V.hover_thrust_n / V.thrust_max_n
WIND = "configs/scenarios/case2_wind.toml"
TICKS = 700


def _run(sim_factory, companion_factory, seed: int) -> tuple[list[bytes], dict]:
    c = companion_factory()
    # A long lockstep timeout: the run must never advance without the companion's answer.
    sim = sim_factory(f"udpout:127.0.0.1:{c.port}", scenario=WIND, lockstep=True, seed=seed,
                      lockstep_timeout_s=5.0)
    z = 0.0
    vz = 0.0
    for k in range(TICKS):
        tick = c.next_tick(10.0)
        assert tick is not None
        lp = c.last.get("LOCAL_POSITION_NED")
        if lp is not None:
            z, vz = lp.z, lp.vz
        if k == 3:
            c.command(176, 1.0, 6.0, 0.0)  # OFFBOARD (accepted on the ground)
        if k == 6:
            c.command(400, 1.0)  # arm
        if k == 8:
            c.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1))
        if k == 9:
            c.command(512, 148.0)  # AUTOPILOT_VERSION
        if k == 10:
            c.command(511, 83.0, 10000.0)  # ATTITUDE_TARGET at 100 Hz
        # Climb to 0.5 m on a PD altitude law, level attitude: reacts to the telemetry,
        # so any difference in the vehicle's data would change everything after it.
        thrust = min(0.9, max(0.0, HOVER * (1.0 + 0.8 * (z + 0.5) + 0.4 * vz)))
        c.setpoint(thrust=thrust if k > 6 else 0.0)
    c.record = False
    k = sim.counters()
    assert k["lockstep_timeouts"] == 0, "the companion was too slow; run not comparable"
    assert sim.snapshot().armed and sim.snapshot().pos_ned_m[2] < -0.1
    return list(c.raw), k


def test_same_seed_byte_identical(sim_factory, companion_factory):
    raw1, k1 = _run(sim_factory, companion_factory, seed=7)
    raw2, k2 = _run(sim_factory, companion_factory, seed=7)
    assert len(raw1) >= TICKS
    assert raw1 == raw2
    assert k1["rx_malformed"] == k2["rx_malformed"] == 0
    raw3, _ = _run(sim_factory, companion_factory, seed=8)
    assert raw3 != raw1
