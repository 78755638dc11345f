"""read_log: the contents of a flight's MCAP log, also when the file is truncated.

The file is read front to back (record_scan.py; the summary section is not needed), so a
record cut anywhere (header, metadata, a chunk, the summary, the closing magic) is dropped
whole and never decoded half. Chunks are broken up with their CRC checked, so a damaged chunk
is skipped and reading goes on. Every message of every intact chunk is recovered; the result
says whether the file was complete, how many messages were recovered and where reading
stopped. A file that does not start with the MCAP magic raises LogError. ``topics=`` keeps
only the messages of some topics (the report reads two of a log's ~30).

Decoded JSON values (``LogMessage.value``) are parsed on first access, with the non-finite
floats of the log's JSON encoding restored (schemas.py); ``LogMessage.fields(keys)`` decodes
only some top-level keys (``state_records(fields=...)``: what the report and plots need of
the ~100 numbers of a state record). Raw MAVLink topics give the exact frame bytes
(``LogMessage.data``); ``FlightLogContents.mavlink()`` decodes them with pymavlink, which is
what a replay should feed to the link codec.
"""

from __future__ import annotations

import heapq
import importlib
import json
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.records import Channel, Header, Metadata, Schema, Statistics

from ude_offboard.errors import LogError
from ude_offboard.log.record_scan import MAGIC, Scanner, scan_records
from ude_offboard.log.schemas import decode_json, decode_json_fields
from ude_offboard.log.topics import (
    EVENTS_TOPIC,
    RAW_TOPIC,
    STATE_TOPIC,
    TOOL_METADATA,
    Direction,
    decoded_topic,
)


class LogMessage:
    """One logged message: times (int ns), per-channel sequence, payload, decoded value."""

    __slots__ = ("_json", "_value", "data", "log_time_ns", "publish_time_ns", "sequence", "topic")

    def __init__(
        self,
        topic: str,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int,
        data: bytes,
        is_json: bool,
    ) -> None:
        self.topic = topic
        self.log_time_ns = log_time_ns
        self.publish_time_ns = publish_time_ns
        self.sequence = sequence
        self.data = data
        self._json = is_json
        self._value: Any = None

    @property
    def value(self) -> Any:
        """The decoded JSON object (non-finite floats restored); None for raw topics."""
        if self._json and self._value is None:
            try:
                self._value = decode_json(self.data)
            except (ValueError, UnicodeDecodeError) as e:
                raise LogError(
                    f"{self.topic} at {self.log_time_ns} ns: expected JSON, found {e}"
                ) from e
        return self._value

    def fields(self, keys: Sequence[str]) -> dict[str, Any]:
        """The top-level ``keys`` of a JSON message (those it has), without decoding the
        rest when the message allows it (schemas.decode_json_fields)."""
        if self._value is not None:
            return {k: self._value[k] for k in keys if k in self._value}
        try:
            return decode_json_fields(self.data, keys)
        except (ValueError, UnicodeDecodeError) as e:
            raise LogError(
                f"{self.topic} at {self.log_time_ns} ns: expected JSON, found {e}"
            ) from e

    @property
    def direction(self) -> str | None:
        """ "rx" or "tx" for the MAVLink topics, else None."""
        parts = self.topic.split("/")  # "", "mavlink", "raw", "rx" | "", "mavlink", "rx", NAME
        if len(parts) != 4 or parts[1] != "mavlink":
            return None
        d = parts[3] if parts[2] == "raw" else parts[2]
        return d if d in ("rx", "tx") else None

    def __repr__(self) -> str:
        return (
            f"LogMessage({self.topic!r}, log_time_ns={self.log_time_ns}, "
            f"publish_time_ns={self.publish_time_ns}, {len(self.data)} bytes)"
        )


@dataclass(frozen=True)
class ChannelInfo:
    """A channel of the log: topic, encodings, schema name and parsed JSON Schema."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema: Any
    metadata: dict[str, str]


@dataclass
class FlightLogContents:
    """Everything read_log recovered from one file."""

    path: str
    profile: str = ""
    library: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[str, ChannelInfo] = field(default_factory=dict)
    by_topic: dict[str, list[LogMessage]] = field(default_factory=dict)
    # True when anything may be missing: no footer + closing magic, or a damaged chunk skipped
    truncated: bool = False
    damaged_chunks: int = 0  # chunks skipped because their CRC or compression was bad
    recovered_messages: int = 0
    expected_messages: int | None = None  # from the Statistics record, if it was reached
    bytes_total: int = 0
    bytes_recovered: int = 0  # offset just past the last complete record read
    error: str | None = None  # why reading stopped early, if it did

    @property
    def topics(self) -> list[str]:
        return sorted(self.by_topic)

    @property
    def summary(self) -> dict[str, int]:
        """Message count per topic."""
        return {topic: len(msgs) for topic, msgs in sorted(self.by_topic.items())}

    def messages(self, topic: str) -> list[LogMessage]:
        """The messages of one topic in file order (empty if the topic is absent)."""
        return self.by_topic.get(topic, [])

    def frames(self, direction: Direction) -> list[LogMessage]:
        """Raw frames received ("rx") or sent ("tx"); ``.data`` is the exact wire bytes."""
        return self.messages(RAW_TOPIC[direction])

    def mavlink(
        self,
        directions: Direction | Iterable[Direction] = ("rx", "tx"),
        dialect: str | None = None,
    ) -> Iterator[tuple[LogMessage, Any]]:
        """(raw LogMessage, pymavlink message) for every frame that decodes, from the exact
        raw bytes, in log-time order (rx first at equal times; ``LogMessage.direction`` tells
        which). ``directions``: "rx", "tx" or both."""
        name = dialect or self.metadata.get(TOOL_METADATA, {}).get(
            "mavlink_dialect", "ardupilotmega"
        )
        try:
            module = importlib.import_module(f"pymavlink.dialects.v20.{name}")
        except ImportError as e:
            raise LogError(f"dialect: expected a pymavlink v2 dialect, found {name!r}") from e
        mav = module.MAVLink(None)
        wanted = (directions,) if isinstance(directions, str) else tuple(directions)
        for d in wanted:
            if d not in RAW_TOPIC:
                raise LogError(f"direction: expected 'rx' or 'tx', found {d!r}")
        streams = [self.frames(d) for d in wanted]
        for m in heapq.merge(*streams, key=lambda item: item.log_time_ns):
            try:
                msg = mav.decode(bytearray(m.data))
            except Exception:  # malformed or unknown frame: only its raw bytes are usable
                continue
            yield m, msg

    def decoded(self, direction: Direction, name: str) -> list[LogMessage]:
        """Decoded JSON messages of one MAVLink type, e.g. decoded("rx", "ATTITUDE_QUATERNION")."""
        return self.messages(decoded_topic(direction, name))

    def state(self) -> list[LogMessage]:
        return self.messages(STATE_TOPIC)

    def state_records(self, fields: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """The decoded `/ude/state` records (one per control step), in log order; with
        ``fields``, only those keys of each (much faster: the report and plots use it)."""
        if fields is not None:
            return [m.fields(fields) for m in self.messages(STATE_TOPIC)]
        return [m.value for m in self.messages(STATE_TOPIC) if m.value is not None]

    def events(self) -> list[dict[str, Any]]:
        return [m.value for m in self.messages(EVENTS_TOPIC)]

    def metadata_json(self, name: str) -> Any:
        """The JSON document of a metadata record written as json_metadata; None if the log
        has no record of that name (LogError if it has one that is not JSON)."""
        record = self.metadata.get(name)
        if record is None:
            return None
        if "json" not in record:
            raise LogError(
                f"metadata {name!r}: expected a JSON metadata record, found keys {sorted(record)}"
            )
        try:
            return json.loads(record["json"])
        except ValueError as e:
            raise LogError(f"metadata {name!r}: expected JSON, found {e}") from e

    def describe(self) -> str:
        """One line: complete or truncated, and how much was recovered."""
        if not self.truncated:
            return f"{self.path}: complete, {self.recovered_messages} messages"
        expected = f" of {self.expected_messages}" if self.expected_messages is not None else ""
        return (
            f"{self.path}: truncated or incomplete ({self.error or 'no footer'}); recovered "
            f"{self.recovered_messages}{expected} messages from the first "
            f"{self.bytes_recovered} of {self.bytes_total} bytes"
        )


def read_log(path: str | os.PathLike[str], topics: Iterable[str] | None = None
             ) -> FlightLogContents:
    """Read a flight log; recovers every complete chunk of a truncated file.

    ``topics``: keep only the messages of these topics (the others are framed and counted,
    never decoded): what the report and the plots read of a log. Channels, metadata and the
    counts are those of the whole file either way.

    Raises LogError if the file cannot be opened or is not MCAP (including a file cut inside
    the 8-byte magic); never raises for a file truncated or damaged after the magic.
    """
    p = os.fspath(path)
    wanted = None if topics is None else frozenset(topics)
    try:
        f = open(p, "rb")
    except OSError as e:
        raise LogError(f"cannot open log {p}: {e}", path=str(p)) from e
    with f:
        try:
            size = os.fstat(f.fileno()).st_size
            head = f.read(len(MAGIC))
        except OSError as e:
            raise LogError(f"cannot read log {p}: {e}", path=str(p)) from e
        if head != MAGIC:
            if head and MAGIC.startswith(head):
                raise LogError(
                    f"{p}: expected an MCAP file, found only {len(head)} bytes of its magic "
                    "(file cut before any record)"
                )
            raise LogError(f"{p}: expected an MCAP file (magic {MAGIC!r}), found "
                           f"{head[:8]!r}", path=str(p))
        contents = FlightLogContents(path=p, bytes_total=size)
        try:
            _read_records(f, contents, wanted)
        except OSError as e:
            raise LogError(f"cannot read log {p}: {e}", path=str(p)) from e
    return contents


def _read_records(f: IO[bytes], out: FlightLogContents, wanted: frozenset[str] | None
                  ) -> None:
    channels: dict[int, tuple[str, bool, list[LogMessage]]] = {}  # id -> topic, json, list
    schemas: dict[int, Schema] = {}

    def keep(channel: Channel) -> bool:
        return wanted is None or channel.topic in wanted

    def on_message(channel_id: int, seq: int, log_time: int, publish_time: int,
                   data: bytes) -> None:
        topic, is_json, messages = channels[channel_id]
        messages.append(LogMessage(topic, log_time, publish_time, seq, data, is_json))

    def on_record(record: object) -> None:
        if isinstance(record, Channel):
            if record.id not in channels:
                messages: list[LogMessage] = []
                if keep(record):
                    messages = out.by_topic.setdefault(record.topic, [])
                channels[record.id] = (record.topic, record.message_encoding == "json",
                                       messages)
                _add_channel_info(out, record, schemas.get(record.schema_id))
        elif isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Metadata):
            out.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Statistics):
            out.expected_messages = record.message_count
        elif isinstance(record, Header):
            out.profile, out.library = record.profile, record.library

    def damaged(why: str) -> None:
        out.damaged_chunks += 1
        _note(out, f"damaged chunk skipped ({why})")

    scanner = Scanner(keep, on_message, on_record)
    read, footer_seen, error = scan_records(f, out.bytes_total, scanner, damaged)
    out.bytes_recovered = read
    out.recovered_messages = scanner.other_messages + sum(
        len(messages) for messages in out.by_topic.values())
    if error is not None:
        _note(out, error)
    out.truncated = not footer_seen or out.damaged_chunks > 0 or out.error is not None
    if out.truncated and out.error is None:
        out.error = "no footer"


def _note(out: FlightLogContents, text: str) -> None:
    out.error = text if out.error is None else f"{out.error}; {text}"


def _add_channel_info(out: FlightLogContents, channel: Channel, schema: Schema | None) -> None:
    parsed: Any = None
    if schema is not None and schema.encoding == "jsonschema":
        try:
            parsed = json.loads(schema.data)
        except ValueError:
            parsed = None
    out.channels[channel.topic] = ChannelInfo(
        topic=channel.topic,
        message_encoding=channel.message_encoding,
        schema_name=schema.name if schema is not None else "",
        schema_encoding=schema.encoding if schema is not None else "",
        schema=parsed,
        metadata=dict(channel.metadata),
    )
