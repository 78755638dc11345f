"""FlightLogWriter: every MAVLink frame, the controller state and Foxglove poses to one MCAP file.

Layout (docs/design.md §6):

=========================== ================= ===============================================
topic                       message encoding  content
=========================== ================= ===============================================
/mavlink/raw/rx, raw/tx     ``mavlink``       the frame's exact wire bytes (v1 or v2, with the
                            (no schema)       signature if signed); lossless, used by replay
                                              and tlog export
/mavlink/rx/<NAME>, tx/...  ``json``          decoded fields + ``header`` {msgid, sysid,
                                              compid, seq}; JSON Schema "mavlink.<NAME>"
                                              generated from pymavlink (schemas.py)
/ude/state                  ``json``          controller internals per step (runner-defined:
                                              UDE estimates of eqs 12 and 31, q_r of eq 13,
                                              q_m and omega_m of eq 14, thrust, torque, ...);
                                              schema "ude.State" derived from the first record
/ude/events                 ``json``          {kind, text, ...}; schema "ude.Event"
/log                        ``json``          the same events as foxglove.Log (Log panel)
/pose/actual, /reference    ``json``          foxglove.PoseInFrame in frame "ned"
/reference/path             ``json``          foxglove.PosesInFrame: the planned path, once
/tf                         ``json``          foxglove.FrameTransform: world (ENU) -> ned at
                                              1 Hz; ned -> base_link with every actual pose,
                                              ned -> reference with every reference pose
=========================== ================= ===============================================

Schemas and channels are registered on first use, each schema once per file (two channels
of one type, /pose/actual and /pose/reference, rx and tx HEARTBEAT, share it). Non-finite
floats in JSON: see schemas.py.

Times are integer nanoseconds. ``log_time`` is the receive or send time (UNIX, given by the
caller). ``publish_time`` is the vehicle's time where the message has one: the caller's
``publish_time_ns``, else ``time_usec * 1000`` or ``time_boot_ms * 1_000_000`` of the message
(nanoseconds since the vehicle booted), else the log time. The raw frame and its decoded message
share both times.

Metadata records: ``ude_offboard`` (package, pymavlink and mcap versions, dialect, encodings),
then the caller's ``metadata`` (name -> {str: str}) and ``json_metadata`` (name -> any JSON-able
object, stored as {"encoding": "json", "json": text}; ``FlightLogContents.metadata_json`` reads
it back).

Crash safety: the chunk in progress is closed and written, and the file flushed, once
``flush_interval_s`` (default 0.5 s) has passed since the last flush in either the wall clock
(monotonic) or the log times. A flush costs about 1 ms (chunk compression and message index),
so it runs at the end-of-tick writes (``write_state``, ``write_pose``, ``write_event``), which
the runner makes after sending the setpoint, and not between receiving telemetry and sending.
``write_frame`` only queues the frame (encoded at the next end-of-tick write) and flushes only
once 1.5 x ``flush_interval_s`` has passed (logs without state records). A SIGKILL therefore
loses at most the last ~0.5 s (~0.75 s for frame-only logs); the reader recovers every complete
chunk of a truncated file. The check runs on writes, so an idle writer keeps its last data
buffered: call ``flush()`` when the loop pauses.

Two modes, one file. This class writes in the calling thread: the library's writer, the tlog
and ULog importers', the tests'. The flight runner uses ``BackgroundLogWriter``
(log/writer_process.py, docs/design.md §6), which does in the caller only what must be done
at the call (the argument checks, the records that copy caller-owned objects, a clock reading)
and sends the calls, a few ticks' in a batch, to a child process running this class on the file:
in a lockstep flight the log cost the control thread ~45 % of its CPU, and the vehicle and
the companion take turns, so the second core is the one real parallelism there is. For that
the work is split at the encoded records: ``check_options`` and the functions of
writer_calls.py (``metadata_record``, ``json_metadata_text``, ``encode_record``,
``event_records``, ``path_record``, the argument checks) build what the public methods
write, and ``write_state_record``, ``write_event_records``, ``write_path_record`` and
``write_json_metadata_text`` write it, so
both modes run the same code and the same calls give the same bytes. ``file`` writes to an
already open file (the child's, opened by its parent).
"""

from __future__ import annotations

import importlib
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, BinaryIO, Literal

from mcap import __version__ as mcap_version
from mcap.writer import CompressionType, Writer

from ude_offboard import __version__
from ude_offboard.errors import LogError
from ude_offboard.log import foxglove, schemas
from ude_offboard.log.foxglove import LogLevel
from ude_offboard.log.topics import (
    EVENTS_TOPIC,
    LOG_TOPIC,
    PATH_TOPIC,
    RAW_TOPIC,
    STATE_TOPIC,
    TF_TOPIC,
    TOOL_METADATA,
    Direction,
    decoded_topic,
)
from ude_offboard.log.writer_calls import (
    ClosingWriter,
    check_frame,
    check_time,
    encode_record,
    event_records,
    json_metadata_text,
    metadata_record,
    path_record,
    pose_topic,
)

RAW_ENCODING = "mavlink"
LOG_FORMAT_VERSION = "1"
MAX_PENDING = 64  # queued frames before they are encoded anyway

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def _vehicle_time_ns(msg: Any) -> int | None:
    t = getattr(msg, "time_usec", None)
    if isinstance(t, int):
        return t * 1000
    t = getattr(msg, "time_boot_ms", None)
    if isinstance(t, int):
        return t * 1_000_000
    return None


def check_options(compression: str, flush_interval_s: float, dialect: str) -> Any:
    """The writer's options checked; returns the dialect's pymavlink module."""
    if compression not in _COMPRESSION:
        raise LogError(
            f"compression: expected one of {sorted(_COMPRESSION)}, found {compression!r}"
        )
    if not flush_interval_s > 0:
        raise LogError(f"flush_interval_s: expected > 0, found {flush_interval_s!r}")
    try:
        return importlib.import_module(f"pymavlink.dialects.v20.{dialect}")
    except ImportError as e:
        raise LogError(f"dialect: expected a pymavlink v2 dialect, found {dialect!r}") from e


def _pymavlink_version() -> str:
    try:
        from importlib.metadata import version

        return version("pymavlink")
    except Exception:  # metadata missing in odd installs: not worth failing a flight
        return "unknown"


class FlightLogWriter(ClosingWriter):
    """Writes one flight's MCAP log. Thread-safe; use as a context manager.

    ``path``: the .mcap file (created or overwritten). ``metadata``: MCAP metadata records,
    name -> {key: value} with string values. ``json_metadata``: name -> JSON-able object (the
    resolved config, the vehicle profile, ...). ``flush_interval_s``: crash-loss bound (see the
    module docstring). ``chunk_size``: a chunk is also closed beyond this many bytes.
    ``compression``: "zstd", "lz4" or "none". ``dialect``: pymavlink v2 dialect used to decode
    frames written without a decoded message. ``file``: an open binary file to write instead
    of creating ``path`` (which then only names it in messages); closed by ``close()``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        *,
        json_metadata: Mapping[str, Any] | None = None,
        flush_interval_s: float = 0.5,
        chunk_size: int = 512 * 1024,
        compression: str = "zstd",
        dialect: str = "ardupilotmega",
        tf_interval_s: float = 1.0,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        file: BinaryIO | None = None,
    ) -> None:
        module = check_options(compression, flush_interval_s, dialect)
        self.path = os.fspath(path)
        self._mav = module.MAVLink(None)
        self._mav.robust_parsing = True
        self._dialect = dialect
        self._lock = threading.Lock()
        self._clock_ns = clock_ns
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        self._frame_flush_interval_ns = int(1.5 * flush_interval_s * 1e9)
        self._tf_interval_ns = int(tf_interval_s * 1e9)
        self._last_flush_clock = clock_ns()
        self._chunk_first_log_time: int | None = None
        self._last_tf_log_time: int | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[tuple[str, bytes], int] = {}  # (name, data) -> id: each once
        self._sequence: dict[int, int] = {}
        self._decoded_channel: dict[tuple[str, type], int] = {}
        self._pending: list[tuple[Direction, int, bytes, Any, int | None]] = []
        self._closed = False
        self.message_count = 0
        if file is not None:
            self._file = file
        else:
            try:
                self._file = open(self.path, "wb")
            except OSError as e:
                raise LogError(f"cannot create log file {self.path}: {e}",
                               path=str(self.path)) from e
        self._mcap = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
        )
        try:
            self._mcap.start(profile="", library=f"ude-offboard/{__version__}")
            self._mcap.add_metadata(
                TOOL_METADATA,
                {
                    "package": "ude-offboard",
                    "package_version": __version__,
                    "log_format_version": LOG_FORMAT_VERSION,
                    "pymavlink_version": _pymavlink_version(),
                    "mcap_version": mcap_version,
                    "mavlink_dialect": dialect,
                    "raw_encoding": "mavlink: exact MAVLink v1/v2 wire frame bytes",
                    "nonfinite_encoding": "field left out; top-level 'nonfinite' maps its "
                    "path to its value with NaN|Infinity|-Infinity as strings",
                    "publish_time": "vehicle time (time_usec or time_boot_ms, ns since boot) "
                    "where the message has one, else log time",
                },
            )
            for name, data in (metadata or {}).items():
                self._mcap.add_metadata(name, metadata_record(name, data))
            for name, obj in (json_metadata or {}).items():
                self._add_json_text(name, json_metadata_text(name, obj))
            self._file.flush()
        except BaseException:
            self._file.close()
            raise

    # -- metadata --------------------------------------------------------------------------
    def _add_json_text(self, name: str, text: str) -> None:
        self._mcap.add_metadata(name, {"encoding": "json", "json": text})

    def write_json_metadata(self, name: str, obj: Any) -> None:
        """Add one metadata record holding a JSON document (read with metadata_json(name));
        the flight's verdict is written so at its end."""
        self.write_json_metadata_text(name, json_metadata_text(name, obj))

    def write_json_metadata_text(self, name: str, text: str) -> None:
        """``write_json_metadata`` with the document already encoded (``json_metadata_text``)."""
        with self._lock:
            self._check_open()
            self._guard(self._add_json_text, name, text)

    # -- messages --------------------------------------------------------------------------
    def write_frame(
        self,
        direction: Direction,
        log_time_ns: int,
        frame: bytes | bytearray,
        msg: Any = None,
        publish_time_ns: int | None = None,
    ) -> None:
        """Log one MAVLink frame received ("rx") or sent ("tx").

        ``frame`` is the exact wire bytes; ``msg`` the pymavlink message decoded from it, if
        the caller has one (else the frame is decoded here; a frame that does not decode is
        kept on the raw topic only). The frame is queued and encoded at the next state, pose
        or event write (or after 64 frames, or 1.5 x ``flush_interval_s``), so the receive
        path pays about a microsecond; ``msg`` must not be changed afterwards.
        """
        check_frame(direction, log_time_ns, publish_time_ns)
        data = bytes(frame)
        with self._lock:
            self._check_open()
            pending = self._pending
            pending.append((direction, log_time_ns, data, msg, publish_time_ns))
            if (
                len(pending) >= MAX_PENDING
                or abs(log_time_ns - pending[0][1]) >= self._frame_flush_interval_ns
                or self._clock_ns() - self._last_flush_clock >= self._frame_flush_interval_ns
            ):
                self._drain()
                self._maybe_flush(log_time_ns, self._frame_flush_interval_ns)

    def _drain(self) -> None:
        """Encode and add the queued frames (lock held)."""
        pending = self._pending
        if not pending:
            return
        self._pending = []
        for direction, log_time_ns, data, msg, publish_time_ns in pending:
            if msg is None:
                msg = self._decode(data)
            if msg is not None and not type(msg).msgname:
                msg = None  # pymavlink's BAD_DATA and the like: raw topic only
            if publish_time_ns is None:
                vehicle_ns = _vehicle_time_ns(msg) if msg is not None else None
                publish_time_ns = log_time_ns if vehicle_ns is None else vehicle_ns
            raw_channel = self._channels.get(RAW_TOPIC[direction]) or self._raw_channel(
                RAW_TOPIC[direction]
            )
            self._guard(self._add, raw_channel, log_time_ns, publish_time_ns, data)
            if msg is not None:
                channel = self._decoded_channel.get((direction, type(msg)))
                if channel is None:
                    channel = self._register_decoded(direction, type(msg))
                payload = schemas.encode_json(schemas.mavlink_to_json_obj(msg))
                self._guard(self._add, channel, log_time_ns, publish_time_ns, payload)

    def write_state(
        self, log_time_ns: int, state: Mapping[str, Any], publish_time_ns: int | None = None
    ) -> None:
        """Log one control step's internals (a mapping of JSON-able values) on /ude/state."""
        self.write_state_record(log_time_ns, encode_record(state), publish_time_ns,
                                lambda: schemas.state_json_schema(state))

    def write_state_record(self, log_time_ns: int, payload: bytes,
                           publish_time_ns: int | None,
                           schema: Callable[[], Mapping[str, Any]]) -> None:
        """``write_state`` with the record already encoded (``encode_record``); ``schema``
        gives the channel's schema (``schemas.state_json_schema`` of the first record), asked
        for only when the channel is registered."""
        with self._lock:
            self._check_open()
            channel = self._channels.get(STATE_TOPIC)
            if channel is None:
                channel = self._register_json(STATE_TOPIC, "ude.State", schema())
            self._write_payload(channel, log_time_ns, payload, publish_time_ns)

    def write_event(self, log_time_ns: int, kind: str, text: str,
                    level: LogLevel = LogLevel.INFO, **fields: Any) -> None:
        """Log an event (mode drop, failsafe, stage change, ...) on /ude/events, and as a
        foxglove.Log of ``level`` named ``kind`` on /log."""
        self.write_event_records(log_time_ns,
                                 *event_records(log_time_ns, kind, text, level, fields))

    def write_event_records(self, log_time_ns: int, event: bytes, log: bytes) -> None:
        """``write_event`` with its two records already encoded (``event_records``)."""
        with self._lock:
            self._check_open()
            channel = self._channels.get(EVENTS_TOPIC)
            if channel is None:
                channel = self._register_json(EVENTS_TOPIC, "ude.Event", schemas.EVENT_SCHEMA)
            self._write_payload(channel, log_time_ns, event, None)
            channel = self._channels.get(LOG_TOPIC)
            if channel is None:
                channel = self._register_json(LOG_TOPIC, "foxglove.Log", foxglove.LOG_SCHEMA)
            self._write_payload(channel, log_time_ns, log, None)
            # events are rare and precious: never leave one in the buffer
            self._flush_now()

    def write_path(
        self, log_time_ns: int, poses: Sequence[tuple[Sequence[float], Sequence[float]]]
    ) -> None:
        """Log the planned path, (NED position, FRD -> NED q) pairs, as one
        foxglove.PosesInFrame (frame "ned") on /reference/path."""
        self.write_path_record(log_time_ns, path_record(log_time_ns, poses))

    def write_path_record(self, log_time_ns: int, payload: bytes) -> None:
        """``write_path`` with the record already encoded (``path_record``)."""
        with self._lock:
            self._check_open()
            channel = self._channels.get(PATH_TOPIC)
            if channel is None:
                channel = self._register_json(
                    PATH_TOPIC, "foxglove.PosesInFrame", foxglove.POSES_IN_FRAME_SCHEMA
                )
            self._write_payload(channel, log_time_ns, payload, None)

    def write_pose(
        self,
        log_time_ns: int,
        which: Literal["actual", "reference"],
        pos_ned_m: Sequence[float],
        q_wxyz: Sequence[float],
    ) -> None:
        """Log a foxglove.PoseInFrame (frame "ned") on /pose/actual or /pose/reference, and
        the same pose as the transform ned -> base_link or ned -> reference on /tf.

        The first pose, and then one per ``tf_interval_s`` of log time, also writes the
        world (ENU) -> ned transform on /tf.
        """
        topic = pose_topic(which)
        child = foxglove.BODY_FRAME if which == "actual" else foxglove.REFERENCE_FRAME
        with self._lock:
            self._check_open()
            tf_channel = self._channels.get(TF_TOPIC)
            if tf_channel is None:
                tf_channel = self._register_json(
                    TF_TOPIC, "foxglove.FrameTransform", foxglove.FRAME_TRANSFORM_SCHEMA
                )
            if (
                self._last_tf_log_time is None
                or abs(log_time_ns - self._last_tf_log_time) >= self._tf_interval_ns
            ):
                self._last_tf_log_time = log_time_ns
                self._write_json(
                    tf_channel, log_time_ns, foxglove.world_to_ned_transform(log_time_ns), None
                )
            self._write_json(
                tf_channel,
                log_time_ns,
                foxglove.ned_to_frame_transform(log_time_ns, child, pos_ned_m, q_wxyz),
                None,
            )
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._register_json(
                    topic, "foxglove.PoseInFrame", foxglove.POSE_IN_FRAME_SCHEMA
                )
            self._write_json(
                channel, log_time_ns, foxglove.pose_in_frame(log_time_ns, pos_ned_m, q_wxyz), None
            )

    def flush(self) -> None:
        """Close the chunk in progress and flush the file (what a crash can lose is now 0)."""
        with self._lock:
            if not self._closed:
                self._flush_now()

    def close(self) -> None:
        """Write the summary section and close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._drain()
                self._mcap.finish()
                self._file.flush()
            except OSError as e:
                raise LogError(f"cannot finish log file {self.path}: {e}",
                               path=str(self.path)) from e
            finally:
                self._file.close()

    # -- internals (called with the lock held) -----------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise LogError(f"log {self.path}: expected an open writer, found it closed",
                           path=str(self.path))

    def _guard(self, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except OSError as e:
            raise LogError(f"cannot write log file {self.path}: {e}", path=str(self.path)) from e

    def _decode(self, frame: bytes) -> Any:
        try:
            return self._mav.decode(bytearray(frame))
        except Exception:  # any malformed or unknown frame: raw topic only
            return None

    def _raw_channel(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._mcap.register_channel(
                topic,
                RAW_ENCODING,
                0,
                {"content": "exact MAVLink v1/v2 wire frame bytes", "dialect": self._dialect},
            )
            self._channels[topic] = channel
        return channel

    def _register_json(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        data = schemas.schema_bytes(schema)
        schema_id = self._schemas.get((schema_name, data))
        if schema_id is None:
            schema_id = self._mcap.register_schema(schema_name, "jsonschema", data)
            self._schemas[(schema_name, data)] = schema_id
        channel = self._mcap.register_channel(topic, "json", schema_id)
        self._channels[topic] = channel
        return channel

    def _register_decoded(self, direction: Direction, msg_class: type) -> int:
        topic = decoded_topic(direction, msg_class.msgname)
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._register_json(
                topic, f"mavlink.{msg_class.msgname}", schemas.mavlink_json_schema(msg_class)
            )
        self._decoded_channel[(direction, msg_class)] = channel
        return channel

    def _write_json(
        self,
        channel: int,
        log_time_ns: int,
        obj: Mapping[str, Any],
        publish_time_ns: int | None,
    ) -> None:
        self._write_payload(channel, log_time_ns, encode_record(obj), publish_time_ns)

    def _write_payload(
        self,
        channel: int,
        log_time_ns: int,
        payload: bytes,
        publish_time_ns: int | None,
    ) -> None:
        check_time(log_time_ns)
        if publish_time_ns is not None:
            check_time(publish_time_ns)
        self._drain()
        self._guard(
            self._add,
            channel,
            log_time_ns,
            log_time_ns if publish_time_ns is None else publish_time_ns,
            payload,
        )
        self._maybe_flush(log_time_ns, self._flush_interval_ns)

    def _add(self, channel: int, log_time_ns: int, publish_time_ns: int, data: bytes) -> None:
        seq = self._sequence.get(channel, 0)
        self._sequence[channel] = seq + 1
        self._mcap.add_message(channel, log_time_ns, data, publish_time_ns, seq & 0xFFFFFFFF)
        self.message_count += 1
        if self._chunk_first_log_time is None:
            self._chunk_first_log_time = log_time_ns

    def _maybe_flush(self, log_time_ns: int, interval_ns: int) -> None:
        first = self._chunk_first_log_time
        if (first is not None and abs(log_time_ns - first) >= interval_ns) or (
            self._clock_ns() - self._last_flush_clock >= interval_ns
        ):
            self._flush_now()

    def _flush_now(self) -> None:
        self._drain()
        self._guard(self._mcap.flush)
        self._chunk_first_log_time = None
        self._last_flush_clock = self._clock_ns()
