"""The writer process of BackgroundLogWriter: the batches' format and channel (the pipe, the
shared page), and the child that replays them on a FlightLogWriter (docs/design.md §6;
log/writer_process.py says why and how).

A batch is a pickled list of records, framed by its length; a record is a tuple, its kind
first and, for the calls that read the clock, the caller's ``clock_ns`` reading second. The
child's replies (started, error, flushed, closed) come back the same way on a Unix socket.
"""

from __future__ import annotations

import mmap
import os
import pickle
import select
import signal
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, BinaryIO

from ude_offboard.errors import LogError
from ude_offboard.log.writer import FlightLogWriter

try:
    import fcntl
except ImportError:  # not on Windows, where there is no background writer anyway
    fcntl = None  # type: ignore[assignment]

# Record kinds of a batch (tuples, kind first; `clock` is the parent's clock_ns reading).
FRAME = 0  # (kind, clock, direction, log_time, bytes, publish_time, message snapshot)
STATE = 1  # (kind, clock, log_time, payload, publish_time, schema of the first or None)
POSE = 2  # (kind, clock, log_time, which, position, quaternion)
EVENT = 3  # (kind, clock, log_time, event payload, foxglove.Log payload)
PATH = 4  # (kind, clock, log_time, payload)
META = 5  # (kind, name, JSON text)
CLASS = 6  # (kind, id, message class): once per class, before its first frame
FLUSH = 7  # (kind, clock, token)
CLOSE = 8  # (kind, clock)

LENGTH = struct.Struct("<I")
PIPE_BYTES = 1 << 20  # the batch pipe's buffer (Linux): ~400 ticks before the parent waits
# The shared page: byte 0 counts the replies sent (mod 256), the parent's cue to read them;
# DONE_AT holds the batches replayed (mod 2**32), which bounds how far the child may lag.
DONE = struct.Struct("<I")
DONE_AT = 8
MAX_LAG_BATCHES = 16  # batches sent and not replayed before the parent waits (~0.3 s of ticks,
# 4 a batch: writer_process.STATE_BATCH)
POLL_S = 0.004  # the child's look at the pipe while batches come
IDLE_S = 0.2  # ... and how long without one before it waits for the next instead
_MAX_REPORTS = 8  # errors the child reports at once; later ones are counted


def frame(obj: Any) -> bytes:
    """``obj`` pickled and framed by its length."""
    payload = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return LENGTH.pack(len(payload)) + payload


def shared_page() -> int:
    """A file descriptor of one page of memory to share with the child."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("ude-log-writer", os.MFD_CLOEXEC)
    else:
        import tempfile

        with tempfile.TemporaryFile() as f:
            fd = os.dup(f.fileno())
    os.ftruncate(fd, mmap.PAGESIZE)
    return fd


def grow_pipe(fd: int) -> None:
    """The batch pipe's buffer to PIPE_BYTES where the system allows it."""
    setpipe = getattr(fcntl, "F_SETPIPE_SZ", None)  # Linux
    if setpipe is None:
        return
    try:
        fcntl.fcntl(fd, setpipe, PIPE_BYTES)
    except OSError:  # above /proc/sys/fs/pipe-max-size: the default buffer does
        pass


class _RawOnly:
    """The message of a frame the caller marked undecodable (pymavlink's BAD_DATA): raw
    topic only, as FlightLogWriter treats a message class without a name."""

    msgname = ""


_RAW_ONLY = _RawOnly()


class _Replay:
    """The child's FlightLogWriter and the state its records need (clock, message classes,
    the state schema)."""

    def __init__(self, args: dict[str, Any], file: BinaryIO) -> None:
        self.now: int = args["clock0"]
        self.classes: dict[int, tuple[type, tuple[str, ...], Callable[..., Any]]] = {}
        self.state_schema: Mapping[str, Any] = {}
        self.writer = FlightLogWriter(
            args["path"], args["metadata"], flush_interval_s=args["flush_interval_s"],
            chunk_size=args["chunk_size"], compression=args["compression"],
            dialect=args["dialect"], tf_interval_s=args["tf_interval_s"],
            clock_ns=self.clock, file=file)
        for name, text in args["json_texts"]:
            self.writer.write_json_metadata_text(name, text)

    def clock(self) -> int:
        return self.now

    def schema(self) -> Mapping[str, Any]:
        return self.state_schema

    def message(self, snap: Any) -> Any:
        if snap is None:
            return None
        if snap is False:
            return _RAW_ONLY
        cid, values, (msg_id, seq, sysid, compid) = snap
        cls, names, header = self.classes[cid]
        msg = cls.__new__(cls)
        msg.__dict__.update(zip(names, values, strict=True))
        msg._header = header(msg_id, seq=seq, srcSystem=sysid, srcComponent=compid)
        return msg

    def apply(self, rec: tuple[Any, ...]) -> Any:
        """Replay one record; returns the flush token of a FLUSH record."""
        kind, w = rec[0], self.writer
        if kind == FRAME:
            _, self.now, direction, t, data, pub, snap = rec
            w.write_frame(direction, t, data, self.message(snap), pub)
        elif kind == STATE:
            _, self.now, t, payload, pub, schema = rec
            if schema is not None:
                self.state_schema = schema
            w.write_state_record(t, payload, pub, self.schema)
        elif kind == POSE:
            _, self.now, t, which, pos, q = rec
            w.write_pose(t, which, pos, q)
        elif kind == EVENT:
            _, self.now, t, event, log = rec
            w.write_event_records(t, event, log)
        elif kind == PATH:
            _, self.now, t, payload = rec
            w.write_path_record(t, payload)
        elif kind == META:
            w.write_json_metadata_text(rec[1], rec[2])
        elif kind == CLASS:
            cls = rec[2]  # a pymavlink class: its dialect module has the header class
            header = sys.modules[cls.__module__].MAVLink_header
            self.classes[rec[1]] = (cls, tuple(cls.fieldnames), header)
        elif kind == FLUSH:
            _, self.now, token = rec
            w.flush()
            return token
        return None


class _Reporter:
    """The child's replies: a few errors at once, the rest counted (a report never blocks
    for long: the parent reads them at its next batch)."""

    def __init__(self, sock: socket.socket, page: mmap.mmap) -> None:
        self.sock = sock
        self.page = page  # page[0]: replies sent, mod 256 (see DONE_AT)
        self.sent = 0
        self.counted = 0
        self.first_counted: tuple[str, str | None] = ("", None)

    def send(self, reply: tuple[Any, ...], fds: Sequence[int] = ()) -> None:
        try:
            data = frame(reply)
            sent = socket.send_fds(self.sock, [data], list(fds)) if fds else 0
            self.sock.sendall(data[sent:])
        except OSError:  # the parent has gone: the file is what matters now
            return
        self.page[0] = (self.page[0] + 1) & 0xFF

    def error(self, e: BaseException, path: str) -> None:
        text, where = (str(e), e.path) if isinstance(e, LogError) else (
            f"log record: {type(e).__name__}: {e}", path)
        if self.sent >= _MAX_REPORTS:
            if not self.counted:
                self.first_counted = (text, where)
            self.counted += 1
            return
        self.sent += 1
        self.send(("error", text, where))


def _batches(fd: int) -> Iterator[bytes]:
    """The batches from the pipe until EOF (a batch cut by the parent's death is dropped).

    While batches come the pipe is polled every POLL_S rather than waited on: a write to a
    pipe with a reader asleep in read() wakes it, which costs the writer, the control thread,
    a few microseconds a tick; after IDLE_S without one the child waits in select()."""
    os.set_blocking(fd, False)
    buf = bytearray()
    start = 0
    last = time.monotonic()
    while True:
        try:
            chunk = os.read(fd, PIPE_BYTES)
        except BlockingIOError:
            if time.monotonic() - last < IDLE_S:
                time.sleep(POLL_S)
            else:
                select.select([fd], [], [])
            continue
        if not chunk:
            return
        last = time.monotonic()
        buf += chunk
        while len(buf) - start >= LENGTH.size:
            (n,) = LENGTH.unpack_from(buf, start)
            end = start + LENGTH.size + n
            if end > len(buf):
                break
            yield bytes(buf[start + LENGTH.size:end])
            start = end
        del buf[:start]
        start = 0


def child_main(file_fd: int, data_fd: int, reply_fd: int, signal_fd: int,
               args: dict[str, Any]) -> None:
    """One writer's child: replay the batches on a FlightLogWriter until the parent closes
    it or goes away, then finish the file."""
    # Ctrl-C reaches the process group; the parent closes the log after its stop handshake.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    page = mmap.mmap(signal_fd, mmap.PAGESIZE)
    os.close(signal_fd)
    reporter = _Reporter(socket.socket(fileno=reply_fd), page)
    pidfd = os.pidfd_open(os.getpid()) if hasattr(os, "pidfd_open") else None
    reporter.send(("started", os.getpid()), [pidfd] if pidfd is not None else [])
    if pidfd is not None:
        os.close(pidfd)
    path = args["path"]
    file = os.fdopen(file_fd, "wb")
    replay: _Replay | None = None
    start_error: Exception = LogError(f"log {path}: the writer did not start", path=path)
    try:
        replay = _Replay(args, file)
    except Exception as e:
        start_error = e
        reporter.error(e, path)
        try:
            file.close()
        except OSError:  # the error just reported, again
            pass
    done = 0
    for payload in _batches(data_fd):
        done = (done + 1) & 0xFFFFFFFF
        try:
            batch = pickle.loads(payload)
        except Exception as e:
            reporter.error(e, path)
            DONE.pack_into(page, DONE_AT, done)
            continue
        closing = False
        for rec in batch:
            if rec[0] == CLOSE:
                closing = True
                if replay is not None:
                    replay.now = rec[1]
                break
            if replay is None:  # every call fails as the writer's start did
                reporter.error(start_error, path)
                if rec[0] == FLUSH:
                    reporter.send(("flushed", rec[2]))
                continue
            try:
                token = replay.apply(rec)
            except Exception as e:
                reporter.error(e, path)
                token = rec[2] if rec[0] == FLUSH else None
            if token is not None:
                reporter.send(("flushed", token))
        DONE.pack_into(page, DONE_AT, done)
        if closing:
            break
    os.close(data_fd)
    count = 0
    if replay is not None:
        try:
            replay.writer.close()
        except Exception as e:
            reporter.error(e, path)
        count = replay.writer.message_count
    else:  # a log that never started does not close quietly
        reporter.error(start_error, path)
    reporter.send(("closed", count, (reporter.counted, *reporter.first_counted)))
    reporter.sock.close()
