"""The foxglove.Log level of each flight event (`/log`, Foxglove's Log panel; docs/design.md §6).

The events themselves are the session's (`EventKind`), the verdict and the simulated
vehicle's ground contacts; each is logged once on `/ude/events` and once as a foxglove.Log
whose level lets the Log panel filter them: faults (mode drop, fail-stop) and a failed
verdict are errors, a ground contact a warning, a STATUSTEXT takes the level of its MAVLink
severity (the session writes it as "[severity] text"), the rest is information.
"""

from __future__ import annotations

import re

from ude_offboard.flight.verdict import GROUND_CONTACT_EVENT, VERDICT_EVENT, Verdict
from ude_offboard.link.session_events import FAULT_EVENTS, EventKind
from ude_offboard.log.foxglove import LogLevel

# MAV_SEVERITY: 0 EMERGENCY, 1 ALERT, 2 CRITICAL, 3 ERROR, 4 WARNING, 5 NOTICE, 6 INFO, 7 DEBUG
SEVERITY_LEVELS: dict[int, LogLevel] = {
    0: LogLevel.FATAL, 1: LogLevel.FATAL, 2: LogLevel.FATAL, 3: LogLevel.ERROR,
    4: LogLevel.WARNING, 5: LogLevel.INFO, 6: LogLevel.INFO, 7: LogLevel.DEBUG,
}
_SEVERITY = re.compile(r"\[(\d+)\]")
_PASSED = Verdict(passed=True).line()


def event_level(kind: str, text: str) -> LogLevel:
    """The Log panel level of an event of ``kind`` with ``text``."""
    if kind in FAULT_EVENTS:
        return LogLevel.ERROR
    if kind == VERDICT_EVENT:
        return LogLevel.INFO if text.startswith(_PASSED) else LogLevel.ERROR
    if kind == GROUND_CONTACT_EVENT:
        return LogLevel.WARNING
    if kind == EventKind.STATUSTEXT:
        m = _SEVERITY.match(text)
        return SEVERITY_LEVELS.get(int(m.group(1)), LogLevel.UNKNOWN) if m else LogLevel.UNKNOWN
    return LogLevel.INFO
