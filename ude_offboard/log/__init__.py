"""MCAP flight logs (docs/design.md §6): writer, truncation-tolerant reader, tlog import/export.

The log stores what the controller of the paper (UDE position loop eqs 5-12, attitude loop eqs
15-31) saw and sent: every MAVLink frame both ways, the controller state per step, and for
Foxglove the actual and reference poses and frames, the planned path and the events.

The reader, the writer and the tlog converters are imported on first use (PEP 562): the report
reads a log and needs neither the writer nor pymavlink (docs/design.md §7.2).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ude_offboard.lazy_exports import lazy_exports
from ude_offboard.log.topics import (
    EVENTS_TOPIC,
    LOG_TOPIC,
    PATH_TOPIC,
    POSE_TOPIC,
    RAW_TOPIC,
    STATE_TOPIC,
    TF_TOPIC,
    decoded_topic,
)

_WHERE = {
    "ChannelInfo": "reader",
    "FlightLogContents": "reader",
    "LogMessage": "reader",
    "read_log": "reader",
    "export_tlog": "tlog",
    "import_tlog": "tlog",
    "FlightLogWriter": "writer",
}

__all__ = [
    "EVENTS_TOPIC",
    "LOG_TOPIC",
    "PATH_TOPIC",
    "POSE_TOPIC",
    "RAW_TOPIC",
    "STATE_TOPIC",
    "TF_TOPIC",
    "ChannelInfo",
    "FlightLogContents",
    "FlightLogWriter",
    "LogMessage",
    "decoded_topic",
    "export_tlog",
    "import_tlog",
    "read_log",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

if TYPE_CHECKING:
    from ude_offboard.log.reader import ChannelInfo, FlightLogContents, LogMessage, read_log
    from ude_offboard.log.tlog import export_tlog, import_tlog
    from ude_offboard.log.writer import FlightLogWriter
