"""The link from the vehicle misbehaves: duplicated, truncated, garbage and spoofed datagrams.

A UDP relay between the simulated vehicle and the companion duplicates some datagrams,
truncates some, injects random bytes, and forges telemetry with a far-future timestamp
and NaN fields. The flight must carry on: bad frames counted, odd ticks skipped, tracking
unharmed.
"""

from __future__ import annotations

import random
import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from udprelay import UdpRelay

from ude_offboard.analysis.report import report_from_log
from ude_offboard.config import bundled_config, load_params, scenario_path
from ude_offboard.flight import FlightSpec, fly
from ude_offboard.flight.simulated import LOCKSTEP_STALE_S


class Relay(UdpRelay):
    """vehicle -> (mangled) -> companion, companion -> vehicle, on loopback."""

    def __init__(self, companion_port: int, seed: int = 5) -> None:
        self.rng = random.Random(seed)
        self.mangled = 0
        self.forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        super().__init__(companion_port, timeout_s=0.2)

    def _forge(self) -> bytes:
        kind = self.rng.randrange(3)
        if kind == 0:  # telemetry from the far future
            m = self.forger.attitude_quaternion_encode(4_000_000_000, 1, 0, 0, 0, 0, 0, 0)
        elif kind == 1:  # NaN position
            nan = float("nan")
            m = self.forger.local_position_ned_encode(4_000_000_000, nan, nan, nan, 0, 0, 0)
        else:  # a quaternion of norm 0.3
            m = self.forger.attitude_quaternion_encode(4_000_000_000, 0.3, 0, 0, 0, 0, 0, 0)
        return bytes(m.pack(self.forger))

    def to_companion(self, data: bytes) -> list[bytes]:
        r = self.rng.random()
        out = []
        if r < 0.02:
            out.append(data)  # duplicated
        elif r < 0.04:
            out.append(data[: self.rng.randrange(1, max(2, len(data)))])
            self.mangled += 1
        elif r < 0.06:
            out.append(self.rng.randbytes(self.rng.randrange(1, 300)))
            self.mangled += 1
        elif r < 0.07:
            out.append(self._forge())
            self.mangled += 1
        return [*out, data]


def test_flight_survives_a_hostile_link(tmp_path) -> None:
    from sim_vehicle.endpoint import SimVehicle

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "hostile.mcap"
    spec = FlightSpec(connect=f"udpin:127.0.0.1:{port}", mission="hover", duration_s=8.0,
                      output="actuator", log_path=str(log), stale_s=LOCKSTEP_STALE_S)
    params = load_params(bundled_config())
    relay = Relay(port)
    sims: list[SimVehicle] = []
    links = []

    def start(link) -> None:
        links.append(link)
        sim = SimVehicle(f"udpout:127.0.0.1:{relay.port}", scenario=str(scenario_path("hover")),
                         vehicle=params.vehicle, lockstep=True, lockstep_timeout_s=0.1)
        sim.start()
        sims.append(sim)

    try:
        res = fly(spec, params, on_link_open=start, session_clock="vehicle")
        counters = links[0].counters
    finally:
        for sim in sims:
            sim.stop()
        relay.close()
    assert relay.mangled > 20
    assert res.completed, res.reason
    assert res.invalid_steps == 0
    assert res.unusable_samples > 0  # forged and duplicated ticks were seen and skipped
    assert counters.rx_bad > 0  # garbage and truncated frames were counted
    rep = report_from_log(str(log))
    assert rep.samples > 0.9 * 8 * 200  # the whole hover, not cut short by a forged clock
    assert max(rep.rmse_pos_m) < 0.005
