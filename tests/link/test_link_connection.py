"""Connection strings and the Link over two real UDP sockets on 127.0.0.1."""

from __future__ import annotations

import socket
import time

import pytest

from ude_offboard.errors import LinkError
from ude_offboard.link.connection import (
    COMPANION_COMPONENT_ID,
    Link,
    mavlink,
    parse_connection,
)


@pytest.mark.parametrize("url, kind, device, host, port, baud", [
    ("udpin:0.0.0.0:14540", "udpin", "udpin:0.0.0.0:14540", "0.0.0.0", 14540, 57600),
    ("udpout:127.0.0.1:14550", "udpout", "udpout:127.0.0.1:14550", "127.0.0.1", 14550, 57600),
    ("udp:localhost:14540", "udpin", "udpin:localhost:14540", "localhost", 14540, 57600),
    ("tcp:10.0.0.2:5760", "tcp", "tcp:10.0.0.2:5760", "10.0.0.2", 5760, 57600),
    ("tcpin:0.0.0.0:5760", "tcpin", "tcpin:0.0.0.0:5760", "0.0.0.0", 5760, 57600),
    ("udpin:127.0.0.1:0", "udpin", "udpin:127.0.0.1:0", "127.0.0.1", 0, 57600),
    ("/dev/ttyACM0", "serial", "/dev/ttyACM0", "", 0, 57600),
    ("/dev/ttyUSB1,921600", "serial", "/dev/ttyUSB1", "", 0, 921600),
    ("/dev/ttyUSB1:115200", "serial", "/dev/ttyUSB1", "", 0, 115200),
    ("serial:/dev/serial0:115200", "serial", "/dev/serial0", "", 0, 115200),
    ("COM3", "serial", "COM3", "", 0, 57600),
])
def test_parse_valid(url, kind, device, host, port, baud):
    spec = parse_connection(url)
    assert (spec.kind, spec.device, spec.host, spec.port, spec.baud) == \
        (kind, device, host, port, baud)


@pytest.mark.parametrize("url, why", [
    ("", "empty"),
    ("udpin:14540", "needs HOST:PORT"),
    ("udpin:0.0.0.0", "needs HOST:PORT"),
    ("udpin:0.0.0:5", "is not a hostname"),
    ("udpin:300.1.1.1:5", "is not a hostname"),
    ("udpout:127.0.0.1:99999", "port"),
    ("udpout:127.0.0.1:abc", "port"),
    ("udpout:127.0.0.1:0", "port 0"),
    ("tcp:127.0.0.1:0", "port 0"),
    ("udp://:14540", "MAVSDK-style"),
    ("serial:///dev/ttyACM0", "MAVSDK-style"),
    ("mqtt:host:1", "unknown connection type"),
    ("14540", "no type prefix"),
    ("/dev/ttyACM0,fast", "baud"),
    ("udpin:bad host:1", "host"),
])
def test_parse_invalid_says_expected_and_found(url, why):
    with pytest.raises(LinkError) as err:
        parse_connection(url)
    text = str(err.value)
    assert "expected" in text and "found" in text and why in text
    assert repr(url) in text


def test_mavsdk_url_gets_a_hint():
    with pytest.raises(LinkError, match=r"udpin:0\.0\.0\.0:14540"):
        parse_connection("udp://:14540")


def test_bad_ids_and_serial_without_pyserial():
    with pytest.raises(LinkError, match="source_component"):
        Link("udpin:127.0.0.1:0", source_component=0)
    with pytest.raises(LinkError, match="source_system"):
        Link("udpin:127.0.0.1:0", source_system=256)
    try:
        import serial  # noqa: F401
    except ImportError:
        with pytest.raises(LinkError, match="pyserial"):
            Link("/dev/ttyDOESNOTEXIST")


def test_bind_failure_is_a_link_error():
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        blocker.bind(("127.0.0.1", 0))
        port = blocker.getsockname()[1]
        with pytest.raises(LinkError, match="could not open"):
            Link(f"udpin:127.0.0.1:{port}")
    finally:
        blocker.close()


@pytest.fixture
def pair():
    """companion (udpin, port 0) <-> vehicle (udpout to it), with hooks recording frames."""
    frames: dict[str, list] = {"companion": [], "vehicle": []}
    companion = Link("udpin:127.0.0.1:0",
                     hook=lambda *a: frames["companion"].append(a))
    port = companion.local_address[1]
    vehicle = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1,
                   hook=lambda *a: frames["vehicle"].append(a))
    try:
        yield companion, vehicle, frames
    finally:
        vehicle.close()
        companion.close()


def recv_frames(link: Link, n: int = 1, timeout_s: float = 2.0) -> list:
    """At least n frames (or what came within timeout_s)."""
    got: list = []
    end = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < end:
        got += link.recv(timeout_s=end - time.monotonic())
    return got


def heartbeat(kind=mavlink.MAV_TYPE_QUADROTOR):
    return mavlink.MAVLink_heartbeat_message(kind, mavlink.MAV_AUTOPILOT_PX4, 1, 0, 3, 3)


def test_frames_flow_both_ways_with_hooks_and_counters(pair):
    companion, vehicle, frames = pair
    # a listening link has no peer until something arrives: the send is refused, not lost silently
    assert companion.send(heartbeat()) is False
    assert companion.counters.tx_dropped == 1 and frames["companion"] == []

    for i in range(3):
        assert vehicle.send(mavlink.MAVLink_system_time_message(i, 1000 + i))
    got = recv_frames(companion, 3)
    assert [m.time_boot_ms for m in got] == [1000, 1001, 1002]
    assert all((m.get_srcSystem(), m.get_srcComponent()) == (1, 1) for m in got)

    tx = [f for f in frames["vehicle"] if f[0] == "tx"]
    rx = [f for f in frames["companion"] if f[0] == "rx"]
    assert len(tx) == len(rx) == 3
    for (_, t_tx, raw_tx, _), (_, t_rx, raw_rx, msg) in zip(tx, rx, strict=True):
        assert raw_tx == raw_rx == bytes(msg.get_msgbuf())  # the exact bytes both ways
        assert raw_rx[0] == 0xFD  # MAVLink 2
        assert isinstance(t_tx, int) and isinstance(t_rx, int) and t_rx >= t_tx
    assert [f[2][4] for f in tx] == [0, 1, 2]  # sequence numbers

    # now the companion knows its peer and can answer
    assert companion.send(heartbeat(mavlink.MAV_TYPE_ONBOARD_CONTROLLER))
    back = vehicle.recv(timeout_s=2.0)
    assert [m.get_type() for m in back] == ["HEARTBEAT"]
    assert back[0].get_srcComponent() == COMPANION_COMPONENT_ID == 191
    assert back[0].get_srcSystem() == 1
    assert companion.counters.rx_frames == 3 and companion.counters.tx_frames == 1
    assert vehicle.counters.tx_frames == 3 and vehicle.counters.rx_frames == 1


def test_bad_data_is_counted_not_returned(pair):
    companion, _vehicle, frames = pair
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        good = heartbeat().pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
        corrupt = bytearray(good)
        corrupt[-1] ^= 0xFF  # CRC error
        raw.sendto(bytes(corrupt), companion.local_address)
        raw.sendto(b"\x00garbage\x01", companion.local_address)
        raw.sendto(good, companion.local_address)
        got = recv_frames(companion)
    finally:
        raw.close()
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    c = companion.counters
    assert c.rx_frames == 1 and c.rx_bad >= 1
    assert [f[0] for f in frames["companion"]] == ["rx"]


def test_recv_returns_empty_after_timeout_and_rejects_after_close(pair):
    companion, _vehicle, _frames = pair
    assert companion.recv(timeout_s=0.0) == []
    assert companion.recv(timeout_s=0.02) == []
    companion.close()
    companion.close()  # idempotent
    with pytest.raises(LinkError, match="closed"):
        companion.recv()


def test_signing_rejects_unsigned_frames(pair):
    companion, vehicle, _frames = pair
    key = bytes(range(32))
    companion.setup_signing(key)
    vehicle.send(heartbeat())  # unsigned
    assert companion.recv(timeout_s=0.3) == []
    vehicle.setup_signing(key)
    vehicle.send(heartbeat())
    got = recv_frames(companion)
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    with pytest.raises(LinkError, match="32 bytes"):
        companion.setup_signing(b"short")


def test_write_resends_recorded_frames_unchanged(pair):
    companion, vehicle, frames = pair
    # a frame recorded from some other system (sysid 9, compid 1, seq 77)
    mav = mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
    mav.seq = 77
    recorded = heartbeat().pack(mav)
    assert vehicle.write(recorded)
    got = recv_frames(companion)
    assert len(got) == 1
    assert bytes(got[0].get_msgbuf()) == recorded
    assert (got[0].get_srcSystem(), got[0].get_seq()) == (9, 77)
    tx = [f for f in frames["vehicle"] if f[0] == "tx"]
    assert tx[-1][2] == recorded and tx[-1][3] is None
    assert companion.write(recorded)  # the companion now knows its peer
    assert [m.get_srcSystem() for m in vehicle.recv(timeout_s=1.0)] == [9]


def test_tcp_server_and_client():
    with Link("tcpin:127.0.0.1:0") as server:
        assert server.send(heartbeat()) is False  # nobody connected yet
        with Link(f"tcp:127.0.0.1:{server.local_address[1]}", source_system=1,
                  source_component=1) as client:
            assert client.send(heartbeat())
            got = recv_frames(server)
            assert [m.get_type() for m in got] == ["HEARTBEAT"]
            assert server.send(heartbeat(mavlink.MAV_TYPE_ONBOARD_CONTROLLER))
            back = client.recv(timeout_s=1.0)
            assert [m.type for m in back] == [mavlink.MAV_TYPE_ONBOARD_CONTROLLER]


def test_serial_budget_refuses_a_baud_rate_too_slow_for_the_rates():
    from ude_offboard.link.profiles import PX4
    from ude_offboard.link.serial_budget import check_serial_budget, needed_baud

    trio = PX4.telemetry
    # The three messages' frames: 63 + 28 + 48 payload bytes + 12 framing each, 10 bits a byte.
    assert needed_baud(trio, 200.0) == pytest.approx((63 + 28 + 48 + 36) * 200 * 10)
    why = check_serial_budget(57600, trio, "attitude", 200.0, signed=False)
    assert why is not None and "at 33 Hz at most" in why and "350 kbit/s" in why
    assert check_serial_budget(921600, trio, "attitude", 200.0, signed=True) is None
    assert check_serial_budget(57600, trio, "attitude", 30.0, signed=False) is None
    # Signing adds 13 bytes a frame: 460800 still carries 200 Hz signed.
    assert needed_baud(trio, 200.0, signed=True) - needed_baud(trio, 200.0) == 3 * 13 * 2000
    assert check_serial_budget(460800, trio, "attitude", 200.0, signed=True) is None


def test_fly_refuses_a_slow_serial_link_before_opening_it():
    from ude_offboard.errors import ConfigError
    from ude_offboard.flight import FlightSpec, fly

    with pytest.raises(ConfigError, match="57600 baud carries"):
        fly(FlightSpec(connect="/dev/ttyACM0,57600", mission="hover", output="attitude"))
