"""The MCAP log's topic and metadata names, once (docs/design.md §6)."""

from __future__ import annotations

from typing import Literal

Direction = Literal["rx", "tx"]  # received from the vehicle / sent by the companion

RAW_TOPIC: dict[str, str] = {"rx": "/mavlink/raw/rx", "tx": "/mavlink/raw/tx"}  # exact frames
STATE_TOPIC = "/ude/state"  # one controller record per control step
EVENTS_TOPIC = "/ude/events"  # the session's events
LOG_TOPIC = "/log"  # the same events as foxglove.Log, for Foxglove's Log panel
POSE_TOPIC: dict[str, str] = {"actual": "/pose/actual", "reference": "/pose/reference"}
PATH_TOPIC = "/reference/path"  # the planned path, once, when the flight starts
TF_TOPIC = "/tf"  # world (ENU) -> ned, ned -> base_link, ned -> reference
TOOL_METADATA = "ude_offboard"  # the metadata record naming the writer and its dialect
# PX4's onboard topics `import FLIGHT.ulg --into LOG` adds by default (log/ulog_import.py)
ULOG_TOPICS = ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_rates_setpoint",
               "vehicle_local_position", "actuator_outputs", "actuator_motors",
               "estimator_status")
ESTIMATES = ("companion", "ulog")  # `report --estimate`: whose position and attitude


def decoded_topic(direction: Direction, name: str) -> str:
    """Topic of the decoded messages of one MAVLink message type."""
    return f"/mavlink/{direction}/{name}"
