"""MAVSDK-Python 4.x (native API) flies PX4's SIH quadrotor with PX4 v1.16's loops onboard as
its offboard examples fly PX4: takes off, then in OFFBOARD a 1 m square by
`offboard.set_position_ned` and a leg by `set_velocity_ned`, lands and is disarmed. Realtime
(MAVSDK runs on the wall clock), with SIH's drag and EKF-like estimate errors
(px4_sih_lissajous); about 25 s."""

from __future__ import annotations

import math
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

from sim_vehicle.vehicle import vehicle_from_config  # noqa: E402
from ude_offboard.config import scenario_path  # noqa: E402

PX4_SIH = vehicle_from_config("px4_sih_quadx")
ALT_M = 1.5


@pytest.mark.slow
def test_mavsdk_flies_a_set_position_ned_square_on_px4_sih(sim_factory, udp_port, poll,
                                                           land_and_check):
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{udp_port}")
        sim = sim_factory(f"udpout:127.0.0.1:{udp_port}", vehicle=PX4_SIH, stack="px4",
                          scenario=scenario_path("px4_sih_lissajous"))
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the autopilot"
        tel, act, off = Telemetry(system), Action(system), Offboard(system)
        assert poll(lambda: tel.health_all_ok(), 10.0), str(tel.health())

        def estimate() -> tuple[float, float, float]:
            p = tel.position_velocity_ned().position
            return p.north_m, p.east_m, p.down_m

        act.set_takeoff_altitude(ALT_M)  # MIS_TAKEOFF_ALT (PX4's default 2.5 m)
        assert sim.get_param("MIS_TAKEOFF_ALT") == pytest.approx(ALT_M)
        act.arm()
        assert poll(lambda: tel.armed(), 5.0)
        act.takeoff()
        assert poll(lambda: tel.flight_mode() == FlightMode.HOLD
                     and estimate()[2] < -ALT_M + 0.2, 15.0), sim.status_line()

        # The canonical example: one setpoint, then start (v1.16 needs only the signal).
        off.set_position_ned(PositionNedYaw(0.0, 0.0, -ALT_M, 0.0))
        off.start()
        assert poll(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0)
        for n, e in ((1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)):
            off.set_position_ned(PositionNedYaw(n, e, -ALT_M, 0.0))

            def there(n=n, e=e) -> bool:
                x, y, z = estimate()
                return math.hypot(x - n, y - e) < 0.15 and abs(z + ALT_M) < 0.2

            assert poll(there, 6.0), (n, e, estimate(), sim.status_line())
            s = sim.snapshot()
            assert s.mode == "OFFBOARD" and not s.failsafe
            # The truth is within the estimator's error of the corner.
            assert math.hypot(s.pos_ned_m[0] - n, s.pos_ned_m[1] - e) < 0.8

        off.set_velocity_ned(VelocityNedYaw(0.5, 0.0, 0.0, 0.0))
        time.sleep(2.5)
        v = tel.position_velocity_ned().velocity
        assert v.north_m_s == pytest.approx(0.5, abs=0.15) and abs(v.east_m_s) < 0.15
        off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        off.stop()
        assert poll(lambda: tel.flight_mode() != FlightMode.OFFBOARD, 3.0)

        land_and_check(act, tel, sim, poll, min_setpoints=100)
    finally:
        sdk.destroy()
