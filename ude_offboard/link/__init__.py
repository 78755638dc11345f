"""MAVLink edge of the companion: connections, vehicle profiles, the codec (the only place
units, frames and normalization change) and the offboard session state machine."""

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
from ude_offboard.link.session import (
    OffboardSession,
    SessionConfig,
    SessionEvent,
    SessionState,
)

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
