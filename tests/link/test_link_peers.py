"""Authenticated peers: a Link locked to its vehicle hears and answers no one else, and a
signed Link refuses unsigned, wrongly signed and replayed frames (real UDP on 127.0.0.1)."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ude_offboard.link.connection import Link

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    return s


def _frame(msg, sysid: int = 1, compid: int = 1, key: bytes | None = None,
           timestamp: int | None = None) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        if timestamp is not None:
            mav.signing.timestamp = timestamp
    return bytes(msg.pack(mav))


def _heartbeat():
    return mavlink2.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)


def _position(x: float):
    return mavlink2.MAVLink_local_position_ned_message(1000, x, 0.0, -1.0, 0.0, 0.0, 0.0)


def _recv_all(link: Link, wait_s: float = 0.3) -> list:
    out: list = []
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        out += link.recv(timeout_s=0.02)
    return out


def test_a_locked_link_hears_and_answers_only_its_vehicle() -> None:
    vehicle, spoofer = _sock(), _sock()
    with Link("udpin:127.0.0.1:0") as link:
        port = link.local_address[1]
        vehicle.sendto(_frame(_heartbeat()), ("127.0.0.1", port))
        hb = link.recv(timeout_s=1.0)
        assert [m.get_type() for m in hb] == ["HEARTBEAT"]
        link.lock_peer(link.source_address(hb[0]))  # valid until the next recv()
        assert link.peer == vehicle.getsockname()
        # A third process, same sysid and compid, forging telemetry and a heartbeat.
        for _ in range(20):
            spoofer.sendto(_frame(_position(11.7)), ("127.0.0.1", port))
        spoofer.sendto(_frame(_heartbeat()), ("127.0.0.1", port))
        vehicle.sendto(_frame(_position(0.1)), ("127.0.0.1", port))
        got = _recv_all(link)
        assert [(m.get_type(), round(m.x, 6)) for m in got] == [("LOCAL_POSITION_NED", 0.1)]
        assert link.counters.rx_foreign == 21
        # What the link sends reaches the vehicle and not the spoofer.
        assert link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        assert vehicle.recv(1024)
        spoofer.settimeout(0.2)
        try:
            spoofer.recv(1024)
            leaked = True
        except TimeoutError:
            leaked = False
        assert not leaked
    vehicle.close()
    spoofer.close()


def test_a_signed_link_refuses_unsigned_wrongly_signed_and_replayed_frames() -> None:
    vehicle = _sock()
    with Link("udpin:127.0.0.1:0") as link:
        link.setup_signing(KEY)
        port = link.local_address[1]
        ts = int((time.time() - 1420070400) * 100000)
        good = _frame(_position(0.5), key=KEY, timestamp=ts)
        frames = [
            _frame(_position(1.0)),  # unsigned
            # wrong key, and a timestamp far ahead: it must not make the genuine stream "old"
            _frame(_position(2.0), key=OTHER_KEY, timestamp=ts + 10**9),
            good,
            good,  # the same frame again: a replay (its timestamp does not rise)
            _frame(mavlink2.MAVLink_radio_status_message(200, 190, 80, 70, 30, 0, 0)),
        ]
        for f in frames:
            vehicle.sendto(f, ("127.0.0.1", port))
        got = _recv_all(link)
        assert [m.get_type() for m in got] == ["LOCAL_POSITION_NED", "RADIO_STATUS"]
        assert got[0].x == 0.5  # only the correctly signed, first copy
        sg = link.signing_counters
        assert sg["good"] == 1 and sg["bad_signature"] == 2 and sg["rejected"] == 3
        # What it sends is signed with the key.
        vehicle.settimeout(0.5)
        link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        raw = vehicle.recv(1024)
        assert raw[2] & mavlink2.MAVLINK_IFLAG_SIGNED
        checker = mavlink2.MAVLink(None)
        checker.signing.secret_key = KEY
        assert checker.decode(bytearray(raw)).get_type() == "HEARTBEAT"
    vehicle.close()
