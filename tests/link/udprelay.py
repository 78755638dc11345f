"""A UDP relay on loopback between the simulated vehicle and the companion, for tests that
disturb the link: the vehicle sends to `port`, the relay forwards to the companion's port
and back to wherever the vehicle sent from. Subclasses decide what passes: `to_companion`
and `to_vehicle` return the datagrams to send for one received (none: dropped)."""

from __future__ import annotations

import socket
import threading


class UdpRelay:
    def __init__(self, companion_port: int, timeout_s: float = 0.1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(timeout_s)
        self.port = self.sock.getsockname()[1]
        self.companion = ("127.0.0.1", companion_port)
        self.vehicle: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def to_companion(self, data: bytes) -> list[bytes]:
        return [data]

    def to_vehicle(self, data: bytes) -> list[bytes]:
        return [data]

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            if addr == self.companion:
                if self.vehicle is not None:
                    for d in self.to_vehicle(data):
                        self.sock.sendto(d, self.vehicle)
                continue
            self.vehicle = addr
            for d in self.to_companion(data):
                self.sock.sendto(d, self.companion)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.sock.close()
