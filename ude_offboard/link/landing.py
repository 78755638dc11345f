"""The honest end: after our LAND, touchdown and disarm awaited (bounded) and reported.

Pure: `update()` takes the session's view of the vehicle (its MAV_LANDED_STATE, 0 when it
sends no EXTENDED_SYS_STATE, and whether its HEARTBEAT is armed) and says what happened. A
landing that ends otherwise (no disarm within the timeout, a disarm with EXTENDED_SYS_STATE
still in the air, a refused LAND, a lost vehicle) is `unconfirmed`, which no flight verdict
passes (docs/design.md §9).
"""

from __future__ import annotations

from ude_offboard.link.connection import mavlink


class LandingWatch:
    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.since: float | None = None      # when the vehicle began to land on our stop
        self.touchdown_seen = False          # EXTENDED_SYS_STATE ON_GROUND after our stop
        self.disarm_seen = False             # the HEARTBEAT disarmed after our stop
        self.unconfirmed: str | None = None  # why the landing was not confirmed

    @property
    def started(self) -> bool:
        return self.since is not None

    def start(self, now_s: float) -> None:
        self.since = now_s

    def update(self, now_s: float, landed_state: int, armed: bool
               ) -> tuple[list[str], str | None]:
        """(events to report, the text that ends the stop or None while it goes on)."""
        events: list[str] = []
        if not self.touchdown_seen and landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            self.touchdown_seen = True
            events.append("touchdown (EXTENDED_SYS_STATE on the ground)")
        if not armed:
            self.disarm_seen = True
            if not self.touchdown_seen:
                # No EXTENDED_SYS_STATE (ArduPilot does not send it): the disarm after a land
                # is the touchdown's only sign.
                self.touchdown_seen = landed_state == 0
            if not self.touchdown_seen:
                self.unconfirmed = "disarmed without a touchdown report"
                return events, "disarmed without a touchdown report"
            return events, "disarmed"
        if now_s - (self.since if self.since is not None else now_s) > self.timeout_s:
            return events, self.fail(f"no touchdown and disarm within {self.timeout_s:g} s")
        return events, None

    def fail(self, why: str) -> str:
        """The landing cannot be confirmed; the text that ends the stop."""
        self.unconfirmed = why
        return f"landing not confirmed: {why}"
