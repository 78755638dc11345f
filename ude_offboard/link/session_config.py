"""The offboard session's configuration (its states and events: session_events.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ude_offboard.errors import ConfigError
from ude_offboard.link.codec import ATTITUDE_SOURCES
from ude_offboard.link.connection import COMPANION_COMPONENT_ID, DEFAULT_SOURCE_SYSTEM
from ude_offboard.link.profiles import ARM_ORDERS, OUTPUTS, Output

STOP_ACTIONS = ("land", "none")


def _check(key: str, value: object, ok: bool, expected: str) -> None:
    if not ok:
        raise ConfigError("session." + key, expected, value)


def _num(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


@dataclass(frozen=True)
class SessionConfig:
    output: str = Output.ATTITUDE       # Output: SET_ATTITUDE_TARGET or ..._ACTUATOR_...
    rate_hz: float = 200.0              # telemetry rate to request (the control rate)
    arm_order: str | None = None        # "mode_then_arm" | "arm_then_mode"; None: profile's
    prestream_s: float = 1.0            # setpoint stream before the mode request (>= 1 s)
    stale_s: float = 0.1                # no new telemetry tick (vehicle time advancing) -> stop
    min_rate_hz: float = 20.0           # new ticks over the last rate_window_s below -> stop
    rate_window_s: float = 1.0
    max_rtt_s: float = 0.5              # a TIMESYNC round trip longer than this -> fail-stop
    timesync_period_s: float = 1.0      # how often the round trip is measured
    retry_s: float = 0.5                # resend an unanswered command after this
    max_attempts: int = 5               # sends per command before giving up
    confirm_timeout_s: float = 3.0      # ACCEPTED but HEARTBEAT not showing it -> unanswered
    configure_timeout_s: float = 10.0   # usable telemetry must flow within this
    vehicle_timeout_s: float = 3.0      # vehicle HEARTBEAT silence -> lost
    heartbeat_period_s: float = 1.0
    rate_tolerance: float = 0.8         # a message at >= this x rate_hz counts as "at rate"
    request_rates: bool = True          # send SET_MESSAGE_INTERVAL in CONFIGURE
    attitude_source: str = "ATTITUDE_QUATERNION"  # or "ATTITUDE" (Euler) where AQ is missing
    position_max_age_s: float = 0.1     # LOCAL_POSITION_NED older than the attitude -> unusable
    stop_action: str = "land"           # "land" | "none"
    land_timeout_s: float = 30.0        # after LAND, touchdown and disarm within this
    set_params: bool = False            # set the profile's wrong setpoint parameters
    arming_delay_s: float | None = None  # motors idle after the arm; None: the profile's
    target_system: int = 0              # 0: the first autopilot that sends a HEARTBEAT
    source_system: int = DEFAULT_SOURCE_SYSTEM         # ours (must match the Link's)
    source_component: int = COMPANION_COMPONENT_ID

    def __post_init__(self) -> None:
        _check("output", self.output, self.output in OUTPUTS, f"one of {OUTPUTS}")
        object.__setattr__(self, "output", Output(self.output))
        _check("attitude_source", self.attitude_source, self.attitude_source in
               ATTITUDE_SOURCES, f"one of {ATTITUDE_SOURCES}")
        _check("arm_order", self.arm_order, self.arm_order is None or self.arm_order in
               ARM_ORDERS, f"one of {ARM_ORDERS}")
        _check("stop_action", self.stop_action, self.stop_action in STOP_ACTIONS,
               f"one of {STOP_ACTIONS}")
        _check("prestream_s", self.prestream_s, _num(self.prestream_s) and
               self.prestream_s >= 1.0, "a number >= 1.0 (PX4 needs a 1 s stream)")
        for key in ("rate_hz", "stale_s", "retry_s", "position_max_age_s", "confirm_timeout_s",
                    "configure_timeout_s", "vehicle_timeout_s", "heartbeat_period_s",
                    "min_rate_hz", "rate_window_s", "max_rtt_s", "timesync_period_s",
                    "land_timeout_s"):
            v = getattr(self, key)
            _check(key, v, _num(v) and v > 0, "a number > 0")
        _check("arming_delay_s", self.arming_delay_s, self.arming_delay_s is None or (
            _num(self.arming_delay_s) and 0 <= self.arming_delay_s <= 30),
            "a number of seconds in 0..30")
        _check("rate_tolerance", self.rate_tolerance, _num(self.rate_tolerance) and
               0 < self.rate_tolerance <= 1, "a number in (0, 1]")
        _check("max_attempts", self.max_attempts, isinstance(self.max_attempts, int) and
               not isinstance(self.max_attempts, bool) and self.max_attempts >= 1,
               "an integer >= 1")
        for key, lo in (("target_system", 0), ("source_system", 1), ("source_component", 1)):
            v = getattr(self, key)
            _check(key, v, isinstance(v, int) and not isinstance(v, bool) and lo <= v <= 255,
                   f"an integer {lo}..255")
