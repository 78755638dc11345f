"""MAVLink 2 signing end to end (sim_vehicle/signing.py, docs/px4-compat.md §13): the vehicle
signs what it sends and refuses unsigned, wrongly signed and replayed frames (RADIO_STATUS
excepted), keeps its timestamps on the wall clock, is not locked out by a forged future
timestamp, takes SETUP_SIGNING only from a signed peer; and a signed lockstep flight of the
companion passes while a third party's unsigned, wrong-key and replayed frames are all
refused at both ends."""

from __future__ import annotations

import os
import socket
import threading
import time
from typing import ClassVar

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import signing as vsign
from sim_vehicle.endpoint import SimVehicle
from ude_offboard.config import KEY_FILE_ENV, key_file_from, read_signing_key
from ude_offboard.errors import ConfigError

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
NEW_KEY = bytes(range(100, 132))


def _mav(key: bytes | None = None, sysid: int = 1, compid: int = 191, link_id: int = 0,
         timestamp: int | None = None) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, sysid, compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = vsign.signing_timestamp(time.time()) if timestamp is None \
            else timestamp
    return mav


def _checker(key: bytes) -> mavlink2.MAVLink:
    """A parser that verifies signatures with `key` (and refuses unsigned frames)."""
    mav = mavlink2.MAVLink(None)
    mav.signing.secret_key = key
    mav.signing.allow_unsigned_callback = lambda _m, _i: False
    return mav


def _sat(thrust: float = 0.0):
    return mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, 7, (1.0, 0.0, 0.0, 0.0),
                                                        0.0, 0.0, 0.0, thrust)


def test_key_file_rules(tmp_path):
    """One reader serves both ends (ude_offboard.config): 64 hex digits, white space around
    them allowed; anything else is a one-line config error naming the option."""
    good = tmp_path / "good"
    good.write_text(f"  {KEY.hex().upper()}\n")
    assert read_signing_key(good) == KEY
    bad = {"short": "ab" * 31, "nonhex": "zz" * 32, "long": "ab" * 33}
    for name, text in bad.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "binary").write_bytes(b"\xff\xfe" * 32)
    for name in (*bad, "binary", "missing"):
        with pytest.raises(ConfigError) as e:
            read_signing_key(tmp_path / name)
        assert e.value.key == "--signing-key-file"
    os.environ[KEY_FILE_ENV] = str(good)
    try:
        assert key_file_from(None) == str(good)
        assert key_file_from("x") == "x"
    finally:
        del os.environ[KEY_FILE_ENV]


def test_signed_vehicle_signs_and_refuses_unsigned_wrong_key_and_replays(lockstep_pair):
    sim, c = lockstep_pair(signing_key=KEY)
    checker = _checker(KEY)
    raw = c.raw[-1]
    assert raw[2] & mavlink2.MAVLINK_IFLAG_SIGNED
    assert checker.parse_buffer(raw)  # every frame of a tick verifies with the key
    signed = _mav(KEY)
    base = sim.counters()
    c.next_tick()
    good = _sat().pack(signed)
    frames = [
        _sat().pack(_mav()),  # unsigned
        _sat().pack(_mav(OTHER_KEY)),  # wrong key
        # wrong key with a far-future timestamp: must not make the genuine stream "old"
        _sat().pack(_mav(OTHER_KEY, timestamp=signed.signing.timestamp + 10**9)),
        good,
        good,  # the same frame again: a replay
        _sat().pack(_mav(KEY, timestamp=1000)),  # a new stream, years old: a replay
        mavlink2.MAVLink_radio_status_message(200, 190, 80, 70, 30, 0, 0).pack(_mav()),
    ]
    for f in frames:
        c.send_raw(f)
    c.next_tick()
    c.send_raw(_sat().pack(signed))  # the genuine stream goes on
    c.next_tick()
    k = sim.counters()
    d = {n: k[n] - base[n] for n in k}
    assert d["rx_unsigned"] == 1 and d["rx_bad_signature"] == 2 and d["rx_replayed"] == 2
    assert d["setpoints_accepted"] == 2 and d["rx_malformed"] == 0
    assert d["rx_ignored"] >= 1  # RADIO_STATUS came through unsigned (no handler for it)


def test_signing_timestamps_follow_the_wall_clock():
    """The MAVLink spec: timestamps in 10 us since 2015, never behind the wall clock, so a
    peer that joins after hours of frames does not take the vehicle for a minute-old
    stream."""
    t = [time.time() + 100.0]
    sim = SimVehicle("udpout:127.0.0.1:9", signing_key=KEY)
    try:
        sim._signing._clock = lambda: t[0]
        for _ in range(3):
            sim._send(mavlink2.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
        stamps = [int.from_bytes(f[-12:-6], "little") for f in sim._tx]
        ts = vsign.signing_timestamp(t[0])
        assert stamps == [ts, ts + 1, ts + 2]  # rising by one per frame within 10 us
        t[0] += 3600.0
        sim._send(mavlink2.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
        later = int.from_bytes(sim._tx[-1][-12:-6], "little")
        assert later == vsign.signing_timestamp(t[0])  # not ts + 4
    finally:
        sim.stop()


def test_setup_signing_only_from_a_signed_peer(lockstep_pair):
    sim, c = lockstep_pair(signing_key=KEY)
    setup = mavlink2.MAVLink_setup_signing_message(1, 1, list(NEW_KEY), 0)
    base = sim.counters()
    c.next_tick()
    c.send_raw(setup.pack(_mav()))  # unsigned: refused before any handler
    c.next_tick()
    assert sim.counters()["rx_unsigned"] == base["rx_unsigned"] + 1
    c.send_raw(setup.pack(_mav(KEY)))
    c.next_tick()
    assert sim.counters()["setup_signing_accepted"] == 1
    c.next_tick()
    assert _checker(NEW_KEY).parse_buffer(c.raw[-1])  # the vehicle now signs with it
    before = sim.counters()
    c.send_raw(_sat().pack(_mav(KEY, link_id=3)))
    c.send_raw(_sat().pack(_mav(NEW_KEY, link_id=4)))
    c.next_tick()
    k = sim.counters()
    assert k["rx_bad_signature"] == before["rx_bad_signature"] + 1
    assert k["setpoints_accepted"] == before["setpoints_accepted"] + 1
    # An all-zero key and timestamp 0, from the signed peer: signing off (the spec).
    c.send_raw(mavlink2.MAVLink_setup_signing_message(1, 1, [0] * 32, 0).pack(
        _mav(NEW_KEY, link_id=4)))
    c.next_tick()
    assert not sim.signing


def test_setup_signing_refused_by_an_unsigned_vehicle(lockstep_pair):
    sim, c = lockstep_pair()
    c.next_tick()
    c.messages.clear()
    c.send(mavlink2.MAVLink_setup_signing_message(1, 1, list(NEW_KEY), 0))
    c.fly(3)
    assert sim.counters()["setup_signing_refused"] == 1 and not sim.signing
    assert any("SETUP_SIGNING refused" in m.text for m in c.messages
               if m.get_type() == "STATUSTEXT")


class _RecordingVehicle(SimVehicle):
    """Keeps what the companion sent it and the frames it sent, for the replays."""

    made: ClassVar[list[_RecordingVehicle]] = []

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.rx_raw: list[bytes] = []
        self.tx_raw: list[bytes] = []
        _RecordingVehicle.made.append(self)

    def handle_datagram(self, data, addr=None) -> None:
        if len(self.rx_raw) < 2000:
            self.rx_raw.append(bytes(data))
        super().handle_datagram(data, addr)

    def _flush(self) -> None:
        if self._tx and len(self.tx_raw) < 2000:
            self.tx_raw.extend(bytes(f) for f in self._tx)
        super()._flush()


K = 40  # frames of each kind, to each end


def _inject(sim: _RecordingVehicle, links: list, done: threading.Event, report: dict) -> None:
    """Once the vehicle flies in OFFBOARD: K unsigned, K wrong-key and K replayed frames to
    the vehicle from a third socket; the same kinds to the companion from the third socket
    (refused by its peer lock) and from the vehicle's own socket (past the lock, to its
    signature check)."""
    if sim.wait_until(lambda s: s.armed and s.mode == "OFFBOARD", 20.0) is None:
        report["error"] = "the vehicle never flew in OFFBOARD"
        return
    time.sleep(0.3)
    link = links[0]
    companion = link.local_address
    vehicle = sim.local_address
    third = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    third.bind(("127.0.0.1", 0))
    try:
        report["vehicle_before"] = sim.counters()
        report["link_before"] = (link.counters, dict(link.signing_counters))
        to_vehicle_replays = [d for d in sim.rx_raw if len(d) > 13][:K]
        to_companion_replays = sim.tx_raw[:K]
        # The wrong key on a stream of its own (link id 7): a frame on the companion's
        # stream could also count as replayed, its timestamp being behind that stream's.
        unsigned, wrong = _mav(), _mav(OTHER_KEY, link_id=7)
        for i in range(K):
            third.sendto(_sat(0.5).pack(unsigned), vehicle)
            third.sendto(mavlink2.MAVLink_command_long_message(
                1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0).pack(wrong), vehicle)  # NAV_LAND
            third.sendto(to_vehicle_replays[i], vehicle)
        fake = _mav(sysid=1, compid=1)
        fake_wrong = _mav(OTHER_KEY, sysid=1, compid=1, link_id=7)
        junk = []
        for i in range(K):
            junk.append(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(fake))
            junk.append(mavlink2.MAVLink_local_position_ned_message(
                1, 9.0, 9.0, -9.0, 0, 0, 0).pack(fake_wrong))
            junk.append(to_companion_replays[i])
        for f in junk:
            third.sendto(f, companion)
        for f in junk:
            sim._transport._sock.sendto(f, companion)
        time.sleep(0.5)
        report["vehicle_after"] = sim.counters()
        report["link_after"] = (link.counters, dict(link.signing_counters))
        report["replay_frames_to_companion"] = len(to_companion_replays)
    finally:
        third.close()
        done.set()


@pytest.mark.slow
def test_signed_lockstep_flight_passes_and_third_party_frames_are_refused(tmp_path,
                                                                          monkeypatch):
    from ude_offboard.flight import simulated

    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    links: list = []
    real_fly = simulated.fly

    def fly_keeping_the_link(*a, **kw):
        opened = kw["on_link_open"]

        def on_open(link):
            links.append(link)
            opened(link)
            threading.Thread(target=_inject, args=(_RecordingVehicle.made[-1], links, done,
                                                   report), daemon=True).start()

        kw["on_link_open"] = on_open
        return real_fly(*a, **kw)

    done = threading.Event()
    report: dict = {}
    monkeypatch.setattr(simulated, "SimVehicle", _RecordingVehicle)
    monkeypatch.setattr(simulated, "fly", fly_keeping_the_link)
    res = simulated.fly_simulated(
        {"mission": "hover", "duration_s": 8.0, "output": "attitude",
         "signing_key_file": str(key_file), "log_path": str(tmp_path / "signed.mcap")},
        "hover", seed=0, lockstep=True)
    assert done.wait(10.0) and "error" not in report, report.get("error")
    assert res.passed, res.reason
    sim = _RecordingVehicle.made[-1]
    assert sim.signing and sim.counters()["rx_malformed"] == 0
    vb, va = report["vehicle_before"], report["vehicle_after"]
    assert va["rx_unsigned"] - vb["rx_unsigned"] == K
    assert va["rx_bad_signature"] - vb["rx_bad_signature"] == K
    assert va["rx_replayed"] - vb["rx_replayed"] == K
    assert va["commands"] == vb["commands"]  # the forged NAV_LAND never reached a handler
    (lc0, ls0), (lc1, ls1) = report["link_before"], report["link_after"]
    assert lc1.rx_foreign - lc0.rx_foreign == 3 * K  # the third socket: refused by the lock
    # Through the lock, every one of the 3 K frames fails the companion's signature check.
    assert ls1["rejected"] - ls0["rejected"] == 3 * K
    assert ls1["bad_signature"] - ls0["bad_signature"] == 2 * K
    assert ls1["unsigned"] == ls0["unsigned"]
