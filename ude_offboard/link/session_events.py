"""The offboard session's states and events: what the report, the verdicts and the log's
readers need of the session, without the link (pymavlink) behind it."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class SessionState(enum.StrEnum):
    WAIT_VEHICLE = "WAIT_VEHICLE"
    CONFIGURE = "CONFIGURE"
    PRESTREAM = "PRESTREAM"
    REQUEST_MODE = "REQUEST_MODE"
    ARMING = "ARMING"
    ACTIVE = "ACTIVE"
    STOPPING = "STOPPING"
    STOPPED = "STOPPED"
    FAILSTOP = "FAILSTOP"


STREAMING_STATES = frozenset({SessionState.PRESTREAM, SessionState.REQUEST_MODE,
                              SessionState.ARMING, SessionState.ACTIVE})

class EventKind(enum.StrEnum):
    """SessionEvent.kind (and the `/ude/events` topic's `kind`)."""

    STATE = "state"  # a state change: text "OLD -> NEW"
    VEHICLE = "vehicle"  # the vehicle was found / profile mismatch / heartbeat lost
    COMMAND = "command"  # a command was sent, acknowledged, refused or timed out
    TELEMETRY = "telemetry"  # telemetry rate report, staleness
    MODE = "mode"  # the vehicle's mode changed (from its HEARTBEAT)
    ARMED = "armed"  # the vehicle's armed state changed
    MODE_DROP = "mode_drop"  # left the offboard mode while ACTIVE
    FAILSTOP = "failstop"  # streaming stopped for a fault: text says why
    STOP = "stop"  # clean stop requested
    STATUSTEXT = "statustext"  # a STATUSTEXT from the vehicle


# The kinds that mean the flight went wrong (report and verdicts count them).
FAULT_EVENTS = (EventKind.MODE_DROP, EventKind.FAILSTOP)
EV_STATE, EV_VEHICLE, EV_COMMAND, EV_TELEMETRY = (
    EventKind.STATE, EventKind.VEHICLE, EventKind.COMMAND, EventKind.TELEMETRY)
EV_MODE, EV_ARMED, EV_MODE_DROP, EV_FAILSTOP = (
    EventKind.MODE, EventKind.ARMED, EventKind.MODE_DROP, EventKind.FAILSTOP)
EV_STOP, EV_STATUSTEXT = EventKind.STOP, EventKind.STATUSTEXT

@dataclass(frozen=True, slots=True)
class SessionEvent:
    t_s: float   # the `now_s` at which it happened
    kind: str
    text: str
