"""MAVLink 2 signing on the vehicle's side of the wire (docs/px4-compat.md §13).

With a key (`SimVehicle(signing_key=...)`, `sim-vehicle --signing-key-file PATH`) every frame
the vehicle sends is signed, and every frame it receives must carry a valid signature with
a timestamp newer than the last one of its stream (link id, system, component), as the
MAVLink spec says; RADIO_STATUS alone may come unsigned (radios inject it). pymavlink does
the packing and the checks; this module adds what it leaves out:

- Timestamps per the spec: 10 us units since 1 January 2015, advanced with the wall clock,
  not only by one per frame, so a vehicle that has run for an hour does not look an hour
  old ("a new stream more than a minute behind") to a peer that joins late.
- The forged-future-timestamp guard the companion's Link has: pymavlink records a stream's
  timestamp before it verifies the signature, so one forged frame with a far-future
  timestamp would make every genuine frame after it "old". A frame that fails the check
  does not move its stream's timestamp.
- Why a frame was refused: unsigned, bad signature, or replayed (a timestamp not newer than
  its stream's, or a new stream more than a minute old), counted apart.
- SETUP_SIGNING (256): accepted from a correctly signed peer (a new key and initial
  timestamp; an all-zero key and timestamp 0 turn signing off, as the spec says), refused
  from an unsigned one and whenever the vehicle is not signing (PX4 takes it only over
  USB; a vehicle without a key cannot tell a peer's right to set one).

The key file is 64 hex digits, read by the companion's own reader
(`ude_offboard.config.read_signing_key`: one key file, one set of rules, for both ends).
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.telemetry import statustext
from sim_vehicle.wire import for_us
from ude_offboard.config import KEY_BYTES

EPOCH_2015_S = 1420070400  # the signing timestamp's epoch, in UNIX seconds
NEW_STREAM_MAX_AGE = 6_000_000  # 10 us units: a new stream at most one minute old (pymavlink)
SEV_INFO = 6
Message = mavlink2.MAVLink_message


def signing_timestamp(unix_s: float) -> int:
    """The MAVLink 2 signing timestamp of a UNIX time: 10 us units since 2015-01-01."""
    return max(0, int((unix_s - EPOCH_2015_S) * 100_000))


def _timestamp_of(msgbuf: bytearray) -> int:
    low, high = struct.unpack_from("<IH", msgbuf, len(msgbuf) - 12)
    return low | (high << 32)


class Signing:
    """The vehicle's signing state, shared by its sending and its parsing pymavlink objects
    (one `MAVLinkSigning`, as one pymavlink connection has: a timestamp received raises the
    next one sent). Without a key it does nothing and every frame is taken, as PX4 with
    signing off. `counters` receives rx_unsigned, rx_bad_signature, rx_replayed and
    setup_signing_accepted / _refused; `warn` reports a refusal (a rate-limited STATUSTEXT,
    GcsProtocol.warn), `send` queues a STATUSTEXT."""

    def __init__(self, key: bytes | None, tx: mavlink2.MAVLink, rx: mavlink2.MAVLink,
                 counters: dict[str, int], send: Callable[[Message], None],
                 warn: Callable[[str], None], clock: Callable[[], float] = time.time) -> None:
        if key is not None and (not isinstance(key, bytes) or len(key) != KEY_BYTES):
            raise ValueError(f"signing_key: expected {KEY_BYTES} bytes, found "
                             f"{type(key).__name__} of length {len(key)}")
        rx.signing = tx.signing
        self._state = tx.signing
        self._rx = rx
        self._check = rx.check_signature
        rx.check_signature = self._check_keeping_streams
        self._counters = counters
        self._send = send
        self._warn = warn
        self._clock = clock
        self._failure = ""
        self._set_key(key, 0)

    @property
    def enabled(self) -> bool:
        return self._state.secret_key is not None

    def handlers(self) -> dict[int, Callable[[Message, int], None]]:
        return {mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING: self.on_setup_signing}

    def before_send(self) -> None:
        """Keep the next timestamp at least the wall clock's (the spec's rule for senders)."""
        sg = self._state
        if sg.sign_outgoing:
            sg.timestamp = max(sg.timestamp, signing_timestamp(self._clock()))

    def begin_datagram(self) -> None:
        self._failure = ""
        # The local timestamp a new stream is judged against moves with the wall clock.
        self.before_send()

    def failure(self) -> str:
        """Why the signing check refused the datagram just parsed ("" if it did not)."""
        return self._failure

    def on_setup_signing(self, m: Message, t_us: int) -> None:
        if not for_us(m, self._counters):
            return
        if not self.enabled or not getattr(m, "_signed", False):
            self._counters["setup_signing_refused"] += 1
            self._warn("SETUP_SIGNING refused: not from a signed peer")
            return
        key = bytes(m.secret_key)
        self._set_key(None if not any(key) and m.initial_timestamp == 0 else key,
                      m.initial_timestamp)
        self._counters["setup_signing_accepted"] += 1
        self._send(statustext(SEV_INFO, "Signing key changed" if self.enabled
                              else "Signing disabled"))

    def _set_key(self, key: bytes | None, initial_timestamp: int) -> None:
        sg = self._state
        sg.secret_key = key
        sg.sign_outgoing = key is not None
        sg.allow_unsigned_callback = self._unsigned_ok if key is not None else None
        sg.timestamp = max(sg.timestamp, int(initial_timestamp))
        self.before_send()

    def _unsigned_ok(self, _mav: Any, msg_id: int) -> bool:
        if msg_id == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS:
            self._failure = ""
            return True
        self._failure = self._failure or "unsigned"  # a failed check already said why
        return False

    def _check_keeping_streams(self, msgbuf: bytearray, src_system: int,
                               src_component: int) -> bool:
        sg = self._state
        stream = (msgbuf[-13], src_system, src_component)
        before = sg.stream_timestamps.get(stream)
        local = sg.timestamp
        ok = self._check(msgbuf, src_system, src_component)
        if not ok:
            ts = _timestamp_of(msgbuf)
            replayed = ts <= before if before is not None else ts + NEW_STREAM_MAX_AGE < local
            self._failure = "replayed" if replayed else "bad_signature"
            if before is None:
                sg.stream_timestamps.pop(stream, None)
            else:
                sg.stream_timestamps[stream] = before
        return ok
