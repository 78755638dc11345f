"""A flight's verdict: passed, or failed and why (docs/design.md §12).

A flight fails on
- a fail-stop of the session (stale or missing telemetry, an invalid command, a refused
  command, a mode drop, a lost vehicle, a link below its bounds, a geofence breach);
- a vehicle failsafe while the companion was in control (a STATUSTEXT that says so);
- unplanned ground contact during the mission: the vehicle reports itself on the ground
  (EXTENDED_SYS_STATE) after it was in the air, or the simulated vehicle touched the ground;
- the tilt limit held for longer than `tilt_limit_s` (the position loop asked for more than
  the vehicle may tilt: it is not tracking, it is saturated);
- a position error beyond `max_error_m` on the axes under position control;
- not finishing: neither the mission's end nor a clean stop;
- a landing not confirmed: after the stop's LAND, no touchdown and disarm within the bound.
The rules read only what the `/ude/state` records and `/ude/events` hold, so the verdict of a
log can be rebuilt from the log (report.py does, for logs that lack the verdict record).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ude_offboard.control.params import check_positive
from ude_offboard.control.sequence import TAKEOFF
from ude_offboard.link.session_events import EventKind

GROUND_CONTACT_EVENT = "ground_contact"  # /ude/events kind for a touchdown the vehicle reports
VERDICT_EVENT = "verdict"
FAILSAFE_WORDS = ("failsafe", "failure")  # a vehicle STATUSTEXT naming either is a failsafe
ON_GROUND = 1  # MAV_LANDED_STATE_ON_GROUND
IN_AIR_STATES = (2, 3, 4)  # MAV_LANDED_STATE_IN_AIR, _TAKEOFF, _LANDING


@dataclass(frozen=True)
class VerdictRules:
    max_error_m: float = 1.0  # `fly --max-error-m`
    tilt_limit_s: float = 1.0  # tilt at the limit for longer than this fails the flight

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_error_m", check_positive("--max-error-m",
                                                               self.max_error_m))
        object.__setattr__(self, "tilt_limit_s", check_positive("tilt_limit_s",
                                                                self.tilt_limit_s))


@dataclass
class Verdict:
    passed: bool
    reasons: list[str] = field(default_factory=list)
    max_error_m: float = 0.0
    longest_tilt_limited_s: float = 0.0
    ground_contacts: int = 0

    @property
    def word(self) -> str:
        return "passed" if self.passed else "failed"

    def as_dict(self) -> dict[str, Any]:
        return {"verdict": self.word, "passed": self.passed, "reasons": list(self.reasons),
                "max_error_m": self.max_error_m,
                "longest_tilt_limited_s": self.longest_tilt_limited_s,
                "ground_contacts": self.ground_contacts}

    def line(self) -> str:
        return f"verdict: {self.word}" + (f" ({'; '.join(self.reasons)})" if self.reasons else "")


class VerdictTracker:
    """Fed every `/ude/state` record and every event of a flight, in order."""

    def __init__(self, rules: VerdictRules | None = None) -> None:
        self.rules = rules or VerdictRules()
        self._reasons: list[str] = []
        self._max_err = 0.0
        self._max_err_t = math.nan
        self._tilt_since: float | None = None
        self._longest_tilt = 0.0
        self._was_in_air = False
        self._on_ground = False
        self._ground_contacts = 0

    def fail(self, why: str) -> None:
        """A reason to fail seen outside the records and events (e.g. the landing)."""
        if why not in self._reasons:
            self._reasons.append(why)

    def on_record(self, rec: Mapping[str, Any]) -> None:
        if not rec.get("active"):
            return
        t = float(rec["t_s"])
        ctrl = rec.get("controller") or {}
        tilt = bool(ctrl.get("tilt_limited"))
        if tilt:
            self._tilt_since = t if self._tilt_since is None else self._tilt_since
            held = t - self._tilt_since
            self._longest_tilt = max(self._longest_tilt, held)
            if held > self.rules.tilt_limit_s:
                self.fail(f"tilt at the limit for more than {self.rules.tilt_limit_s:g} s")
        else:
            self._tilt_since = None
        if ctrl.get("mode") == "position":
            modes = ctrl.get("axis_modes") or ("pos", "pos", "pos")
            pos, ref = rec["pos_ned_m"], rec["pos_ref_ned_m"]
            sq = 0.0  # over the axes under position control (a loop: no generator per record)
            for i in 0, 1, 2:
                if modes[i] == "pos":
                    sq += (ref[i] - pos[i]) ** 2
            err = math.sqrt(sq) if math.isfinite(sq) else math.inf
            if err > self._max_err:
                self._max_err, self._max_err_t = err, t
            if err > self.rules.max_error_m:
                self.fail(f"position error beyond {self.rules.max_error_m:g} m")
        landed = rec.get("landed_state", 0)
        if landed in IN_AIR_STATES:
            self._was_in_air, self._on_ground = True, False
        elif landed == ON_GROUND and self._was_in_air and not self._on_ground \
                and rec.get("stage_name") != TAKEOFF:
            self._on_ground = True
            self._ground_contact()

    def _ground_contact(self) -> None:
        self._ground_contacts += 1
        self.fail("unplanned ground contact")

    def on_event(self, ev: Mapping[str, Any], active: bool = True) -> None:
        kind, text = ev.get("kind"), str(ev.get("text", ""))
        if kind == EventKind.FAILSTOP:
            self.fail(f"fail-stop: {text}")
        elif kind == GROUND_CONTACT_EVENT:
            self._ground_contact()
        elif kind == EventKind.STATUSTEXT and active and any(
                w in text.lower() for w in FAILSAFE_WORDS):
            self.fail(f"vehicle failsafe: {text}")

    def verdict(self, finished: bool, why_not: str = "") -> Verdict:
        reasons = list(self._reasons)
        if not finished and not reasons:  # a failure already named is why it did not finish
            reasons.append(why_not or "the flight did not finish")
        return Verdict(passed=not reasons, reasons=reasons, max_error_m=self._max_err,
                       longest_tilt_limited_s=self._longest_tilt,
                       ground_contacts=self._ground_contacts)
