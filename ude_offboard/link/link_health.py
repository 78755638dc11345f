"""Measures of a link's health for the offboard session: message rates and the round trip.

No I/O: the session feeds the times (its own clock) and sends what `RoundTrip` asks for.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from ude_offboard.link.connection import mavlink


@dataclass
class RateMeter:
    """The rate of a message over its last 40 arrivals (vehicle time)."""

    times: deque[float] = field(default_factory=lambda: deque(maxlen=40))

    def add(self, t: float) -> None:
        self.times.append(t)

    def rate_hz(self) -> float:
        if len(self.times) < 5 or self.times[-1] <= self.times[0]:
            return 0.0
        return (len(self.times) - 1) / (self.times[-1] - self.times[0])


def slow_messages(meters: dict[str, RateMeter], rate_hz: float, tolerance: float) -> list[str]:
    """The messages arriving below `tolerance` x `rate_hz`, as report lines."""
    return [f"{name} at {m.rate_hz():.0f} Hz (vehicle time), requested {rate_hz:g} Hz"
            for name, m in meters.items() if m.rate_hz() < tolerance * rate_hz]


class RoundTrip:
    """TIMESYNC every `period_s`: the vehicle echoes our ts1, so now - ts1 is the round trip."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.rtt_s: float | None = None  # the latest measured round trip
        self._next_s = -math.inf

    def request(self, now_s: float) -> Any | None:
        """A TIMESYNC request when one is due, else None."""
        if now_s < self._next_s:
            return None
        self._next_s = now_s + self.period_s
        return mavlink.MAVLink_timesync_message(0, round(now_s * 1e9) or 1)

    def on_timesync(self, msg: Any, now_s: float) -> None:
        if msg.tc1 == 0:
            return  # a request, not an answer to ours
        sent_s = msg.ts1 * 1e-9
        if 0.0 <= now_s - sent_s < 60.0:  # an answer to one of ours (ts1 is our clock)
            self.rtt_s = now_s - sent_s
