"""Who the simulated vehicle hears and answers (transport.py, docs/px4-compat.md §13), on
loopback: open to every sender by default, as PX4, but no newcomer evicts a peer that is
still talking; with `lock_peer` only the first peer that sent a valid frame is heard and
written to."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.transport import MAX_PEERS, PEER_IDLE_S, UdpTransport, parse_connect

ACCEPTED = 0


def _heartbeat(sysid: int = 1, compid: int = 191) -> bytes:
    mav = mavlink2.MAVLink(None, sysid, compid)
    return bytes(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(mav))


def _arm(sysid: int = 1, compid: int = 191) -> bytes:
    mav = mavlink2.MAVLink(None, sysid, compid)
    return bytes(mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                 .pack(mav))


def _sockets(n: int) -> list[socket.socket]:
    out = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        out.append(s)
    return out


def _received(s: socket.socket) -> int:
    n = 0
    while True:
        try:
            s.recv(65535)
        except BlockingIOError:
            return n
        n += 1


def test_udpin_newcomers_never_evict_the_real_peer(sim_factory, companion_factory, udp_port):
    sim = sim_factory(f"udpin:127.0.0.1:{udp_port}", lockstep=True, lockstep_timeout_s=0.01)
    c = companion_factory()
    c.vehicle_addr = ("127.0.0.1", udp_port)
    c.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    assert c.next_tick() is not None
    others = _sockets(20)
    try:
        for s in others:  # 20 new source addresses, each with a valid frame
            s.sendto(_heartbeat(255, 190), ("127.0.0.1", udp_port))
        time.sleep(0.2)
        c.poll(0.05)
        # The real peer is still answered, tick after tick.
        assert c.next_tick() is not None and c.next_tick() is not None
        peers = sim._transport.peers
        assert c.sock.getsockname() in peers and len(peers) == MAX_PEERS
        assert sim.counters()["peers_refused"] == 20 - (MAX_PEERS - 1)
        answered = sum(1 for s in others if _received(s) > 0)
        assert answered == MAX_PEERS - 1
    finally:
        for s in others:
            s.close()


def test_a_silent_peer_gives_its_place_to_a_newcomer():
    now = [0.0]
    counters = {"peers_refused": 0, "tx_frames": 0, "tx_bytes": 0, "tx_errors": 0}
    t = UdpTransport(parse_connect("udpin:127.0.0.1:0"), counters, clock=lambda: now[0])
    try:
        for i in range(MAX_PEERS):
            t.note_peer(("127.0.0.1", 40000 + i))
        t.note_peer(("127.0.0.1", 50000))
        assert ("127.0.0.1", 50000) not in t.peers and counters["peers_refused"] == 1
        now[0] = PEER_IDLE_S + 1.0
        for i in range(1, MAX_PEERS):  # all but the first keep talking
            t.note_peer(("127.0.0.1", 40000 + i))
        t.note_peer(("127.0.0.1", 50000))
        assert ("127.0.0.1", 50000) in t.peers and ("127.0.0.1", 40000) not in t.peers
        assert len(t.peers) == MAX_PEERS
    finally:
        t.close()


def test_udpin_locked_to_the_first_peer(sim_factory, companion_factory, udp_port):
    sim = sim_factory(f"udpin:127.0.0.1:{udp_port}", lockstep=True, lockstep_timeout_s=0.01,
                      lock_peer=True)
    (intruder,) = _sockets(1)
    try:
        intruder.sendto(b"\xfd\x00garbage", ("127.0.0.1", udp_port))  # not a valid frame
        c = companion_factory()
        c.vehicle_addr = ("127.0.0.1", udp_port)
        c.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        assert c.next_tick() is not None
        assert sim._transport.locked == c.sock.getsockname()
        for _ in range(5):  # the intruder, same identity as the companion, arms: unheard
            intruder.sendto(_arm(), ("127.0.0.1", udp_port))
            intruder.sendto(_heartbeat(), ("127.0.0.1", udp_port))
        time.sleep(0.2)
        c.fly(5)
        assert not sim.snapshot().armed
        assert _received(intruder) == 0
        k = sim.counters()
        assert k["rx_foreign"] == 10 and k["rx_malformed"] == 1
        # The peer itself is heard and answered as before.
        assert c.command_and_ack(400, 1.0).result == ACCEPTED
    finally:
        intruder.close()


def test_udpout_locked_hears_only_the_address_it_sends_to(sim_factory, companion_factory):
    c = companion_factory()
    sim = sim_factory(f"udpout:127.0.0.1:{c.port}", lockstep=True, lockstep_timeout_s=0.01,
                      lock_peer=True)
    assert c.next_tick() is not None
    (intruder,) = _sockets(1)
    try:
        addr = c.vehicle_addr
        for _ in range(5):
            intruder.sendto(_arm(), addr)
        time.sleep(0.2)
        c.fly(5)
        assert not sim.snapshot().armed and sim.counters()["rx_foreign"] == 5
        assert c.command_and_ack(400, 1.0).result == ACCEPTED
    finally:
        intruder.close()


def test_open_by_default_any_sender_is_heard(lockstep_pair):
    """PX4's openness stays the default: a second sender's command acts and is answered."""
    sim, c = lockstep_pair()
    (other,) = _sockets(1)
    try:
        other.sendto(_arm(255, 190), c.vehicle_addr)
        assert sim.wait_until(lambda s: s.armed, 5.0) is not None
    finally:
        other.close()
