"""The vehicle's end of the MAVLink 2 wire, all through pymavlink: identity, framing, parsing.

The vehicle is sysid 1, compid 1, as PX4 (docs/px4-compat.md). Frames go out through one
pymavlink `MAVLink` object whose `send` packs a frame, writes it to a file-like (the
endpoint's outbox, which transport.py sends in datagrams) and advances the sequence number
by one per frame, mod 256, so a receiver can count what it lost; it counts from 0 at boot,
so a lockstep run is byte-for-byte repeatable.

Each incoming datagram is parsed on its own, on a parser whose state is reset first: a
datagram that is not a whole number of valid frames of known messages is rejected whole,
and cannot spoil the next one (an unknown id cannot be checked: it has no CRC extra). With
MAVLink 2 signing (signing.py) every frame must also pass pymavlink's signature check;
`rejected_by` then tells a datagram the signing check refused from a malformed one.
"""

from __future__ import annotations

from operator import itemgetter
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

SYSID, COMPID = 1, 1
_MIN_FRAME = mavlink2.HEADER_LEN_V2 + 2  # header and CRC, no payload
_SAT = mavlink2.MAVLink_set_attitude_target_message
_SAT_CRC_EXTRA = bytes((_SAT.crc_extra,))
# Each constructor argument's (start, length) in the unpacked payload, from pymavlink's own
# tables (its fields are numbers: no string to terminate); `_sat_args` picks them all out of
# the unpacked payload in one call (an array as a tuple, made a list as pymavlink's decode
# makes it: the names in `_SAT_ARRAYS`).
_SAT_FIELDS = tuple((sum(_SAT.lengths[:o]), _SAT.lengths[o]) for o in _SAT.orders)
_sat_args = itemgetter(*[i if n == 1 else slice(i, i + n) for i, n in _SAT_FIELDS])
_SAT_ARRAYS = tuple(name for name, (_, n) in zip(_SAT.fieldnames, _SAT_FIELDS, strict=True)
                    if n > 1)


class FrameSink(Protocol):
    def write(self, frame: bytes, /) -> object: ...


def sender(out: FrameSink) -> mavlink2.MAVLink:
    """The vehicle's sending MAVLink object: `send(msg)` writes one frame to `out`."""
    return mavlink2.MAVLink(out, SYSID, COMPID)


class SignatureCheck(Protocol):
    """What the parser asks of the signing state (signing.Signing)."""

    @property
    def enabled(self) -> bool: ...

    def begin_datagram(self) -> None: ...

    def failure(self) -> str: ...


class DatagramParser:
    """pymavlink's parser, reset before each datagram. `rx` is its pymavlink object (the
    signing state attaches to it); `signing`, once set, is told of every datagram.

    A datagram that is one unsigned MAVLink 2 frame (how a companion sends each setpoint)
    skips pymavlink's byte-at-a-time stream state machine and goes straight to its
    `decode`, which makes the same checks. SET_ATTITUDE_TARGET, the one message of every
    lockstep tick, takes `_set_attitude_target`: the steps of pymavlink's `decode` for that
    message alone, with pymavlink's CRC and the message's CRC extra, its unpacker, its field
    tables and its message class; the same result at a little over half the cost (about 3.5
    instead of 6 us), which the lockstep clock's speed needs (benchmarks/sim_lockstep.py)."""

    def __init__(self) -> None:
        self.rx = self._rx = mavlink2.MAVLink(None)
        self.signing: SignatureCheck | None = None
        self.rejected_by = ""  # why the last datagram was refused: "" framing, else signing

    def parse(self, data: bytes) -> list[mavlink2.MAVLink_message] | None:
        """Every message in `data`, or None when it is anything but whole valid (and, while
        signing, correctly signed) frames."""
        sg = self.signing
        if sg is None or not sg.enabled:
            self.rejected_by = ""
            return self._parse(data)
        sg.begin_datagram()
        msgs = self._parse_signed(data)
        self.rejected_by = sg.failure() if msgs is None else ""
        return msgs

    def _parse_signed(self, data: bytes) -> list[mavlink2.MAVLink_message] | None:
        """`_parse` with every frame through pymavlink's decode, the one place that checks a
        signature (the SET_ATTITUDE_TARGET shortcut does not)."""
        if (len(data) >= _MIN_FRAME and data[0] == mavlink2.PROTOCOL_MARKER_V2
                and data[2] in (0, mavlink2.MAVLINK_IFLAG_SIGNED)
                and len(data) == _MIN_FRAME + data[1]
                + (mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if data[2] else 0)):
            return self._decode_one(data)
        return self._parse_stream(data)

    def _decode_one(self, data: bytes) -> list[mavlink2.MAVLink_message] | None:
        """A datagram that is exactly one frame, through pymavlink's decode."""
        try:
            m = self._rx.decode(bytearray(data))
        except Exception:  # pymavlink raises MAVError and struct errors on bad frames
            return None
        return None if isinstance(m, mavlink2.MAVLink_unknown) else [m]

    def _parse(self, data: bytes) -> list[mavlink2.MAVLink_message] | None:
        rx = self._rx
        if (len(data) >= _MIN_FRAME and data[0] == mavlink2.PROTOCOL_MARKER_V2
                and data[2] == 0 and len(data) == _MIN_FRAME + data[1]):
            # magic, len, incompat, compat, seq, sysid, compid, id bits 0-15, id bits 16-23
            header = rx.mav20_unpacker.unpack(data[:mavlink2.HEADER_LEN_V2])
            if header[7] | header[8] << 16 == _SAT.id:
                return self._set_attitude_target(data, header)
            return self._decode_one(data)
        return self._parse_stream(data)

    def _parse_stream(self, data: bytes) -> list[mavlink2.MAVLink_message] | None:
        """Any other datagram: pymavlink's stream parser on a fresh state."""
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink2.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        try:
            msgs = rx.parse_buffer(data)
            leftover = rx.buf_len()
        except Exception:  # pymavlink raises on bad CRC, bad length, ... when not robust
            return None
        if not msgs or leftover or any(isinstance(m, mavlink2.MAVLink_unknown) for m in msgs):
            return None
        return msgs

    @staticmethod
    def _set_attitude_target(data: bytes, header: tuple) -> list[mavlink2.MAVLink_message] | None:
        crc = mavlink2.x25crc(data[1:-2] + _SAT_CRC_EXTRA)  # the frame, then the CRC extra
        if crc.crc != int.from_bytes(data[-2:], "little"):
            return None
        size = _SAT.unpacker.size
        t = _SAT.unpacker.unpack(data[mavlink2.HEADER_LEN_V2:-2].ljust(size, b"\0")[:size])
        m = _SAT(*_sat_args(t))
        for name in _SAT_ARRAYS:
            setattr(m, name, list(getattr(m, name)))
        _, mlen, incompat, compat, seq, sysid, compid, _, _ = header
        buf = bytearray(data)
        m._msgbuf = buf
        m._payload = buf[6:-2]  # as pymavlink's decode keeps it
        m._crc = crc.crc
        m._header = mavlink2.MAVLink_header(_SAT.id, incompat, compat, mlen, seq, sysid, compid)
        return [m]


def for_us(m: mavlink2.MAVLink_message, counters: dict[str, int], component: bool = True
            ) -> bool:
    """Addressed to this vehicle: target system 0 (broadcast) or ours, and with `component`
    also target component 0 or ours; a message without target fields is for everyone. One
    that is not is counted in `rx_not_for_us`."""
    ts = getattr(m, "target_system", 0)
    tc = getattr(m, "target_component", 0) if component else 0
    if ts in (0, SYSID) and tc in (0, COMPID):
        return True
    counters["rx_not_for_us"] += 1
    return False
