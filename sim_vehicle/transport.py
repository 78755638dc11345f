"""The vehicle's UDP socket: mavutil-style connection strings, peers, datagrams in and out.

`udpout:HOST:PORT` sends there and listens on an ephemeral port; `udpin:HOST:PORT` (and
`udp:HOST:PORT`) listens there and sends to every peer that has sent a valid datagram, up
to 8. A newcomer never evicts a peer that is still talking: it takes the place of one
silent for `PEER_IDLE_S`, or goes unanswered (counted in `peers_refused`; mavutil's
bookkeeping, which this replaced, let 8 new source addresses push the real peer out).
`lock_peer` narrows this to one peer, the first that sent a valid datagram (udpout: the
address it sends to), whose datagrams alone are taken in (`admits`; docs/px4-compat.md
§13). Outgoing frames wait in an `Outbox` until a flush
packs them into datagrams of up to `MAX_DATAGRAM` bytes (PX4 also packs several frames per
datagram), so the frames of one control tick travel together. Reading is bounded per wake
so that a flood cannot starve the vehicle's clock.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

MAX_DATAGRAM = 1400  # bytes: frames are packed into datagrams up to this size
MAX_DATAGRAMS_PER_WAKE = 500
MAX_PEERS = 8
PEER_IDLE_S = 10.0  # wall seconds: a peer silent this long may give its place to a newcomer
WAIT_SLICE_S = 0.05  # the longest single wait, so that a stop is noticed promptly

Address = tuple[str, int]


@dataclass(frozen=True)
class ConnectSpec:
    kind: str  # "udpout" or "udpin"
    host: str
    port: int


def parse_connect(url: str) -> ConnectSpec:
    """mavutil-style `udpout:HOST:PORT`, `udpin:HOST:PORT` (`udp:` = udpin)."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udpin", "udp"):
        raise ValueError(f"connect: expected udpout:HOST:PORT or udpin:HOST:PORT, found {url!r}")
    try:
        port = int(parts[2])
    except ValueError:
        raise ValueError(f"connect: expected an integer port, found {parts[2]!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"connect: expected a port 0..65535, found {port}")
    return ConnectSpec("udpout" if parts[0] == "udpout" else "udpin", parts[1] or "0.0.0.0", port)


class Outbox(list[bytes]):
    """Frames waiting for the next flush; file-like, so pymavlink's `MAVLink.send` can
    write into it."""

    write = list.append


class UdpTransport:
    """One non-blocking UDP socket. `counters` receives tx_frames, tx_bytes, tx_errors and
    peers_refused. With `lock_peer`, one peer only (module docstring)."""

    def __init__(self, spec: ConnectSpec, counters: dict[str, int], lock_peer: bool = False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.spec = spec
        self._counters = counters
        self._clock = clock
        self._peers: list[Address] = []
        self._heard: dict[Address, float] = {}  # peer -> when it last sent a valid datagram
        self.lock_peer = bool(lock_peer)
        self.locked: Address | None = None  # the one peer heard, once locked
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            try:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            except OSError:
                pass
            if spec.kind == "udpin":
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((spec.host, spec.port))
            else:
                s.bind(("127.0.0.1" if spec.host.startswith("127.") else "0.0.0.0", 0))
                self._peers = [(spec.host, spec.port)]
                if self.lock_peer:  # the peer is the address we send to, as it will answer
                    self.locked = (socket.gethostbyname(spec.host), spec.port)
            s.setblocking(False)
        except OSError:
            s.close()
            raise
        self._sock = s

    @property
    def local_address(self) -> Address:
        return self._sock.getsockname()

    def close(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass

    def admits(self, addr: Address | None) -> bool:
        """Whether a datagram from `addr` is taken in at all: locked, only the peer's."""
        return self.locked is None or addr is None or addr == self.locked

    @property
    def peers(self) -> tuple[Address, ...]:
        return tuple(self._peers)

    def note_peer(self, addr: Address | None) -> None:
        """A valid datagram came from `addr`: with udpin, answer it from now on (if there is
        room, or a silent peer's place), and with `lock_peer` it becomes the only peer."""
        if addr is None or self.spec.kind != "udpin":
            return
        now = self._clock()
        if addr in self._heard:
            self._heard[addr] = now
            return
        if self.lock_peer:
            if self.locked is None:
                self.locked = addr
                self._peers = [addr]
                self._heard = {addr: now}
            return
        if len(self._peers) >= MAX_PEERS:
            idle = min(self._peers, key=self._heard.__getitem__)
            if now - self._heard[idle] < PEER_IDLE_S:
                self._counters["peers_refused"] += 1
                return
            self._peers.remove(idle)
            del self._heard[idle]
        self._peers.append(addr)
        self._heard[addr] = now

    def receive(self, timeout_s: float) -> Iterator[tuple[bytes, Address]]:
        """Wait up to `timeout_s` (at most `WAIT_SLICE_S`) for the socket to become
        readable, then yield what is waiting, at most `MAX_DATAGRAMS_PER_WAKE` datagrams."""
        try:
            r, _, _ = select.select([self._sock], [], [], min(max(timeout_s, 0.0), WAIT_SLICE_S))
        except (OSError, ValueError):  # closed by stop()
            return
        if not r:
            return
        for _ in range(MAX_DATAGRAMS_PER_WAKE):
            try:
                datagram = self._sock.recvfrom(65535)
            except OSError:  # nothing more waiting (BlockingIOError), or closed
                return
            yield datagram

    def send(self, frames: list[bytes]) -> None:
        """Send `frames` to every peer, packed into as few datagrams as fit."""
        if not frames:
            return
        chunks = [b"".join(frames)]
        if len(chunks[0]) > MAX_DATAGRAM:
            chunks = []
            cur: list[bytes] = []
            size = 0
            for f in frames:
                if cur and size + len(f) > MAX_DATAGRAM:
                    chunks.append(b"".join(cur))
                    cur, size = [], 0
                cur.append(f)
                size += len(f)
            chunks.append(b"".join(cur))
        c = self._counters
        for peer in self._peers:
            for chunk in chunks:
                try:
                    self._sock.sendto(chunk, peer)
                except OSError:
                    c["tx_errors"] += 1
                    continue
                c["tx_bytes"] += len(chunk)
            c["tx_frames"] += len(frames)
