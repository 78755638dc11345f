"""MAVLink connections: mavutil connection strings, validated, and a thin Link around
`pymavlink.mavutil.mavlink_connection` that forces MAVLink 2, drains frames without blocking
and shows every frame, both ways, to one hook (the flight log's raw topics, docs/design.md §6).

Connection strings (the mavutil forms):

| string | meaning |
|---|---|
| `udpin:HOST:PORT` | listen on HOST:PORT, reply to the senders (PX4 SITL sends to 14540) |
| `udpout:HOST:PORT` | send to HOST:PORT from an ephemeral port; replies come back to it |
| `udp:HOST:PORT` | mavutil's legacy form, the same as `udpin:` |
| `tcp:HOST:PORT` / `tcpin:HOST:PORT` | TCP client / TCP server |
| `/dev/ttyACM0[,BAUD]`, `serial:/dev/ttyACM0:BAUD`, `COM3` | serial (needs pyserial) |

Identity: the companion uses the vehicle's system id (1 by default, as MAVSDK's companion
does; MAVLink groups the components of one vehicle under one system id) and component id 191,
MAV_COMP_ID_ONBOARD_COMPUTER. PX4 and ArduPilot accept commands and setpoints from any sender.
"""

from __future__ import annotations

import errno
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# mavutil picks the wire protocol from this variable each time a dialect is set, so it has to
# be present before any connection is made.
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ude_offboard.errors import LinkError
from ude_offboard.link.datagram import parse_datagram

DIALECT = "ardupilotmega"
DEFAULT_SOURCE_SYSTEM = 1
COMPANION_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
DEFAULT_BAUD = 57600
_READ_SIZE = 4096
_UDP_MAX = 65535  # one whole datagram

FrameHook = Callable[[str, int, bytes, Any], None]
"""hook(direction "rx"|"tx", log_time_ns (UNIX ns), exact frame bytes, pymavlink message)."""

_HOST_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
_EXAMPLES = "udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, " \
            "/dev/ttyXXX[,BAUD] or serial:DEVICE[:BAUD]"


@dataclass(frozen=True, slots=True)
class ConnectionSpec:
    """A validated connection string. `device` is what mavutil is given."""

    kind: str  # "udpin" | "udpout" | "tcp" | "tcpin" | "serial"
    device: str
    host: str = ""
    port: int = 0
    baud: int = DEFAULT_BAUD


def _bad(url: str, why: str) -> LinkError:
    return LinkError(f"connection string: expected {_EXAMPLES}; found {url!r} ({why})", url=url)


def _parse_baud(url: str, text: str) -> int:
    if not text.isdigit() or int(text) <= 0:
        raise _bad(url, f"baud rate {text!r} is not a positive integer")
    return int(text)


def _is_ipv4(host: str) -> bool:
    parts = host.split(".")
    return len(parts) == 4 and all(p.isdigit() and int(p) <= 255 for p in parts)


def parse_connection(url: str) -> ConnectionSpec:
    """Validate a mavutil connection string; LinkError says what was expected and found."""
    if not isinstance(url, str) or not url.strip():
        raise _bad(str(url), "empty")
    url = url.strip()
    if "://" in url:
        scheme, _, rest = url.partition("://")
        host, _, port = rest.rpartition(":")
        hint = f"udpin:{host or '0.0.0.0'}:{port}" if scheme in ("udp", "udpin") else \
            f"{scheme}:{host}:{port}"
        raise _bad(url, f"a MAVSDK-style URL; the mavutil form is e.g. {hint}")

    serial_dev = None
    if url.startswith("serial:"):
        serial_dev, _, baud_s = url[len("serial:"):].partition(":")
    elif url.startswith("/") or re.match(r"^COM\d+", url, re.IGNORECASE):
        serial_dev, _, baud_s = url.replace(",", ":", 1).partition(":")
    if serial_dev is not None:
        if not serial_dev or ":" in serial_dev or "," in serial_dev:
            raise _bad(url, f"serial device {serial_dev!r} is not a device path")
        baud = _parse_baud(url, baud_s) if baud_s else DEFAULT_BAUD
        return ConnectionSpec("serial", serial_dev, baud=baud)

    kind, sep, rest = url.partition(":")
    if not sep or kind not in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        raise _bad(url, f"unknown connection type {kind!r}" if sep else "no type prefix")
    host, sep, port_s = rest.rpartition(":")
    if not sep:
        raise _bad(url, f"{kind}: needs HOST:PORT")
    if not host or not _HOST_RE.match(host) or (
            re.fullmatch(r"[\d.]+", host) and not _is_ipv4(host)):
        raise _bad(url, f"host {host!r} is not a hostname or IPv4 address")
    if not port_s.isdigit() or int(port_s) > 65535:
        raise _bad(url, f"port {port_s!r} is not an integer 0..65535")
    port = int(port_s)
    if kind == "udp":
        kind = "udpin"  # what mavutil does with the legacy form
    if port == 0 and kind not in ("udpin", "tcpin"):
        raise _bad(url, "port 0 only makes sense for a listening connection")
    return ConnectionSpec(kind, f"{kind}:{host}:{port}", host=host, port=port)


@dataclass(frozen=True, slots=True)
class LinkCounters:
    rx_frames: int = 0   # frames that parsed (handed to the hook and returned)
    rx_bad: int = 0      # BAD_DATA from the parser (CRC errors, garbage); never returned
    tx_frames: int = 0   # frames written
    tx_dropped: int = 0  # sends refused because a listening link has no peer yet
    rx_foreign: int = 0  # datagrams from an address other than the locked peer; dropped


class Link:
    """One MAVLink 2 connection. Not thread-safe: one loop owns it.

    `recv(timeout_s)` waits at most `timeout_s` for the first frame, then returns everything
    already received (never blocks on later frames). `send(msg)` packs with this link's
    system/component id and sequence. The hook sees each parsed rx frame as received
    (`msg.get_msgbuf()`) and each tx frame as written; BAD_DATA is counted, not shown.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int = DEFAULT_SOURCE_SYSTEM,
        source_component: int = COMPANION_COMPONENT_ID,
        hook: FrameHook | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        max_drain: int = 2000,
    ) -> None:
        for name, value in (("source_system", source_system),
                            ("source_component", source_component)):
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 255:
                raise LinkError(f"{name}: expected an integer 1..255, found {value!r}")
        self.spec = parse_connection(url)
        self.url = url
        self.hook = hook
        self.clock_ns = clock_ns  # the time the hook is given (the log's log_time)
        self._max_drain = max_drain
        self._rx = self._bad = self._tx = self._dropped = self._foreign = 0
        self.peer: tuple[str, int] | None = None  # the locked peer address (UDP), once set
        self.signed = False
        self._sources: dict[int, tuple[str, int]] = {}  # id(msg) -> its datagram's sender
        if self.spec.kind == "serial":
            try:
                import serial  # noqa: F401
            except ImportError as exc:
                raise LinkError(f"{url}: serial links need pyserial (pip install pyserial)",
                                url=url) \
                    from exc
        try:
            self._conn = mavutil.mavlink_connection(
                self.spec.device, baud=self.spec.baud, source_system=source_system,
                source_component=source_component, dialect=DIALECT, autoreconnect=False)
        except (OSError, ValueError) as exc:
            raise LinkError(f"could not open {url!r}: {exc}", url=url) from exc
        if self._conn.WIRE_PROTOCOL_VERSION != "2.0":
            self._conn.close()
            raise LinkError(f"{url}: expected MAVLink 2.0, found "
                            f"{self._conn.WIRE_PROTOCOL_VERSION}")
        self._closed = False

    @property
    def mav(self) -> Any:
        """The pymavlink MAVLink object (packing state, signing)."""
        return self._conn.mav

    @property
    def source_system(self) -> int:
        return int(self._conn.mav.srcSystem)

    @property
    def source_component(self) -> int:
        return int(self._conn.mav.srcComponent)

    @property
    def counters(self) -> LinkCounters:
        return LinkCounters(self._rx, self._bad, self._tx, self._dropped, self._foreign)

    def source_address(self, msg: Any) -> tuple[str, int] | None:
        """The sender of a message returned by the latest recv() (UDP links only)."""
        return self._sources.get(id(msg))

    def lock_peer(self, addr: tuple[str, int]) -> None:
        """From now on take datagrams only from `addr` and send only to it (UDP links): a
        third process on the network can neither feed the session nor receive setpoints."""
        self.peer = (str(addr[0]), int(addr[1]))
        if self.spec.kind == "udpin":
            self._conn.clients = {self.peer}
            self._conn.clients_last_alive = {self.peer: time.time()}

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) of a socket link (useful after binding port 0)."""
        sock = getattr(self._conn, "listen", None) or getattr(self._conn, "port", None)
        if sock is None or not hasattr(sock, "getsockname"):
            return None
        host, port = sock.getsockname()[:2]
        return str(host), int(port)

    def setup_signing(self, secret_key: bytes, *, link_id: int = 0,
                      allow_unsigned: bool = False) -> None:
        """MAVLink 2 signing: sign what we send; drop unsigned, wrongly signed and replayed
        frames (pymavlink checks the signature and that each stream's timestamps rise),
        except RADIO_STATUS, which radios inject unsigned (the MAVLink spec allows it)."""
        if not isinstance(secret_key, bytes) or len(secret_key) != 32:
            raise LinkError("signing key: expected 32 bytes, found "
                            f"{type(secret_key).__name__} of length {len(secret_key)}")

        def unsigned_ok(_mav: Any, msg_id: int) -> bool:
            return allow_unsigned or msg_id == mavlink.MAVLINK_MSG_ID_RADIO_STATUS

        self._conn.setup_signing(secret_key, sign_outgoing=True, link_id=link_id,
                                 allow_unsigned_callback=unsigned_ok)
        mav = self._conn.mav
        check = mav.check_signature

        def check_keeping_streams(msgbuf: bytearray, src_system: int, src_component: int
                                  ) -> bool:
            # pymavlink records a stream's timestamp before it verifies the signature, so one
            # forged frame with a far-future timestamp would make every genuine frame after
            # it "old". A frame that fails the check must not move its stream's timestamp.
            stream = (msgbuf[-13], src_system, src_component)
            before = mav.signing.stream_timestamps.get(stream)
            ok = check(msgbuf, src_system, src_component)
            if not ok:
                if before is None:
                    mav.signing.stream_timestamps.pop(stream, None)
                else:
                    mav.signing.stream_timestamps[stream] = before
            return ok

        mav.check_signature = check_keeping_streams
        self.signed = True

    @property
    def signing_counters(self) -> dict[str, int]:
        """Frames accepted and refused by the signature check (all 0 when not signing)."""
        sg = self._conn.mav.signing
        return {"good": sg.goodsig_count, "bad_signature": sg.badsig_count,
                "unsigned": sg.unsigned_count, "rejected": sg.reject_count}

    def _drain(self, out: list[Any]) -> None:
        # The connection's own recv (it also learns udpin peers) and the dialect's parser;
        # mavutil's recv_msg would add per-message bookkeeping this loop does not use.
        conn = self._conn
        mav = conn.mav
        hook = self.hook
        udp = self.spec.kind in ("udpin", "udpout")
        for _ in range(self._max_drain):
            addr = None
            try:
                if udp:
                    data, addr = self._recv_datagram()
                else:
                    data = conn.recv(_READ_SIZE)
            except OSError as exc:
                raise LinkError(f"{self.url}: receive failed: {exc}", url=self.url) from exc
            if addr is not None and self.peer is not None and addr != self.peer:
                self._foreign += 1
                continue
            if not data:
                return
            # A datagram holds whole frames: a truncated or junk one must not leave bytes in
            # the parser that spoil the next, genuine datagram (its first frame is often the
            # vehicle's HEARTBEAT); parse_datagram parses each on a fresh parser state.
            msgs = parse_datagram(mav, data) if udp else mav.parse_buffer(data)
            if not msgs:
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self._bad += 1
                    continue
                self._rx += 1
                if addr is not None:
                    self._sources[id(msg)] = addr
                if hook is not None:
                    hook("rx", self.clock_ns(), bytes(msg.get_msgbuf()), msg)
                out.append(msg)

    def _recv_datagram(self) -> tuple[bytes, tuple[str, int] | None]:
        """One datagram and its sender, as mavutil's UDP recv reads it (a listening link
        learns its peers from them until a peer is locked)."""
        conn = self._conn
        try:
            data, addr = conn.port.recvfrom(_UDP_MAX)
        except BlockingIOError:
            return b"", None
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return b"", None
            raise
        addr = (str(addr[0]), int(addr[1]))
        if self.spec.kind == "udpin" and self.peer is None:
            conn.clients.add(addr)
            conn.clients_last_alive[addr] = time.time()
        return data, addr

    def recv(self, timeout_s: float = 0.0) -> list[Any]:
        """Frames received so far, waiting up to `timeout_s` for the first one."""
        self._check_open()
        self._sources.clear()
        out: list[Any] = []
        self._drain(out)
        if out or timeout_s <= 0.0:
            return out
        deadline = time.monotonic() + timeout_s
        while not out:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            self._conn.select(remaining)
            self._drain(out)
        return out

    def send(self, msg: Any) -> bool:
        """Pack and write one message; False (and counted) if a listener has no peer yet."""
        self._check_open()
        if not self._has_peer():
            self._dropped += 1
            return False
        try:
            self._conn.mav.send(msg)
        except OSError as exc:
            raise LinkError(f"{self.url}: send failed: {exc}", url=self.url) from exc
        self._tx += 1
        if self.hook is not None:
            self.hook("tx", self.clock_ns(), bytes(msg.get_msgbuf()), msg)
        return True

    def write(self, frame: bytes) -> bool:
        """Write already-framed bytes unchanged (e.g. a logged frame being resent), so the
        original sender's ids, sequence and signature are kept. False if a listener has no
        peer yet. The hook sees them as "tx" with msg None."""
        self._check_open()
        if not self._has_peer():
            self._dropped += 1
            return False
        try:
            self._conn.write(bytes(frame))
        except OSError as exc:
            raise LinkError(f"{self.url}: write failed: {exc}", url=self.url) from exc
        self._tx += 1
        if self.hook is not None:
            self.hook("tx", self.clock_ns(), bytes(frame), None)
        return True

    def _has_peer(self) -> bool:
        """A listening link can only send once a peer has shown up."""
        if self.spec.kind == "udpin":
            return bool(self._conn.clients)
        if self.spec.kind == "tcpin":
            return self._conn.port is not None
        return True

    def _check_open(self) -> None:
        if self._closed:
            raise LinkError(f"{self.url}: link is closed", url=self.url)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._conn.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
