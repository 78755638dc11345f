"""How the vehicle's time advances: the realtime and lockstep clocks (docs/design.md §10).

A clock drives a `Ticker` (the endpoint) through control ticks: send the tick's telemetry,
take in datagrams, advance one control period (the physics sub-steps inside the plant).

- `Realtime`: one period per period of wall time; a loop that falls 0.25 s behind starts
  again from now (counted in `overruns`) instead of racing to catch up.
- `Lockstep`: after a tick's telemetry, wait for the next accepted setpoint (or a command
  that hands the flying to the autopilot, a LAND: the endpoint's `setpoint_arrived`), then
  advance; a tick with no setpoint due (the vehicle flies itself) ends at the next datagram,
  waited for `answer_wait_s` while the peer answers those ticks, else `free_tick_s`;
  after `timeout_s` of wall time without one, advance anyway (counted in
  `lockstep_timeouts`), so a dead companion still trips the offboard-loss failsafe. A tick
  whose telemetry had no ATTITUDE_QUATERNION (its rate lowered by SET_MESSAGE_INTERVAL)
  gives the companion nothing to answer and does not wait. Only datagrams up to the one
  that holds the setpoint are taken in, so a run with a fixed seed and a companion that
  answers every tick is deterministic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

OVERRUN_RESET_S = 0.25


class Ticker(Protocol):
    """What a clock drives."""

    def stopping(self) -> bool:
        """The vehicle is being stopped: return as soon as possible."""
        ...

    def begin_tick(self) -> bool:
        """Send this tick's telemetry and start waiting for its setpoint; True when the
        telemetry ended with ATTITUDE_QUATERNION (the message a companion answers)."""
        ...

    def receive(self, timeout_s: float, stop_at_setpoint: bool) -> bool:
        """Wait up to `timeout_s` (or less) for datagrams and handle them; with
        `stop_at_setpoint`, return right after the one that advanced the tick. True when a
        datagram came."""
        ...

    def setpoint_arrived(self) -> bool:
        """A setpoint that advances the tick was accepted since `begin_tick`."""
        ...

    def end_tick(self) -> None:
        """Advance one control period."""
        ...

    def count(self, name: str) -> None:
        """Add one to counter `name`."""
        ...


@dataclass(frozen=True)
class Realtime:
    period_s: float

    def run(self, v: Ticker) -> None:
        next_wall = time.monotonic()
        while not v.stopping():
            v.begin_tick()
            next_wall += self.period_s
            while not v.stopping():
                remaining = next_wall - time.monotonic()
                if remaining <= 0.0:
                    v.receive(0.0, stop_at_setpoint=False)
                    break
                v.receive(remaining, stop_at_setpoint=False)
            if time.monotonic() - next_wall > OVERRUN_RESET_S:
                next_wall = time.monotonic()
                v.count("overruns")
            v.end_tick()


@dataclass(frozen=True)
class Lockstep:
    timeout_s: float
    # A tick with no setpoint due ends at the first datagram, or after this long (wall), so a
    # vehicle that flies itself (landing after the companion's stop) runs at a few times real
    # time instead of flooding a companion that still reads its telemetry...
    free_tick_s: float = 0.0
    # ... and after this long while its peer answers such ticks (a lockstep companion sends a
    # datagram a tick while the vehicle lands: the landing then runs at the loop's pace, the
    # vehicle never ahead of the companion; docs/design.md §10).
    answer_wait_s: float = 0.0

    def run(self, v: Ticker) -> None:
        stopping, begin_tick, receive, arrived, end_tick = (
            v.stopping, v.begin_tick, v.receive, v.setpoint_arrived, v.end_tick)
        monotonic = time.monotonic
        free_s, answer_s = self.free_tick_s, max(self.answer_wait_s, self.free_tick_s)
        answering = False  # the last free tick was answered
        while not stopping():
            if not begin_tick():
                answering = receive(answer_s if answering else free_s, True)
                end_tick()
                continue
            deadline = monotonic() + self.timeout_s
            while not arrived() and not stopping():
                remaining = deadline - monotonic()
                if remaining <= 0.0:
                    v.count("lockstep_timeouts")
                    break
                receive(remaining, True)  # up to the datagram that holds the setpoint
            end_tick()
