"""The vehicle's MessageCodec against pymavlink itself: for every message of numbers in the
dialect, the message it decodes from a frame pymavlink packed is pymavlink's, field for
field (wire.py)."""

from __future__ import annotations

import random
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.transport import Outbox
from sim_vehicle.wire import DatagramParser, codec, sender

NUMERIC = sorted((cls for cls in mavlink2.mavlink_map.values() if codec(cls.id) is not None),
                 key=lambda cls: cls.id)
INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767),
              "uint16_t": (0, 65535), "int32_t": (-2**31, 2**31 - 1),
              "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
              "uint64_t": (0, 2**64 - 1)}


def _value(rng: random.Random, ctype: str, zero: bool) -> float | int:
    if zero:
        return 0.0 if ctype in ("float", "double") else 0
    if ctype in ("float", "double"):
        x = rng.choice((rng.uniform(-1e3, 1e3), 0.0, -0.0, 1.5, float("nan"), float("inf")))
        return struct.unpack("<f", struct.pack("<f", x))[0] if ctype == "float" else x
    lo, hi = INT_RANGES[ctype]
    return rng.choice((lo, hi, 0, rng.randint(lo, hi)))


def _message(cls: type, rng: random.Random, zero: bool = False) -> mavlink2.MAVLink_message:
    """An instance with values of every field's type (all zero with `zero`), arrays as
    lists of their length, in the constructor's order."""
    order = {name: k for k, name in enumerate(cls.ordered_fieldnames)}
    args = []
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = cls.array_lengths[order[name]]
        args.append([_value(rng, ctype, zero) for _ in range(n)] if n else
                    _value(rng, ctype, zero))
    return cls(*args)


def _fields(m: mavlink2.MAVLink_message) -> list:
    """The field values as bytes where a float may be NaN (NaN != NaN)."""
    out = []
    for name in m.fieldnames:
        v = getattr(m, name)
        out.append((type(v).__name__, repr(v)))
    return out


@pytest.mark.parametrize("zero", [False, True])
def test_codec_decodes_every_message_of_numbers_as_pymavlink(zero: bool) -> None:
    assert len(NUMERIC) > 200
    rng = random.Random(3)
    theirs = Outbox()
    mav_theirs = sender(theirs)
    mav_theirs.seq = 250  # the sequence number wraps on the way
    parser, rx = DatagramParser(), mavlink2.MAVLink(None)
    for cls in NUMERIC:
        for _ in range(3):
            m = _message(cls, rng, zero)
            mav_theirs.send(m)
            got = parser.parse(theirs[-1])
            want = rx.decode(bytearray(theirs[-1]))
            assert got is not None and len(got) == 1, cls.msgname
            g = got[0]
            assert type(g) is type(want) and _fields(g) == _fields(want), cls.msgname
            assert (g.get_msgbuf(), g.get_payload(), g.get_crc(), g._signed) == \
                (want.get_msgbuf(), want.get_payload(), want.get_crc(), want._signed)
            gh, wh = g.get_header(), want.get_header()
            assert vars(gh) == vars(wh)


def test_codec_refuses_a_bad_crc_and_reads_extensions_the_definition_lacks() -> None:
    out = Outbox()
    mav = sender(out)
    mav.send(mavlink2.MAVLink_set_attitude_target_message(
        5, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, 0.3, 0.5))
    frame = out[-1]
    parser = DatagramParser()
    assert parser.parse(frame[:-1] + bytes((frame[-1] ^ 1,))) is None
    # A frame with three more payload bytes than pymavlink's definition (a newer sender's
    # extension): its CRC covers them; the fields pymavlink knows are decoded as pymavlink
    # decodes them.
    payload = frame[10:-2] + b"\x01\x02\x03"
    head = bytes((frame[0], len(payload))) + frame[2:10]
    crc = mavlink2.x25crc(head[1:] + payload + bytes((49,))).crc
    longer = head + payload + struct.pack("<H", crc)
    (m,) = parser.parse(longer)
    want = mavlink2.MAVLink(None).decode(bytearray(longer))
    assert _fields(m) == _fields(want) and m.get_msgbuf() == want.get_msgbuf()
