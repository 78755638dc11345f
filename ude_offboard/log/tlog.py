"""MAVLink telemetry logs (.tlog, as written by MAVProxy and QGroundControl) <-> MCAP.

A tlog is a sequence of records: an 8-byte big-endian UNIX time in microseconds, then one raw
MAVLink frame (docs/design.md §6). There is no direction flag: MAVProxy writes both the vehicle's
frames and its own in one file, and so does ``export_tlog`` by default (rx and tx merged in log
time order). ``import_tlog`` parses the frames with pymavlink's parser and assigns a direction
per frame: "tx" for the sources in ``tx_sources`` (default: any component 191, the onboard
computer, or system 255, a ground station), "rx" otherwise.
"""

from __future__ import annotations

import importlib
import os
import struct
from collections.abc import Callable, Iterable

from ude_offboard.errors import LogError
from ude_offboard.log.reader import read_log
from ude_offboard.log.topics import Direction
from ude_offboard.log.writer import FlightLogWriter

_TIME = struct.Struct(">Q")
COMPANION_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
GCS_SYSID = 255


def export_tlog(
    mcap_path: str | os.PathLike[str],
    tlog_path: str | os.PathLike[str],
    directions: Iterable[Direction] = ("rx", "tx"),
) -> int:
    """Write the raw frames of an MCAP log (also a truncated one) as a .tlog; returns the count."""
    contents = read_log(mcap_path)
    streams = {d: contents.frames(d) for d in directions}
    frames = sorted(
        ((m.log_time_ns, i, m.data) for msgs in streams.values() for i, m in enumerate(msgs)),
        key=lambda item: item[0],
    )
    try:
        with open(tlog_path, "wb") as f:
            for log_time_ns, _, data in frames:
                f.write(_TIME.pack(max(log_time_ns, 0) // 1000))
                f.write(data)
    except OSError as e:
        raise LogError(f"cannot write tlog {os.fspath(tlog_path)}: {e}") from e
    return len(frames)


def _default_is_tx(sysid: int, compid: int) -> bool:
    return compid == COMPANION_COMPID or sysid == GCS_SYSID


def import_tlog(
    tlog_path: str | os.PathLike[str],
    mcap_path: str | os.PathLike[str],
    *,
    tx_sources: Iterable[tuple[int, int]] | None = None,
    dialect: str = "ardupilotmega",
    metadata: dict[str, dict[str, str]] | None = None,
) -> int:
    """Convert a .tlog into an MCAP flight log (raw + decoded topics); returns the frame count.

    ``tx_sources``: (sysid, compid) pairs whose frames are logged as sent ("tx"); default:
    component 191 or system 255. Unparseable bytes are skipped.
    """
    try:
        module = importlib.import_module(f"pymavlink.dialects.v20.{dialect}")
    except ImportError as e:
        raise LogError(f"dialect: expected a pymavlink v2 dialect, found {dialect!r}") from e
    if tx_sources is None:
        is_tx: Callable[[int, int], bool] = _default_is_tx
    else:
        sources = set(tx_sources)

        def is_tx(sysid: int, compid: int) -> bool:
            return (sysid, compid) in sources

    mav = module.MAVLink(None)
    mav.robust_parsing = True
    count = 0
    meta = {"source": {"tlog": os.path.basename(os.fspath(tlog_path))}, **(metadata or {})}
    try:
        f = open(tlog_path, "rb")
    except OSError as e:
        raise LogError(f"cannot open tlog {os.fspath(tlog_path)}: {e}") from e
    with f, FlightLogWriter(mcap_path, meta, dialect=dialect) as log:
        while True:
            stamp = f.read(_TIME.size)
            if len(stamp) < _TIME.size:
                break
            (t_us,) = _TIME.unpack(stamp)
            msg = None
            while msg is None:
                chunk = f.read(mav.bytes_needed())
                if not chunk:
                    break
                msg = mav.parse_char(chunk)
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            header = msg.get_header()
            direction: Direction = "tx" if is_tx(header.srcSystem, header.srcComponent) else "rx"
            log.write_frame(direction, t_us * 1000, bytes(msg.get_msgbuf()), msg)
            count += 1
    return count
