"""parse_datagram (link/datagram.py) against pymavlink's stream parser on a reset state, what
the Link ran on every datagram before: the same messages (class, every attribute and its type,
header, buffer, CRC), the same BAD_DATA, the same parser counters and state; and the Link's
counters and hook over real UDP."""

from __future__ import annotations

import random
import socket
import struct
import time
from typing import Any

import pytest

from ude_offboard.link.connection import Link, mavlink
from ude_offboard.link.datagram import SHORTCUT_MESSAGES, MessageShortcut, parse_datagram

KEY = bytes(range(32))


class _Sink:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, frame: bytes) -> None:
        self.frames.append(bytes(frame))


def sender(sysid: int = 1, compid: int = 1, *, signed: bool = False) -> mavlink.MAVLink:
    tx = mavlink.MAVLink(_Sink(), sysid, compid)
    if signed:
        tx.signing.secret_key = KEY
        tx.signing.sign_outgoing = True
        tx.signing.timestamp = 10**9
    return tx


def frames(tx: mavlink.MAVLink, *msgs: Any, v1: bool = False) -> list[bytes]:
    """Each message as the sender packs it (its sequence counting up)."""
    out = []
    for m in msgs:
        tx.send(m, force_mavlink1=v1)
        out.append(tx.file.frames[-1])
    return out


def receiver(*, signing: bool = False, allow_unsigned: bool = False) -> mavlink.MAVLink:
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True  # as mavutil sets it on every connection
    if signing:
        rx.signing.secret_key = KEY
        if allow_unsigned:
            rx.signing.allow_unsigned_callback = lambda _mav, _mid: True
    return rx


def reference(rx: mavlink.MAVLink, data: bytes) -> list[Any]:
    """What the Link did with each datagram before parse_datagram."""
    rx.buf = bytearray()
    rx.buf_index = 0
    rx.expected_length = mavlink.HEADER_LEN_V1 + 2
    rx.have_prefix_error = False
    return rx.parse_buffer(data) or []


def canon(v: Any) -> Any:
    """A value with its type, all the way down (a float by its bits: NaN equals itself)."""
    if isinstance(v, mavlink.MAVLink_header):
        return ("header", canon(vars(v)))
    if isinstance(v, dict):
        return {k: canon(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return (type(v).__name__, [canon(x) for x in v])
    if isinstance(v, float):
        return ("float", struct.pack("<d", v))
    return (type(v).__name__, v)


def parser_state(rx: mavlink.MAVLink) -> tuple:
    sg = rx.signing
    return (bytes(rx.buf), rx.buf_index, rx.expected_length, rx.have_prefix_error,
            rx.total_bytes_received, rx.total_packets_received, rx.total_receive_errors,
            sg.sig_count, sg.goodsig_count, sg.badsig_count, sg.unsigned_count,
            sg.reject_count, dict(sg.stream_timestamps), sg.timestamp)


def assert_same(got: list[Any], want: list[Any]) -> None:
    assert [type(m) for m in got] == [type(m) for m in want]
    for g, w in zip(got, want, strict=True):
        assert canon(vars(g)) == canon(vars(w)), g.get_type()
        assert bytes(g.get_msgbuf()) == bytes(w.get_msgbuf())
        assert (g.get_seq(), g.get_srcSystem(), g.get_srcComponent(), g.get_crc()) == \
            (w.get_seq(), w.get_srcSystem(), w.get_srcComponent(), w.get_crc())


def check(datagrams: list[bytes], **rx_options: Any) -> list[list[Any]]:
    """parse_datagram and the reference agree on every datagram of the sequence (each
    through its own parser, so the counters and signing state carry over as on a link)."""
    new, ref = receiver(**rx_options), receiver(**rx_options)
    out = []
    for data in datagrams:
        got, want = parse_datagram(new, data), reference(ref, data)
        assert_same(got, want)
        assert parser_state(new) == parser_state(ref)
        out.append(got)
    return out


# ---- the messages --------------------------------------------------------------------
def tick(rng: random.Random, t_ms: int, *, extensions: bool = False) -> list[Any]:
    """The vehicle's per-tick trio (extension fields zero: MAVLink 2 trims them)."""
    f = [rng.uniform(-20, 20) for _ in range(13)]
    return [
        mavlink.MAVLink_highres_imu_message(t_ms * 1000, *f, 0x1FF if extensions else 0,
                                            3 if extensions else 0),
        mavlink.MAVLink_local_position_ned_message(t_ms, *f[:6]),
        mavlink.MAVLink_attitude_quaternion_message(
            t_ms, 0.5, -0.5, 0.5, -0.5, *f[6:9],
            [0.1, 0.2, 0.3, 0.4] if extensions else [0.0, 0.0, 0.0, 0.0]),
    ]


def fifty_hz(rng: random.Random, t_ms: int) -> list[Any]:
    servos = [rng.randrange(1000, 2000) for _ in range(8)]
    return [
        mavlink.MAVLink_servo_output_raw_message(t_ms * 1000, 0, *servos, *([0] * 8)),
        mavlink.MAVLink_attitude_target_message(t_ms, 7, [1.0, 0.0, 0.0, 0.0],
                                                *[rng.uniform(-1, 1) for _ in range(4)]),
    ]


def others() -> list[Any]:
    return [
        mavlink.MAVLink_heartbeat_message(2, 12, 157, 393216, 4, 3),
        mavlink.MAVLink_statustext_message(6, b"Takeoff detected", 0, 0),
        mavlink.MAVLink_param_value_message(b"MC_ROLLRATE_P", 0.15, 9, 900, 17),
        mavlink.MAVLink_command_ack_message(511, 0, 0, 0, 0, 0),
        mavlink.MAVLink_timesync_message(0, 123456789),
        mavlink.MAVLink_extended_sys_state_message(0, 2),
        mavlink.MAVLink_autopilot_version_message(0xFFFF, 0x010E0000, 0, 0, 0, [1] * 8,
                                                  [0] * 8, [2] * 8, 0x26AC, 0x11, 42),
    ]


def unknown_frame(seq: int = 3) -> bytes:
    """A well-framed message whose id no dialect here knows (pymavlink returns it raw)."""
    mid = 12345
    assert mid not in mavlink.mavlink_map
    payload = bytes(range(1, 9))
    head = mavlink.MAVLink_header(mid, 0, 0, len(payload), seq, 1, 1).pack()
    crc = mavlink.x25crc(head[1:] + payload + b"\x00").crc
    return head + payload + struct.pack("<H", crc)


def flagged(frame: bytes, incompat: int) -> bytes:
    return frame[:2] + bytes((incompat,)) + frame[3:]


def corrupt(frame: bytes, at: int) -> bytes:
    b = bytearray(frame)
    b[at] ^= 0x5A
    return bytes(b)


def datagrams() -> dict[str, bytes]:
    rng = random.Random(7)
    tx, tx_v1, tx_signed = sender(), sender(), sender(signed=True)
    trio = frames(tx, *tick(rng, 1000))
    full = frames(tx, *fifty_hz(rng, 1005), *tick(rng, 1005, extensions=True))
    rare = frames(tx, *others())
    v1 = frames(tx_v1, *tick(rng, 1010), v1=True)
    signed = frames(tx_signed, *tick(rng, 1015))
    return {
        "tick": b"".join(trio),
        "tick with 50 Hz and extensions": b"".join(full),
        "rare messages": b"".join(rare),
        "one frame": trio[2],
        "signed": b"".join(signed),
        "v1": b"".join(v1),
        "v1 then v2": v1[0] + trio[1],
        "v2 then signed": trio[0] + signed[1],
        "crc error first": corrupt(trio[0], -1) + trio[1] + trio[2],
        "crc error in a payload": trio[0] + corrupt(trio[1], 14) + trio[2],
        "crc error in a rare message": corrupt(rare[1], 12) + rare[2],
        "bad header byte": corrupt(trio[2], 5) + trio[0],
        "truncated": b"".join(trio)[:-5],
        "truncated in the header": trio[0] + trio[1][:6],
        "length byte too long": trio[0][:1] + bytes((trio[0][1] + 4,)) + trio[0][2:],
        "length byte too short": trio[0][:1] + bytes((trio[0][1] - 4,)) + trio[0][2:] + trio[1],
        "junk": b"\x00garbage\x01",
        "junk then frames": b"\x11\x22\x33" + trio[0] + trio[1],
        "frames then junk": trio[0] + trio[1] + b"\xfd\x00",
        "magic only": b"\xfd",
        "unknown id": unknown_frame(),
        "unknown id among known": trio[0] + unknown_frame() + trio[2],
        "unknown incompat flag": flagged(trio[0], 0x02) + trio[1],
        "signed flag on an unsigned frame": flagged(trio[0], 0x01) + trio[1] + trio[2],
        "empty": b"",
    }


DATAGRAMS = datagrams()


@pytest.mark.parametrize("name", sorted(DATAGRAMS))
def test_each_datagram_parses_as_pymavlink_parses_it(name):
    check([DATAGRAMS[name]])


def test_a_sequence_with_junk_and_truncation_between_good_datagrams():
    good = DATAGRAMS["tick"]
    seq = []
    for name in sorted(DATAGRAMS):
        seq += [DATAGRAMS[name], good]
    out = check(seq)
    # a bad datagram never spoils the next: every good one yields its three messages
    assert all([m.get_type() for m in msgs] == ["HIGHRES_IMU", "LOCAL_POSITION_NED",
                                                "ATTITUDE_QUATERNION"] for msgs in out[1::2])


def test_the_fast_path_gives_the_messages_of_a_realistic_tick():
    msgs = check([DATAGRAMS["tick with 50 Hz and extensions"]])[0]
    assert [m.get_type() for m in msgs] == ["SERVO_OUTPUT_RAW", "ATTITUDE_TARGET",
                                            "HIGHRES_IMU", "LOCAL_POSITION_NED",
                                            "ATTITUDE_QUATERNION"]
    att = msgs[-1]
    assert type(att.repr_offset_q) is list and att.repr_offset_q == pytest.approx(
        [0.1, 0.2, 0.3, 0.4])
    assert type(msgs[1].q) is list and msgs[1].q == [1.0, 0.0, 0.0, 0.0]
    assert type(msgs[2].time_usec) is int and type(msgs[2].xacc) is float


def test_whole_unsigned_frames_skip_the_stream_parser():
    rx = receiver()

    def refused(*_args: Any) -> None:
        raise AssertionError("not the fast path")

    rx.parse_buffer = refused
    for name in ("tick", "tick with 50 Hz and extensions", "rare messages", "crc error first",
                 "unknown id among known"):
        parse_datagram(rx, DATAGRAMS[name])
    rx.decode = refused  # the tick's messages take the shortcut, not even decode
    assert len(parse_datagram(rx, DATAGRAMS["tick with 50 Hz and extensions"])) == 5


def test_bad_crc_is_bad_data_with_pymavlink_reason():
    msgs = check([DATAGRAMS["crc error first"]])[0]
    assert [m.get_type() for m in msgs] == ["BAD_DATA", "LOCAL_POSITION_NED",
                                            "ATTITUDE_QUATERNION"]
    assert "invalid MAVLink CRC" in msgs[0].reason


@pytest.mark.parametrize("allow_unsigned", [False, True])
def test_a_signing_parser_sees_every_datagram_as_before(allow_unsigned):
    names = ["signed", "tick", "v2 then signed", "signed", "crc error first", "rare messages"]
    check([DATAGRAMS[n] for n in names], signing=True, allow_unsigned=allow_unsigned)


def test_random_damage_to_real_datagrams():
    rng = random.Random(11)
    base = [DATAGRAMS[n] for n in ("tick", "tick with 50 Hz and extensions", "rare messages",
                                   "signed", "v1")]
    seq = []
    for _ in range(1500):
        b = bytearray(rng.choice(base))
        kind = rng.randrange(6)
        if kind == 0:
            b[rng.randrange(len(b))] = rng.randrange(256)
        elif kind == 1:
            del b[rng.randrange(1, len(b)):]
        elif kind == 2:
            b += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12)))
        elif kind == 3:
            b[0:0] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 4)))
        elif kind == 4:
            b += rng.choice(base)
        else:
            b[1] = rng.randrange(256)  # the first frame's length byte
        seq.append(bytes(b))
    check(seq)


def _random_frame(rng: random.Random, cls: type, mlen: int) -> bytes:
    payload = bytes(rng.randrange(256) for _ in range(mlen))
    head = mavlink.MAVLink_header(cls.id, 0, rng.randrange(2), mlen, rng.randrange(256),
                                  rng.randrange(1, 256), rng.randrange(256)).pack()
    crc = mavlink.x25crc(head[1:] + payload + bytes((cls.crc_extra,))).crc
    return head + payload + struct.pack("<H", crc)


def test_the_shortcut_decodes_every_number_only_message_as_pymavlink():
    """Not only the five it is used for: any message class without a string field, with
    random payloads (NaN and all), trimmed, whole and longer than the class knows."""
    rng = random.Random(3)
    rx = receiver()
    tried = 0
    for cls in mavlink.mavlink_map.values():
        if "s" in cls.unpacker.format:
            with pytest.raises(ValueError, match="string"):
                MessageShortcut(cls)
            continue
        shortcut = MessageShortcut(cls)
        size = cls.unpacker.size
        for mlen in {1, max(1, size - 3), size, size + 2}:
            if mlen > 255:
                continue
            frame = _random_frame(rng, cls, mlen)
            header = rx.mav20_unpacker.unpack_from(frame, 0)
            got = shortcut.decode(frame, header)
            assert_same([got], [rx.decode(bytearray(frame))])
            tried += 1
            assert shortcut.decode(corrupt(frame, len(frame) - 1), header) is None
    assert tried > 600
    assert all("s" not in cls.unpacker.format for cls in SHORTCUT_MESSAGES)


# ---- the Link over UDP -----------------------------------------------------------------
def test_link_counters_hook_and_messages_as_before():
    names = sorted(DATAGRAMS)
    seq = [d for n in names for d in (DATAGRAMS[n], DATAGRAMS["tick"]) if d]
    ref_rx = receiver()
    want = [m for d in seq for m in reference(ref_rx, d)]
    good = [m for m in want if m.get_type() != "BAD_DATA"]
    hooked: list[tuple] = []
    with Link("udpin:127.0.0.1:0", hook=lambda *a: hooked.append(a)) as link:
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        got: list[Any] = []
        try:
            for d in seq:
                raw.sendto(d, link.local_address)
            end = time.monotonic() + 5.0
            while link.counters.rx_frames + link.counters.rx_bad < len(want) and \
                    time.monotonic() < end:
                got += link.recv(timeout_s=0.05)
        finally:
            raw.close()
        c = link.counters
    assert_same(got, good)
    assert c.rx_frames == len(good)
    assert c.rx_bad == len(want) - len(good)
    assert [(h[0], h[2]) for h in hooked] == [("rx", bytes(m.get_msgbuf())) for m in good]
    assert all(h[3] is m for h, m in zip(hooked, got, strict=True))
