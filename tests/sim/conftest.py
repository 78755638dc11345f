"""Fixtures for the simulated vehicle's endpoint tests: free loopback UDP ports, a running
SimVehicle that is always stopped, and a scripted pymavlink companion on a raw socket
(so tests see every datagram's exact bytes and control exactly when they answer)."""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from collections.abc import Callable, Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import x25crc

from sim_vehicle.endpoint import SimVehicle

HOVER_NORM = 0.063 * 9.81 / 1.2


def with_extension(frame: bytes, ext: bytes, crc_extra: int) -> bytes:
    """Re-frame a MAVLink 2 frame with extension bytes appended to its (untrimmed) payload,
    e.g. SET_ATTITUDE_TARGET.thrust_body, which pymavlink's definition lacks."""
    base_len = {49: 39}.get(crc_extra, frame[1])
    payload = bytes(frame[10:10 + frame[1]]).ljust(base_len, b"\0") + ext
    header = bytes([frame[0], len(payload)]) + bytes(frame[2:10])
    crc = x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + struct.pack("<H", crc)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()


class Companion:
    """A minimal MAVLink peer bound to 127.0.0.1:port, driven step by step by a test."""

    def __init__(self, port: int, sysid: int = 1, compid: int = 191) -> None:
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", port))
        self.mav = mavlink2.MAVLink(None, sysid, compid)
        self.parser = mavlink2.MAVLink(None)
        self.vehicle_addr: tuple[str, int] | None = None
        self.raw: list[bytes] = []
        self.messages: list = []
        self.last: dict[str, object] = {}
        self.record = True

    def close(self) -> None:
        self.sock.close()

    def send(self, msg, mav=None) -> None:
        buf = msg.pack(mav or self.mav)
        self.send_raw(buf)

    def send_raw(self, buf: bytes) -> None:
        assert self.vehicle_addr is not None, "no datagram from the vehicle yet"
        self.sock.sendto(buf, self.vehicle_addr)

    def poll(self, timeout_s: float) -> list:
        """Receive what arrives within timeout_s (at least waits for one datagram)."""
        out: list = []
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        while r:
            data, addr = self.sock.recvfrom(65535)
            self.vehicle_addr = addr
            if self.record:
                self.raw.append(data)
            msgs = self.parser.parse_buffer(data) or []
            for m in msgs:
                self.last[m.get_type()] = m
                if self.record:
                    self.messages.append(m)
            out.extend(msgs)
            r, _, _ = select.select([self.sock], [], [], 0.0)
        return out

    def wait(self, pred: Callable, timeout_s: float = 5.0, stream: float | None = HOVER_NORM):
        """Poll until a message satisfies pred; with `stream` set, every vehicle tick seen
        meanwhile is answered with a level setpoint at that thrust (lockstep advances)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            found = None
            for m in self.poll(0.05):
                if found is None and pred(m):
                    found = m
                if stream is not None and m.get_type() == "ATTITUDE_QUATERNION":
                    self.setpoint(thrust=stream)
            if found is not None:
                return found
        return None

    def wait_type(self, name: str, timeout_s: float = 5.0, stream: float | None = HOVER_NORM):
        return self.wait(lambda m: m.get_type() == name, timeout_s, stream)

    def next_tick(self, timeout_s: float = 5.0):
        """Wait for the next ATTITUDE_QUATERNION (the end of a vehicle tick), unanswered."""
        return self.wait_type("ATTITUDE_QUATERNION", timeout_s, stream=None)

    def setpoint(self, q=(1.0, 0.0, 0.0, 0.0), thrust: float = 0.0, type_mask: int = 7,
                 rates=(0.0, 0.0, 0.0), thrust_body=None, target=(1, 1)) -> None:
        msg = mavlink2.MAVLink_set_attitude_target_message(
            0, target[0], target[1], type_mask, q, rates[0], rates[1], rates[2], thrust)
        if thrust_body is None:
            self.send(msg)
        else:
            self.send_raw(with_extension(msg.pack(self.mav), struct.pack("<3f", *thrust_body),
                                         msg.crc_extra))

    def command(self, cmd: int, *params: float, target=(1, 1), mav=None) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(mavlink2.MAVLink_command_long_message(target[0], target[1], cmd, 0, *p),
                  mav=mav)

    def fly(self, ticks: int, thrust: float | Callable | None = HOVER_NORM,
            q=(1.0, 0.0, 0.0, 0.0), on_tick: Callable | None = None) -> list:
        """Answer `ticks` vehicle ticks; with thrust None no setpoint is sent."""
        got = []
        for _ in range(ticks):
            tick = self.next_tick()
            assert tick is not None, "vehicle telemetry stopped"
            got.append(tick)
            if on_tick is not None:
                on_tick(tick)
            if thrust is not None:
                th = thrust(tick) if callable(thrust) else thrust
                self.setpoint(q=q, thrust=th)
        return got

    def command_and_ack(self, cmd: int, *params: float, stream: bool = True,
                        thrust: float = HOVER_NORM, timeout_ticks: int = 400, **kw):
        """Send a command on the next tick (before that tick's setpoint) and keep streaming
        until its COMMAND_ACK arrives; returns the ack. A tick that arrived with the ack is
        answered too (a fast vehicle's next telemetry may come in the ack's poll; left
        unanswered, a lockstep vehicle would wait out its timeout)."""
        tick = self.next_tick()
        assert tick is not None
        self.command(cmd, *params, **kw)
        if stream:
            self.setpoint(thrust=thrust)
        for _ in range(timeout_ticks):
            msgs = self.poll(0.2)
            if stream and any(m.get_type() == "ATTITUDE_QUATERNION" for m in msgs):
                self.setpoint(thrust=thrust)
            for m in msgs:
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    return m
        return None


@pytest.fixture
def companion_factory() -> Iterator[Callable[..., Companion]]:
    made: list[Companion] = []

    def make(port: int | None = None, **kw) -> Companion:
        c = Companion(port if port is not None else free_udp_port(), **kw)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


@pytest.fixture
def sim_factory() -> Iterator[Callable[..., SimVehicle]]:
    """Create and start SimVehicles; every one is stopped at the end of the test."""
    made: list[SimVehicle] = []

    def make(connect: str, **kw) -> SimVehicle:
        sim = SimVehicle(connect, **kw)
        made.append(sim)
        sim.start()
        return sim

    yield make
    for sim in made:
        sim.stop()
        assert sim.error is None, f"vehicle loop died: {sim.error!r}"


@pytest.fixture
def lockstep_pair(sim_factory, companion_factory):
    """A lockstep vehicle talking to a fresh companion; the companion already has the
    vehicle's address (first telemetry received)."""

    def make(**kw):
        c = companion_factory()
        kw.setdefault("lockstep", True)
        kw.setdefault("lockstep_timeout_s", 0.5)
        sim = sim_factory(f"udpout:127.0.0.1:{c.port}", **kw)
        assert c.next_tick() is not None
        return sim, c

    return make


def yaw_q(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))


def wait_until(pred, timeout_s: float, step_s: float = 0.05) -> bool:
    """Poll `pred` every `step_s` until it holds or `timeout_s` of wall time pass."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


@pytest.fixture
def poll():
    """`poll(pred, timeout_s)`: wall-clock polling for tests that drive real clients."""
    return wait_until


def _land_and_check(act, tel, sim, poll, min_setpoints: int) -> None:
    """A MAVSDK client's land, then what every MAVSDK flight must show: on the ground and
    disarmed, a soft touchdown, every message MAVSDK sent handled, its setpoints accepted
    (it streams them at 20 Hz)."""
    act.land()
    assert poll(lambda: not tel.in_air(), 15.0), sim.status_line()
    assert poll(lambda: not tel.armed(), 10.0), sim.status_line()
    td = sim.plant.touchdown
    assert td is not None and td.speed_m_s < 1.0
    k = sim.counters()
    assert k["rx_malformed"] == 0 and k["setpoints_rejected"] == 0
    assert k["rx_handler_errors"] == 0  # every message MAVSDK sent was handled
    assert k["setpoints_accepted"] > min_setpoints


@pytest.fixture
def land_and_check():
    """`land_and_check(action, telemetry, sim, poll, min_setpoints)` (MAVSDK tests)."""
    return _land_and_check
