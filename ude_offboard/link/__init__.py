"""MAVLink edge of the companion: connections, vehicle profiles, the codec (the only place
units, frames and normalization change) and the offboard session state machine.

The names below are imported on first use (PEP 562), not with the package: the report and
the log readers need `link.session_events` alone, and importing the codec and connection
would load pymavlink's mavutil (a tenth of a second) for nothing (docs/design.md §7.2)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ude_offboard.lazy_exports import lazy_exports

_WHERE = {
    "TelemetryAssembler": "codec",
    "TelemetrySample": "codec",
    "actuator_target": "codec",
    "attitude_target": "codec",
    "decode_setpoint": "codec",
    "COMPANION_COMPONENT_ID": "connection",
    "DEFAULT_SOURCE_SYSTEM": "connection",
    "DIALECT": "connection",
    "ConnectionSpec": "connection",
    "Link": "connection",
    "LinkCounters": "connection",
    "mavlink": "connection",
    "parse_connection": "connection",
    "ARDUPILOT": "profiles",
    "PX4": "profiles",
    "VehicleProfile": "profiles",
    "get_profile": "profiles",
    "OffboardSession": "session",
    "SessionConfig": "session_config",
    "SessionEvent": "session_events",
    "SessionState": "session_events",
}

__all__ = [
    "ARDUPILOT",
    "COMPANION_COMPONENT_ID",
    "DEFAULT_SOURCE_SYSTEM",
    "DIALECT",
    "PX4",
    "ConnectionSpec",
    "Link",
    "LinkCounters",
    "OffboardSession",
    "SessionConfig",
    "SessionEvent",
    "SessionState",
    "TelemetryAssembler",
    "TelemetrySample",
    "VehicleProfile",
    "actuator_target",
    "attitude_target",
    "decode_setpoint",
    "get_profile",
    "mavlink",
    "parse_connection",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

if TYPE_CHECKING:
    from ude_offboard.link.codec import (
        TelemetryAssembler,
        TelemetrySample,
        actuator_target,
        attitude_target,
        decode_setpoint,
    )
    from ude_offboard.link.connection import (
        COMPANION_COMPONENT_ID,
        DEFAULT_SOURCE_SYSTEM,
        DIALECT,
        ConnectionSpec,
        Link,
        LinkCounters,
        mavlink,
        parse_connection,
    )
    from ude_offboard.link.profiles import ARDUPILOT, PX4, VehicleProfile, get_profile
    from ude_offboard.link.session import OffboardSession
    from ude_offboard.link.session_config import SessionConfig
    from ude_offboard.link.session_events import SessionEvent, SessionState
