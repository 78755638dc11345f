"""What both log writers do at the call, in the caller's thread: the checks of the
arguments and the records encoded from what the caller owns (writer.py writes them;
writer_process.py sends them to the child that does, docs/design.md §6)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from types import TracebackType
from typing import Any, Self

from ude_offboard.errors import LogError
from ude_offboard.log import foxglove, schemas
from ude_offboard.log.foxglove import LogLevel
from ude_offboard.log.topics import POSE_TOPIC, RAW_TOPIC


def check_time(t_ns: object) -> None:
    """LogError unless ``t_ns`` is int nanoseconds in [0, 2**64) (an MCAP time)."""
    if not isinstance(t_ns, int) or isinstance(t_ns, bool) or not 0 <= t_ns < 2**64:
        raise LogError(f"time: expected int nanoseconds in [0, 2**64), found {t_ns!r}")


def check_frame(direction: str, log_time_ns: object, publish_time_ns: object) -> None:
    """LogError unless a frame's direction and times are ones ``write_frame`` takes."""
    if direction not in RAW_TOPIC:
        raise LogError(f"direction: expected 'rx' or 'tx', found {direction!r}")
    check_time(log_time_ns)
    if publish_time_ns is not None:
        check_time(publish_time_ns)


def pose_topic(which: str) -> str:
    """The topic of a ``write_pose``'s pose; LogError for another name."""
    topic = POSE_TOPIC.get(which)
    if topic is None:
        raise LogError(f"pose: expected 'actual' or 'reference', found {which!r}")
    return topic


def metadata_record(name: str, data: Mapping[str, str]) -> dict[str, str]:
    """An MCAP metadata record's content, checked to be str -> str."""
    for key, value in data.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise LogError(
                f"metadata {name!r}: expected str -> str, found {key!r}: {type(value).__name__}"
            )
    return dict(data)


def json_metadata_text(name: str, obj: Any) -> str:
    """The JSON text of a ``json_metadata`` record (keys sorted, finite numbers only)."""
    try:
        return json.dumps(obj, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise LogError(f"json metadata {name!r}: expected a finite JSON-able value: {e}") from e


def encode_record(obj: Mapping[str, Any]) -> bytes:
    """A JSON record's payload (schemas.encode_json); LogError for a value JSON cannot hold."""
    try:
        return schemas.encode_json(obj)
    except (TypeError, ValueError) as e:
        raise LogError(f"log record: expected JSON-able values, found {e}") from e


def event_records(log_time_ns: int, kind: str, text: str, level: LogLevel,
                  fields: Mapping[str, Any]) -> tuple[bytes, bytes]:
    """The payloads of one event: its /ude/events record and its foxglove.Log."""
    check_time(log_time_ns)
    event = encode_record({"kind": kind, "text": text, **fields})
    log = encode_record(foxglove.log_message(log_time_ns, LogLevel(level), text, kind))
    return event, log


def path_record(log_time_ns: int,
                poses: Sequence[tuple[Sequence[float], Sequence[float]]]) -> bytes:
    """The payload of the planned path's foxglove.PosesInFrame."""
    return encode_record(foxglove.poses_in_frame(log_time_ns, poses))


class ClosingWriter:
    """What both writers share as objects: ``with`` closes them; ``closed`` says so."""

    _closed: bool

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed
