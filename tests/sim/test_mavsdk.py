"""MAVSDK-Python 4.x (native API) flies the simulated vehicle as it would fly PX4: connects,
sees health and telemetry, arms, takes off, holds 3 s in OFFBOARD on an attitude setpoint
at hover thrust, stops offboard, lands, and is disarmed automatically after touchdown."""

from __future__ import annotations

import threading
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Attitude, Offboard  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

from ude_offboard.config import bundled_params  # noqa: E402

VEHICLE = bundled_params().vehicle
HOVER_NORM = VEHICLE.hover_thrust_n / VEHICLE.thrust_max_n


@pytest.mark.slow
def test_mavsdk_arm_takeoff_offboard_hold_land(sim_factory, udp_port, poll, land_and_check):
    port = udp_port
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        sim = sim_factory(f"udpout:127.0.0.1:{port}")
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the autopilot"
        tel, act, off = Telemetry(system), Action(system), Offboard(system)

        assert poll(lambda: tel.health_all_ok(), 10.0), str(tel.health())
        h = tel.health()
        assert h.is_armable and h.is_local_position_ok and h.is_global_position_ok
        assert h.is_home_position_ok

        stamps: list[int] = []
        lock = threading.Lock()

        def on_q(q, _ud) -> None:
            with lock:
                stamps.append(q.timestamp_us)

        handle = tel.subscribe_attitude_quaternion(on_q)
        assert poll(lambda: len(stamps) >= 100, 10.0)
        tel.unsubscribe_attitude_quaternion(handle)
        with lock:
            n, span_us = len(stamps), stamps[-1] - stamps[0]
        # Messages per second of vehicle time (the vehicle's own timestamps).
        assert span_us > 0 and (n - 1) * 1e6 / span_us >= 20.0

        act.arm()
        assert poll(lambda: tel.armed(), 5.0)
        act.takeoff()
        assert poll(lambda: tel.in_air(), 10.0)
        assert poll(lambda: tel.flight_mode() == FlightMode.HOLD
                     and sim.snapshot().pos_ned_m[2] < -0.8, 15.0), sim.status_line()

        # MAVSDK's canonical pattern, measured on PX4 v1.16: one setpoint, then start() at
        # once; the offboard signal is enough in the air (docs/px4-compat.md §6).
        off.set_attitude(Attitude(0.0, 0.0, 0.0, HOVER_NORM))
        off.start()
        assert poll(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0)
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            s = sim.snapshot()
            assert tel.flight_mode() == FlightMode.OFFBOARD, sim.status_line()
            assert s.mode == "OFFBOARD" and not s.failsafe and not s.landed
            assert s.pos_ned_m[2] < -0.3
            time.sleep(0.1)
        off.stop()
        assert poll(lambda: tel.flight_mode() != FlightMode.OFFBOARD, 3.0)

        land_and_check(act, tel, sim, poll, min_setpoints=40)
    finally:
        sdk.destroy()
