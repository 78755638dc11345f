"""Vehicle parameters that change what a setpoint means: read them before arming, refuse or fix.

ArduCopter reads SET_ATTITUDE_TARGET's `thrust` as a climb rate unless GUID_OPTIONS has bit 3
(value 8, "SetAttitudeTarget_ThrustAsThrust"), and with ATC_ANGLE_BOOST = 1 it divides that
thrust by the cosine of the tilt although the paper's F (eq. 13) already is the collective
thrust along -b3. Either one flies a different law from the one the companion computes, with no
error on the vehicle's side (measured on Copter 4.6.3 SITL: "mission complete" with a 565 mm
overshoot without bit 3). So the session reads them (PARAM_REQUEST_READ -> PARAM_VALUE) during
CONFIGURE and refuses to arm when one is wrong, naming the parameter, the value found and what
is needed; with `set_params` it sets the value (PARAM_SET) and only goes on once the vehicle's
PARAM_VALUE echo shows it (docs/design.md §9).

Pure: no I/O, no clock; `messages(now_s)` returns what to send, `on_value(msg)` takes every
PARAM_VALUE from the vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ude_offboard.link.connection import mavlink


@dataclass(frozen=True, slots=True)
class ParamRule:
    """A parameter whose value must satisfy `ok`; `fix` gives the value to set from the one
    found; `needed` says what is needed, for the refusal."""

    name: str
    ok: Callable[[float], bool]
    fix: Callable[[float], float]
    needed: str


def _thrust_as_thrust(v: float) -> bool:
    return int(v) & 8 == 8


GUID_OPTIONS_THRUST = ParamRule("GUID_OPTIONS", _thrust_as_thrust, lambda v: float(int(v) | 8),
                                "bit 3 (+8) set, so that thrust is thrust, not a climb rate")
ANGLE_BOOST_OFF = ParamRule("ATC_ANGLE_BOOST", lambda v: v == 0.0, lambda v: 0.0,
                            "0, so that the thrust is not divided by the cosine of the tilt")


class ParamCheck:
    """Reads each rule's parameter (resent every `retry_s`, `max_attempts` sends), then
    either passes, fails (`failure` says why) or, with `set_params`, sets the wrong ones and
    waits for their echo."""

    def __init__(self, rules: tuple[ParamRule, ...], set_params: bool, retry_s: float,
                 max_attempts: int) -> None:
        self.rules = {r.name: r for r in rules}
        self.set_params = set_params
        self.retry_s = retry_s
        self.max_attempts = max_attempts
        self.values: dict[str, float] = {}       # as last reported by the vehicle
        self.changed: list[str] = []             # "NAME old -> new", set by us
        self.failure: str | None = None
        self._types: dict[str, int] = {}
        self._wanted: dict[str, float] = {}      # PARAM_SET sent, echo awaited
        self._sends: dict[str, int] = {}
        self._next_s: dict[str, float] = {}

    @property
    def done(self) -> bool:
        return self.failure is not None or (
            not self._wanted and all(n in self.values for n in self.rules)
            and all(r.ok(self.values[n]) for n, r in self.rules.items()))

    def messages(self, now_s: float, target: tuple[int, int]) -> list[Any]:
        """The reads and sets due now."""
        out: list[Any] = []
        if self.failure is not None:
            return out
        for name in self.rules:
            if name in self.values and name not in self._wanted:
                continue
            if now_s < self._next_s.get(name, -math.inf):
                continue
            sends = self._sends.get(name, 0)
            if sends >= self.max_attempts:
                if name in self._wanted:
                    self.failure = (f"{name}: PARAM_SET to {self._wanted[name]:g} not taken "
                                    f"after {sends} attempts (the vehicle reports "
                                    f"{self.values[name]:g})")
                else:
                    self.failure = (f"{name}: no PARAM_VALUE answer after {sends} attempts; "
                                    "cannot tell what the setpoint would mean")
                return []
            self._sends[name] = sends + 1
            self._next_s[name] = now_s + self.retry_s
            pid = name.encode()
            if name in self._wanted:
                out.append(mavlink.MAVLink_param_set_message(
                    target[0], target[1], pid, self._wanted[name],
                    self._types.get(name, mavlink.MAV_PARAM_TYPE_REAL32)))
            else:
                out.append(mavlink.MAVLink_param_request_read_message(
                    target[0], target[1], pid, -1))
        return out

    def on_value(self, msg: Any) -> None:
        """A PARAM_VALUE from the vehicle (of any parameter)."""
        pid = msg.param_id
        name = (pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)).rstrip(
            "\x00")
        rule = self.rules.get(name)
        value = float(msg.param_value)
        if rule is None or not math.isfinite(value) or self.failure is not None:
            return
        self.values[name] = value
        self._types[name] = int(msg.param_type)
        if name in self._wanted:
            if rule.ok(value):
                del self._wanted[name]
            return
        if rule.ok(value):
            return
        if not self.set_params:
            self.failure = (f"{name} = {value:g} on the vehicle; needed: {rule.needed} "
                            "(set it, or fly with --set-params)")
            return
        new = rule.fix(value)
        self.changed.append(f"{name} {value:g} -> {new:g}")
        self._wanted[name] = new
        self._sends[name] = 0
        self._next_s[name] = -math.inf
