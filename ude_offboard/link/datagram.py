"""One UDP datagram -> its MAVLink messages: what pymavlink's stream parser gives on a fresh
state, for less of the control loop's time.

A MAVLink sender puts whole frames in a datagram. When every frame in it is an unsigned
MAVLink 2 frame, the datagram is split at each frame's length byte and each frame goes to
pymavlink's `decode`, which makes the parser's checks (magic, length, CRC with the message's
CRC extra): `parse_buffer`'s byte-at-a-time state machine, half the cost, is skipped. The
telemetry of every control tick (`SHORTCUT_MESSAGES`) goes further, through
`MessageShortcut`. Anything else (a signed or MAVLink 1 frame, junk, a partial frame; a
parser that checks signatures, has a callback or is not robust) takes `parse_buffer` on a
reset parser, so a bad datagram cannot spoil the next. Either way the messages (BAD_DATA
included), the parser's counters and the state it is left in are the same.
"""

from __future__ import annotations

from operator import itemgetter
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_header, x25crc

_V2 = mavlink.PROTOCOL_MARKER_V2
_HEADER = mavlink.HEADER_LEN_V2
_OVERHEAD = _HEADER + 2  # header and CRC: an unsigned frame without payload

SHORTCUT_MESSAGES = (  # every lockstep tick's three, and the two of every fourth tick
    mavlink.MAVLink_highres_imu_message,
    mavlink.MAVLink_local_position_ned_message,
    mavlink.MAVLink_attitude_quaternion_message,
    mavlink.MAVLink_servo_output_raw_message,
    mavlink.MAVLink_attitude_target_message,
)


class MessageShortcut:
    """pymavlink's `decode` of an unsigned MAVLink 2 frame of one message class whose fields
    are all numbers (no string to terminate), step by step from pymavlink's own tables: the
    CRC (its x25crc) over the frame after the magic byte and then the class's CRC extra; the
    payload zero-padded to the unpacker's size (MAVLink 2 trims trailing zeros) and unpacked
    by the class's unpacker; each constructor argument picked out by the class's `orders`
    and `lengths` (an array as a list); the class built; the frame, payload, CRC and header
    kept on the message as `decode` keeps them. About a third of `decode`'s cost."""

    __slots__ = ("_arrays", "_crc_extra", "_pick", "_size", "_unpack", "_unpack_from", "cls")

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        if "s" in cls.unpacker.format:
            raise ValueError(f"{cls.msgname} has a string field: it needs pymavlink's decode")
        self.cls = cls
        self._crc_extra = bytes((cls.crc_extra,))
        self._size = cls.unpacker.size
        self._unpack = cls.unpacker.unpack
        self._unpack_from = cls.unpacker.unpack_from
        # Each argument's (start, length) in the unpacked tuple, as `decode` finds it.
        fields = [(sum(cls.lengths[:o]), cls.lengths[o]) for o in cls.orders]
        items = [s if n == 1 else slice(s, s + n) for s, n in fields]
        self._pick: Any = None  # None: the unpacked tuple is the argument list
        if fields != [(k, 1) for k in range(len(fields))]:
            self._pick = itemgetter(*items) if len(items) > 1 else \
                (lambda t, one=itemgetter(items[0]): (one(t),))
        self._arrays = tuple(k for k, (_, n) in enumerate(fields) if n > 1)

    def decode(self, frame: bytes, header: tuple) -> Any | None:
        """The message of one unsigned MAVLink 2 `frame` of this class (`header`: its header
        as pymavlink's `mav20_unpacker` unpacks it), or None when its CRC is wrong."""
        crc = x25crc(frame[1:-2] + self._crc_extra).crc
        if crc != frame[-2] | frame[-1] << 8:
            return None
        _, mlen, incompat, compat, seq, sysid, compid, _, _ = header
        size = self._size
        if mlen >= size:
            t = self._unpack_from(frame, _HEADER)
        else:
            t = self._unpack(frame[_HEADER:-2] + bytes(size - mlen))
        cls = self.cls
        pick = self._pick
        if pick is None:
            m = cls(*t)
        else:
            args = pick(t)
            if self._arrays:
                args = list(args)
                for k in self._arrays:
                    args[k] = list(args[k])
            m = cls(*args)
        buf = bytearray(frame)
        m._msgbuf = buf
        m._payload = buf[6:-2]  # from byte 6, as pymavlink's decode keeps it
        m._crc = crc
        m._header = MAVLink_header(cls.id, incompat, compat, mlen, seq, sysid, compid)
        return m


_SHORTCUTS = {cls.id: MessageShortcut(cls) for cls in SHORTCUT_MESSAGES}


def parse_datagram(mav: mavlink.MAVLink, data: bytes) -> list[Any]:
    """Every message of one datagram (BAD_DATA for a frame that fails a check), as
    `mav.parse_buffer(data)` returns them on a reset parser ([] for its None)."""
    if data and mav.robust_parsing and mav.signing.secret_key is None and mav.callback is None:
        msgs = _whole_frames(mav, data)
        if msgs is not None:
            return msgs
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
    return mav.parse_buffer(data) or []


def _whole_frames(mav: mavlink.MAVLink, data: bytes) -> list[Any] | None:
    """The messages of a datagram of whole unsigned MAVLink 2 frames; None for any other.
    Without signing or a callback `decode` changes nothing on `mav`, so giving up half-way
    leaves no trace."""
    unpack_header = mav.mav20_unpacker.unpack_from
    shortcuts = _SHORTCUTS
    out: list[Any] = []
    bad = 0
    n = len(data)
    start = 0
    while start < n:
        if n - start < _OVERHEAD or data[start] != _V2 or data[start + 2]:
            return None  # not MAVLink 2, signed or flagged, or too short for a frame
        end = start + _OVERHEAD + data[start + 1]
        if end > n:
            return None
        frame = data[start:end]
        header = unpack_header(frame)
        shortcut = shortcuts.get(header[7] | header[8] << 16)
        m = None if shortcut is None else shortcut.decode(frame, header)
        if m is None:
            buf = bytearray(frame)
            try:
                m = mav.decode(buf)
            except mavlink.MAVError as exc:  # as parse_buffer's robust parsing reports it
                m = mavlink.MAVLink_bad_data(buf, exc.message)
                bad += 1
        out.append(m)
        start = end
    # What parse_buffer leaves after a run of whole MAVLink 2 frames.
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = _OVERHEAD
    mav.have_prefix_error = False
    mav.total_bytes_received += n
    mav.total_packets_received += len(out)
    mav.total_receive_errors += bad
    return out
