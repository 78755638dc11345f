"""PX4's onboard log (ULog, .ulg) beside the companion's MCAP log (docs/design.md §6).

`import_ulog(FLIGHT.ulg, LOG.mcap)` (`ude-offboard import FLIGHT.ulg --into LOG.mcap`) adds the
flight stack's own topics to the companion's log, so one Foxglove view shows what the
companion sent and what PX4 did with it:

- `/px4/<topic>` (`/px4/<topic>/<instance>` for a second instance), JSON, one message per
  ULog sample, with a JSON Schema "px4.<topic>" made from the ULog's format definition:
  arrays (`q[0]`..`q[3]`) become lists, `bool` booleans, padding is dropped; NaN (PX4's
  "unset") is kept as the log's JSON encoding keeps it (schemas.py). By default the topics of
  `ULOG_TOPICS`, those the file has (attitude and its setpoint, the rate setpoint, the local
  position estimate, the actuator outputs, the estimator's status).
- `/px4/pose`: foxglove.PoseInFrame of PX4's own estimate (vehicle_local_position with the
  vehicle_attitude nearest in time), in the frame "ned" of the companion's `/pose/actual`.
- metadata `ulog_import` (the file, the alignment, the topics) and `px4_ulog_info` (the ULog's
  info messages: sys_name, ver_sw, ...).

Alignment. A ULog's timestamps are microseconds of the flight controller's boot clock, the
clock PX4 also stamps MAVLink's `time_boot_ms` with. The companion's log stores each received
frame at its receive time (UNIX ns, `log_time`) and, for the frames that carry
`time_boot_ms`, that vehicle time as `publish_time` (writer.py). The offset between the two
clocks is the median over those frames of log_time - publish_time: the receive time of a
vehicle-time stamp, which is the vehicle time plus the clocks' offset plus the link's
latency (a few ms: the median keeps the typical latency and ignores the outliers of a
stalled link). Each ULog sample gets publish_time = its timestamp (vehicle time, as the
companion's frames) and log_time = timestamp + offset, so in Foxglove (which plays log time)
PX4's attitude lies under the companion's ATTITUDE_QUATERNION of the same instant, within the
link's latency. In lockstep simulation the companion's log clock is the vehicle's, so the
offset is exact to a control period. A ULog whose span does not overlap the telemetry of the
log is refused: it is another boot of the vehicle.

The merged log is written to a new file beside the target, then renamed over it (or written
to `out_path`): the companion's records are carried over unchanged (metadata, channels,
every message with its times and sequence), in log-time order with the new ones; importing
again replaces the `/px4/` channels of an earlier import. `report --estimate ulog` reads the
imported estimate back (`with_onboard_estimate`).

pyulog reads the file (the optional extra `ulog`). A file that is not a ULog, or one cut
before its first data message, is a LogError; a file cut later is imported up to the last
complete message and the result says where it was cut.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from ude_offboard.errors import ConfigError, LogError
from ude_offboard.log import foxglove, schemas
from ude_offboard.log.reader import FlightLogContents, read_log
from ude_offboard.log.topics import ULOG_TOPICS

ULOG_TOPIC_PREFIX = "/px4/"
PX4_POSE_TOPIC = "/px4/pose"
IMPORT_METADATA = "ulog_import"
INFO_METADATA = "px4_ulog_info"

_MAGIC = b"ULog\x01\x12\x35"
_HEADER_BYTES = 16
_MSG_HEADER = struct.Struct("<HB")
_ARRAY_FIELD = re.compile(r"^(?P<name>[^\[\].]+)\[(?P<index>\d+)\]$")
_INTEGER_TYPES = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t",
                  "uint64_t"}


def topic_name(ulog_topic: str, multi_id: int) -> str:
    """The MCAP topic of one ULog topic instance."""
    base = ULOG_TOPIC_PREFIX + ulog_topic
    return base if multi_id == 0 else f"{base}/{multi_id}"


@dataclass
class UlogTopic:
    """One topic instance of a ULog: its fields (pyulog's flattened names and types) and
    columns (one numpy array per field, the same length)."""

    name: str
    multi_id: int
    fields: list[tuple[str, str]]
    columns: dict[str, np.ndarray]

    @property
    def timestamps_us(self) -> np.ndarray:
        return self.columns["timestamp"]

    def __len__(self) -> int:
        return len(self.columns["timestamp"])


@dataclass
class UlogFile:
    path: str
    topics: list[UlogTopic]
    info: dict[str, str]
    truncated_note: str = ""  # where the file was cut, or how it was damaged ("" if neither)


@dataclass(frozen=True)
class UlogImport:
    """What `import_ulog` did."""

    ulog_path: str
    mcap_path: str
    offset_ns: int  # companion log time - vehicle time
    alignment_samples: int  # received frames the offset is the median of
    messages: dict[str, int] = field(default_factory=dict)  # new topic -> messages
    overlap_s: tuple[float, float] = (math.nan, math.nan)  # vehicle time shared by both
    note: str = ""  # the ULog's truncation or damage, if any

    def describe(self) -> str:
        n = sum(self.messages.values())
        text = (f"added {n} messages on {len(self.messages)} topics from {self.ulog_path} to "
                f"{self.mcap_path} (vehicle time + {self.offset_ns * 1e-9:.6f} s = log time, the "
                f"median of {self.alignment_samples} received frames; both cover vehicle time "
                f"{self.overlap_s[0]:.2f}-{self.overlap_s[1]:.2f} s)")
        return text + (f"; {self.note}" if self.note else "")


def _pyulog() -> Any:
    try:
        from pyulog import ULog
    except ImportError:
        raise ConfigError("import", "pyulog to read a ULog (pip install 'ude-offboard[ulog]')",
                          "not installed") from None
    return ULog


def _complete_bytes(data: bytes) -> tuple[int, int]:
    """(offset just past the last complete message, messages) of a ULog's bytes: a walk over
    the message headers (uint16 size, uint8 type) from the end of the file header."""
    pos, n, end = _HEADER_BYTES, 0, len(data)
    while pos + _MSG_HEADER.size <= end:
        size, _ = _MSG_HEADER.unpack_from(data, pos)
        if pos + _MSG_HEADER.size + size > end:
            break
        pos += _MSG_HEADER.size + size
        n += 1
    return pos, n


def read_ulog(path: str | os.PathLike[str], topics: Iterable[str] | None = ULOG_TOPICS
              ) -> UlogFile:
    """The topics of a ULog (None: every topic) as numpy columns; see the module docstring
    for what is an error and what is a note."""
    p = os.fspath(path)
    ulog_class = _pyulog()
    try:
        with open(p, "rb") as f:
            data = f.read()
    except OSError as e:
        raise LogError(f"cannot open ULog {p}: {e.strerror or e}", path=p) from None
    if len(data) < _HEADER_BYTES:
        what = "its 16-byte header" if data and _MAGIC.startswith(data[:7]) else "a ULog header"
        raise LogError(f"{p}: expected a ULog file, found {len(data)} bytes (cut inside {what})",
                       path=p)
    if data[:7] != _MAGIC:
        raise LogError(f"{p}: expected a ULog file (magic {_MAGIC!r}), found {data[:7]!r}",
                       path=p)
    wanted = None if topics is None else list(topics)
    chatter = io.StringIO()  # pyulog prints its warnings; they become the note below
    try:
        with contextlib.redirect_stdout(chatter):
            ulog = ulog_class(io.BytesIO(data), wanted)
    except Exception as e:  # pyulog raises ULogException and, on garbage, whatever it hits
        raise LogError(f"{p}: not a readable ULog ({type(e).__name__}: {e})", path=p) from None
    complete, count = _complete_bytes(data)
    note = ""
    if complete < len(data):
        note = (f"ULog truncated: the message at byte {complete} of {len(data)} is cut; "
                f"imported the {count} complete messages before it")
    elif ulog.file_corruption:
        note = "ULog damaged: pyulog skipped corrupt data (" + \
            (chatter.getvalue().strip().splitlines() or ["no detail"])[0] + ")"
    out: list[UlogTopic] = []
    for d in ulog.data_list:
        fields = [(f.field_name, f.type_str) for f in d.field_data]
        if "timestamp" not in d.data:
            continue
        out.append(UlogTopic(d.name, d.multi_id, fields, dict(d.data)))
    info = {str(k): str(v) for k, v in ulog.msg_info_dict.items()}
    return UlogFile(p, sorted(out, key=lambda t: (t.name, t.multi_id)), info, note)


# -- ULog samples as JSON ----------------------------------------------------------------
def _plan(fields: Sequence[tuple[str, str]]) -> list[tuple[str, str, list[str]]]:
    """(JSON key, ULog type, pyulog columns) per key: `q[0]`..`q[3]` -> "q": 4 columns."""
    plan: list[tuple[str, str, list[str]]] = []
    where: dict[str, int] = {}
    for name, kind in fields:
        if name.startswith("_padding"):
            continue
        m = _ARRAY_FIELD.match(name)
        key = m.group("name") if m else name
        if m and key in where and plan[where[key]][1] == kind:
            plan[where[key]][2].append(name)
            continue
        where[key] = len(plan)
        plan.append((key if m else name, kind, [name]))
    return plan


def _value_schema(kind: str, count: int, is_array: bool) -> dict[str, Any]:
    if kind == "char" and is_array:
        return {"type": "string"}
    item = ({"type": "boolean"} if kind == "bool" else
            {"type": "integer"} if kind in _INTEGER_TYPES else {"type": "number"})
    return {"type": "array", "items": item, "minItems": count, "maxItems": count} \
        if is_array else item


def topic_schema(topic: UlogTopic) -> dict[str, Any]:
    """The JSON Schema of a topic's messages, from its ULog format definition."""
    props = {key: _value_schema(kind, len(cols), bool(_ARRAY_FIELD.match(cols[0])))
             for key, kind, cols in _plan(topic.fields)}
    props[schemas.NONFINITE_KEY] = schemas._NONFINITE_SCHEMA  # the log's one definition of it
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": f"px4.{topic.name}",
            "description": f"PX4 uORB topic {topic.name} as logged onboard (ULog); timestamp: "
            "microseconds of the vehicle's boot clock; non-finite numbers are absent (see "
            "nonfinite)",
            "type": "object", "properties": props}


def topic_rows(topic: UlogTopic) -> list[dict[str, Any]]:
    """Every sample of a topic as a JSON-able dict (see the module docstring)."""
    columns: list[tuple[str, str, list[list[Any]], bool]] = []
    for key, kind, cols in _plan(topic.fields):
        values = [topic.columns[c].tolist() for c in cols]
        columns.append((key, kind, values, bool(_ARRAY_FIELD.match(cols[0]))))
    rows: list[dict[str, Any]] = [{} for _ in range(len(topic))]
    for key, kind, values, is_array in columns:
        if kind == "char" and is_array:
            chars = zip(*values, strict=True)
            for row, cs in zip(rows, chars, strict=True):
                row[key] = bytes(c & 0xFF for c in cs).split(b"\0", 1)[0].decode("utf-8",
                                                                                  "replace")
        elif is_array:
            convert = bool if kind == "bool" else None
            for row, vs in zip(rows, zip(*values, strict=True), strict=True):
                row[key] = [convert(v) for v in vs] if convert else list(vs)
        else:
            convert = bool if kind == "bool" else None
            for row, v in zip(rows, values[0], strict=True):
                row[key] = convert(v) if convert else v
    return rows


# -- alignment ----------------------------------------------------------------------------
def vehicle_time_offset(contents: FlightLogContents) -> tuple[int, int, tuple[float, float]]:
    """(log time - vehicle time in ns, frames used, the vehicle time span in s they cover)
    from the received frames that carry `time_boot_ms` (their publish time)."""
    diffs: list[int] = []
    lo, hi = math.inf, -math.inf
    for topic, info in contents.channels.items():
        props = (info.schema or {}).get("properties", {}) if isinstance(info.schema, dict) \
            else {}
        if not topic.startswith("/mavlink/rx/") or "time_boot_ms" not in props \
                or "time_usec" in props:
            continue  # time_usec is UNIX time in some messages: only time_boot_ms is sure
        for m in contents.messages(topic):
            diffs.append(m.log_time_ns - m.publish_time_ns)
            lo, hi = min(lo, m.publish_time_ns * 1e-9), max(hi, m.publish_time_ns * 1e-9)
    if not diffs:
        raise LogError(f"{contents.path}: no received telemetry with time_boot_ms to align a "
                       "ULog with (expected a companion flight log)", path=contents.path)
    return int(np.median(np.array(diffs, dtype=np.int64))), len(diffs), (lo, hi)


# -- the merged log -----------------------------------------------------------------------
def _pose_rows(position: UlogTopic | None, attitude: UlogTopic | None
               ) -> list[tuple[int, list[float], list[float]]]:
    """(vehicle time us, NED position, q wxyz) per vehicle_local_position sample, with the
    attitude sample nearest in time."""
    if position is None or attitude is None or not len(position) or not len(attitude):
        return []
    ta = attitude.timestamps_us.astype(np.int64)
    q = np.column_stack([attitude.columns[f"q[{i}]"] for i in range(4)]).astype(float)
    out = []
    xs, ys, zs = (position.columns[k].astype(float) for k in ("x", "y", "z"))
    for i, t in enumerate(position.timestamps_us.astype(np.int64).tolist()):
        j = int(np.searchsorted(ta, t))
        if j > 0 and (j == len(ta) or t - ta[j - 1] <= ta[j] - t):
            j -= 1
        out.append((t, [float(xs[i]), float(ys[i]), float(zs[i])], q[j].tolist()))
    return out


def import_ulog(ulog_path: str | os.PathLike[str], mcap_path: str | os.PathLike[str],
                out_path: str | os.PathLike[str] | None = None,
                topics: Iterable[str] | None = ULOG_TOPICS) -> UlogImport:
    """Add a ULog's topics to a companion MCAP log (rewritten in place, or to `out_path`)."""
    topics = None if topics is None else tuple(topics)
    target = os.fspath(out_path if out_path is not None else mcap_path)
    contents = read_log(mcap_path)
    ulog = read_ulog(ulog_path, topics)
    offset_ns, n_align, (c0, c1) = vehicle_time_offset(contents)
    stamps = [t.timestamps_us for t in ulog.topics if len(t)]
    if not stamps:
        asked = "any topic" if topics is None else "the topics asked (" + ", ".join(topics) + ")"
        raise LogError(f"{ulog.path}: no samples of {asked}"
                       + (f"; {ulog.truncated_note}" if ulog.truncated_note else ""),
                       path=ulog.path)
    u0 = min(float(s.min()) for s in stamps) * 1e-6
    u1 = max(float(s.max()) for s in stamps) * 1e-6
    if u1 < c0 or u0 > c1:
        raise LogError(f"{ulog.path} covers vehicle time {u0:.2f}-{u1:.2f} s and "
                       f"{contents.path}'s telemetry {c0:.2f}-{c1:.2f} s: not the same boot "
                       "of the vehicle", path=ulog.path)
    by_name = {(t.name, t.multi_id): t for t in ulog.topics}
    poses = _pose_rows(by_name.get(("vehicle_local_position", 0)),
                       by_name.get(("vehicle_attitude", 0)))
    counts: dict[str, int] = {}
    records: list[tuple[int, int, int, int, int, bytes]] = []  # log, order, channel, seq, pub

    def log_time(t_us: int) -> int:
        return max(t_us * 1000 + offset_ns, 0)

    # Each schema once per file, keyed by (name, data) as log/writer.py keys them: the
    # carried-over channels of one type share one (rx and tx mavlink.HEARTBEAT, both poses),
    # and so do /px4/pose with /pose/actual and two instances of one uORB topic (§6).
    schema_ids: dict[tuple[str, bytes], int] = {}

    def schema_id(name: str, data: bytes) -> int:
        if (name, data) not in schema_ids:
            schema_ids[(name, data)] = w.register_schema(name, "jsonschema", data)
        return schema_ids[(name, data)]

    tmp = f"{target}.import.tmp"
    try:
        f = open(tmp, "wb")
    except OSError as e:
        raise LogError(f"cannot create log file {tmp}: {e.strerror or e}", path=tmp) from None
    try:
        with f:
            w = Writer(f, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
            w.start(profile=contents.profile, library=contents.library)
            for name, data in contents.metadata.items():
                if name not in (IMPORT_METADATA, INFO_METADATA):
                    w.add_metadata(name, data)
            w.add_metadata(IMPORT_METADATA, {
                "ulog": os.path.basename(ulog.path),
                "offset_ns": str(offset_ns),
                "alignment": "log_time = ULog timestamp (vehicle boot clock) + offset_ns; "
                             "offset_ns = median(log_time - time_boot_ms) of the received "
                             f"telemetry ({n_align} frames); publish_time = the ULog timestamp",
                "topics": ",".join(topic_name(t.name, t.multi_id) for t in ulog.topics),
                "note": ulog.truncated_note,
            })
            w.add_metadata(INFO_METADATA, ulog.info)
            order = 0
            for topic, info in contents.channels.items():
                if topic.startswith(ULOG_TOPIC_PREFIX):
                    continue  # an earlier import: replaced
                sid = 0
                if info.schema_encoding == "jsonschema" and info.schema is not None:
                    sid = schema_id(info.schema_name, schemas.schema_bytes(info.schema))
                elif info.schema_name:
                    raise LogError(f"{contents.path}: channel {topic} has a "
                                   f"{info.schema_encoding!r} schema this tool cannot carry "
                                   "over (not a log ude-offboard wrote)", path=contents.path)
                channel = w.register_channel(topic, info.message_encoding, sid,
                                             dict(info.metadata))
                for m in contents.messages(topic):
                    records.append((m.log_time_ns, order, channel, m.sequence,
                                    m.publish_time_ns, m.data))
                    order += 1
            for t in ulog.topics:
                name = topic_name(t.name, t.multi_id)
                sid = schema_id(f"px4.{t.name}", schemas.schema_bytes(topic_schema(t)))
                channel = w.register_channel(name, "json", sid,
                                             {"source": "ulog", "ulog_topic": t.name,
                                              "multi_id": str(t.multi_id)})
                for seq, (t_us, row) in enumerate(zip(t.timestamps_us.tolist(), topic_rows(t),
                                                      strict=True)):
                    records.append((log_time(t_us), order, channel, seq, t_us * 1000,
                                    schemas.encode_json(row)))
                    order += 1
                counts[name] = len(t)
            if poses:
                sid = schema_id("foxglove.PoseInFrame",
                                schemas.schema_bytes(foxglove.POSE_IN_FRAME_SCHEMA))
                channel = w.register_channel(PX4_POSE_TOPIC, "json", sid,
                                             {"source": "ulog: vehicle_local_position + "
                                                        "vehicle_attitude"})
                for seq, (t_us, pos, q) in enumerate(poses):
                    stamp = log_time(t_us)
                    records.append((stamp, order, channel, seq, t_us * 1000, schemas.encode_json(
                        foxglove.pose_in_frame(stamp, pos, q))))
                    order += 1
                counts[PX4_POSE_TOPIC] = len(poses)
            records.sort(key=lambda r: (r[0], r[1]))
            for log_ns, _, channel, seq, pub, data in records:
                w.add_message(channel, log_ns, data, pub, seq & 0xFFFFFFFF)
            w.finish()
        os.replace(tmp, target)
    except OSError as e:
        raise LogError(f"cannot write log file {target}: {e.strerror or e}", path=target) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return UlogImport(ulog.path, target, offset_ns, n_align, counts,
                      (max(u0, c0), min(u1, c1)), ulog.truncated_note)


# -- PX4's estimate for the report ----------------------------------------------------------
def with_onboard_estimate(contents: FlightLogContents, records: Sequence[Mapping[str, Any]]
                          ) -> list[dict[str, Any]]:
    """The `/ude/state` records with pos_ned_m and q_wxyz replaced by PX4's onboard estimate
    (the imported vehicle_local_position, linear between samples, and vehicle_attitude,
    normalized linear between samples) at each record's vehicle time t_s; records outside
    the ULog's span are left out. For `report --estimate ulog`."""
    pos_msgs = contents.messages(topic_name("vehicle_local_position", 0))
    att_msgs = contents.messages(topic_name("vehicle_attitude", 0))
    if not pos_msgs or not att_msgs:
        raise LogError(f"{contents.path}: no PX4 estimate in the log (expected "
                       f"{topic_name('vehicle_local_position', 0)} and "
                       f"{topic_name('vehicle_attitude', 0)}: ude-offboard import FLIGHT.ulg "
                       "--into LOG first)", path=contents.path)

    def series(msgs: Sequence[Any], key: Any) -> tuple[np.ndarray, np.ndarray]:
        vals = [(m.value["timestamp"] * 1e-6, key(m.value)) for m in msgs]
        vals.sort(key=lambda v: v[0])
        return (np.array([v[0] for v in vals]), np.array([v[1] for v in vals], dtype=float))

    def nan_if_absent(v: Mapping[str, Any], keys: Sequence[str]) -> list[float]:
        return [float(v.get(k, math.nan)) for k in keys]

    tp, p = series(pos_msgs, lambda v: nan_if_absent(v, ("x", "y", "z")))
    ta, q = series(att_msgs, lambda v: [float(x) for x in v.get("q", [math.nan] * 4)])
    for i in range(1, len(q)):  # one hemisphere, so the interpolation takes the short way
        if float(np.dot(q[i], q[i - 1])) < 0.0:
            q[i] = -q[i]
    lo, hi = max(tp[0], ta[0]), min(tp[-1], ta[-1])
    kept = [r for r in records if lo <= float(r["t_s"]) <= hi]
    t = np.array([float(r["t_s"]) for r in kept])
    pos = np.column_stack([np.interp(t, tp, p[:, k]) for k in range(3)]) if kept else p[:0]
    qi = np.column_stack([np.interp(t, ta, q[:, k]) for k in range(4)]) if kept else q[:0]
    with np.errstate(invalid="ignore", divide="ignore"):
        qi = qi / np.linalg.norm(qi, axis=1, keepdims=True)
    return [{**r, "pos_ned_m": pos[i].tolist(), "q_wxyz": qi[i].tolist()}
            for i, r in enumerate(kept)]
