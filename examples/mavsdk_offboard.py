"""Flying the simulated vehicle with MAVSDK, as you would fly PX4.

`sim-vehicle` runs as its own process (the PX4 stand-in: PX4 v1.16's position, attitude and
rate loops on PX4's SIH quadrotor, configs/px4_sih_quadx.toml); MAVSDK-Python (the `mavsdk`
package, 4.x) connects to it over loopback UDP, waits for the health checks, arms, takes
off, flies a square in OFFBOARD with `set_position_ned`, lands and waits for the disarm. It
prints how close each corner was reached and exits 0 when every step worked.

    pip install mavsdk            # (or the project's `test` extra)
    python examples/mavsdk_offboard.py [--side 1.0] [--altitude 1.5] [--port 14540]

The same script flies PX4 SITL: leave sim-vehicle out and connect to udpin://0.0.0.0:14540.
"""

import argparse
import math
import socket
import subprocess
import sys
import time
from collections.abc import Callable

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.logging import LogLevel, log_subscribe
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, PositionNedYaw
from mavsdk.plugins.telemetry import FlightMode, Telemetry


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(what: str, pred: Callable[[], bool], timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise SystemExit(f"mavsdk_offboard: timed out waiting for {what}")
        time.sleep(0.05)


def mavsdk_log(level: LogLevel, message: str, file: str | None, line: int) -> bool:
    """MAVSDK's own log: warnings and errors only (True: handled, MAVSDK prints nothing)."""
    if level >= LogLevel.WARN:
        print(f"mavsdk: {level.name}: {message}", file=sys.stderr)
    return True


ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--side", type=float, default=1.0, help="side of the square, m (default 1)")
ap.add_argument("--altitude", type=float, default=1.5, help="flight altitude, m (default 1.5)")
ap.add_argument("--hold", type=float, default=1.0, help="seconds held at each corner (default 1)")
ap.add_argument("--port", type=int, default=0, help="loopback UDP port (default: a free one)")
args = ap.parse_args()
port = args.port or free_udp_port()

log_subscribe(mavsdk_log)

# The vehicle: a PX4-like endpoint that sends to MAVSDK's port (PX4's offboard API port).
vehicle = subprocess.Popen([sys.executable, "-m", "sim_vehicle", "--connect",
                            f"udpout:127.0.0.1:{port}", "--stack", "px4", "--config",
                            "px4_sih_quadx", "--quiet"])
sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
try:
    sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = sdk.first_autopilot(10.0)
    if system is None:
        raise SystemExit("mavsdk_offboard: no autopilot heard")
    tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
    wait_for("the health checks", tel.health_all_ok, 10.0)

    def position() -> tuple[float, float, float]:
        p = tel.position_velocity_ned().position
        return p.north_m, p.east_m, p.down_m

    action.set_takeoff_altitude(args.altitude)
    action.arm()
    wait_for("arming", tel.armed, 5.0)
    action.takeoff()
    wait_for("the take-off", lambda: tel.flight_mode() == FlightMode.HOLD
             and position()[2] < -args.altitude + 0.2, 20.0)
    print(f"took off to {-position()[2]:.2f} m")

    # PX4's rule: a setpoint must be streaming before OFFBOARD is accepted.
    offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -args.altitude, 0.0))
    offboard.start()
    wait_for("OFFBOARD", lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0)
    side = args.side
    for n, e in ((side, 0.0), (side, side), (0.0, side), (0.0, 0.0)):
        offboard.set_position_ned(PositionNedYaw(n, e, -args.altitude, 0.0))
        wait_for(f"the corner ({n:g}, {e:g})",
                 lambda n=n, e=e: math.hypot(position()[0] - n, position()[1] - e) < 0.15, 15.0)
        time.sleep(args.hold)
        x, y, z = position()
        print(f"corner ({n:g}, {e:g}) m: after {args.hold:g} s there, "
              f"{100 * math.hypot(x - n, y - e):.1f} cm off horizontally, "
              f"{100 * abs(z + args.altitude):.1f} cm vertically")
    offboard.stop()

    action.land()
    wait_for("the touchdown", lambda: not tel.in_air(), 20.0)
    wait_for("the disarm", lambda: not tel.armed(), 10.0)
    print("landed and disarmed")
finally:
    sdk.destroy()
    vehicle.terminate()  # sim-vehicle stops cleanly on SIGTERM
    try:
        vehicle.wait(10.0)
    except subprocess.TimeoutExpired:
        vehicle.kill()
        vehicle.wait()
if vehicle.returncode != 0:
    raise SystemExit(f"mavsdk_offboard: sim-vehicle exited {vehicle.returncode}")
