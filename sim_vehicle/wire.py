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

from collections.abc import Callable
from operator import itemgetter
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

SYSID, COMPID = 1, 1
_V2 = mavlink2.PROTOCOL_MARKER_V2
_HEADER_LEN = mavlink2.HEADER_LEN_V2
_MIN_FRAME = _HEADER_LEN + 2  # header and CRC, no payload
# pymavlink's x25crc (CRC-16/MCRF4XX) is fastcrc's `mcrf4xx` when installed (pymavlink
# requires it): called directly, without the wrapper object x25crc builds per frame.
_crc16: Callable[[bytes], int] = (getattr(mavlink2, "mcrf4xx", None)
                                  or (lambda buf: mavlink2.x25crc(buf).crc))


class MessageCodec:
    """pymavlink's `decode` of an unsigned MAVLink 2 frame of one message class whose fields
    are all numbers (no string to terminate), step by step from pymavlink's own tables: its
    CRC (x25crc) over the frame after the magic byte and then the class's CRC extra, the
    class's struct (`unpacker`) and field tables (`orders`, `lengths`), and its message
    class. Frames are packed by pymavlink alone. The same messages as pymavlink's decode
    (tests/sim/test_wire.py) at a third of the cost (3.5 instead of 9 us a setpoint), which
    the lockstep clock's speed needs: every tick decodes one setpoint
    (benchmarks/sim_lockstep.py)."""

    __slots__ = ("_arrays", "_crc_extra", "_id", "_pick", "_size", "_unpack", "_unpack_from",
                 "cls")

    def __init__(self, cls: type[mavlink2.MAVLink_message]) -> None:
        if "s" in cls.unpacker.format:
            raise ValueError(f"{cls.msgname} has a string field: it needs pymavlink's codec")
        self.cls = cls
        self._id = cls.id
        self._crc_extra = bytes((cls.crc_extra,))
        self._size = cls.unpacker.size
        self._unpack = cls.unpacker.unpack
        self._unpack_from = cls.unpacker.unpack_from
        # Each constructor argument's (start, length) in the unpacked tuple, as `decode`
        # finds it (an array as a list).
        fields = [(sum(cls.lengths[:o]), cls.lengths[o]) for o in cls.orders]
        items = [i if n == 1 else slice(i, i + n) for i, n in fields]
        self._pick: Callable[[tuple], tuple] | None = None  # None: the tuple is the arguments
        if fields != [(k, 1) for k in range(len(fields))]:
            self._pick = itemgetter(*items) if len(items) > 1 else (
                lambda t, one=itemgetter(items[0]): (one(t),))
        self._arrays = tuple(k for k, (_, n) in enumerate(fields) if n > 1)

    def decode(self, data: bytes, header: tuple) -> mavlink2.MAVLink_message | None:
        """The message of the unsigned frame `data` (`header`: its MAVLink 2 header as
        pymavlink's `mav20_unpacker` unpacks it), or None when its CRC is wrong."""
        crc = _crc16(data[1:-2] + self._crc_extra)
        if crc != data[-2] | data[-1] << 8:
            return None
        # The payload zero-padded to the struct's size (MAVLink 2 trims trailing zeros), or
        # its first `size` bytes (extensions the definition lacks are left out).
        size = self._size
        t = (self._unpack_from(data, _HEADER_LEN) if data[1] >= size
             else self._unpack(data[_HEADER_LEN:-2].ljust(size, b"\0")))
        cls = self.cls
        pick = self._pick
        if pick is None:
            m = cls(*t)
        else:
            args = pick(t)
            if self._arrays:
                args = list(args)  # type: ignore[assignment]
                for k in self._arrays:
                    args[k] = list(args[k])  # type: ignore[index]
            m = cls(*args)
        _, mlen, incompat, compat, seq, sysid, compid, _, _ = header
        buf = bytearray(data)
        m._msgbuf = buf
        m._payload = buf[6:-2]  # from byte 6, as pymavlink's decode keeps it
        m._crc = crc
        m._header = mavlink2.MAVLink_header(self._id, incompat, compat, mlen, seq, sysid, compid)
        return m


_CODECS: dict[int, MessageCodec | None] = {}


def codec(msg_id: int) -> MessageCodec | None:
    """The MessageCodec of a known message id whose fields are all numbers, else None."""
    try:
        return _CODECS[msg_id]
    except KeyError:
        cls = mavlink2.mavlink_map.get(msg_id)
        c = None if cls is None or "s" in cls.unpacker.format else MessageCodec(cls)
        _CODECS[msg_id] = c
        return c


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
    skips pymavlink's byte-at-a-time stream state machine: a message of numbers (every
    setpoint, SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET) goes to its MessageCodec,
    any other to pymavlink's `decode`; both make the same checks."""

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
        signature (a MessageCodec does not)."""
        if (len(data) >= _MIN_FRAME and data[0] == _V2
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
        if (len(data) >= _MIN_FRAME and data[0] == _V2 and data[2] == 0
                and len(data) == _MIN_FRAME + data[1]):
            # magic, len, incompat, compat, seq, sysid, compid, id bits 0-15, id bits 16-23
            header = rx.mav20_unpacker.unpack(data[:_HEADER_LEN])
            c = codec(header[7] | header[8] << 16)
            if c is None:
                return self._decode_one(data)
            try:
                m = c.decode(data, header)
            except Exception:  # a constructor that refuses the values, as in pymavlink's decode
                return None
            return None if m is None else [m]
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
