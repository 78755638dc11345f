"""BackgroundLogWriter: the FlightLogWriter's work done in a child process (docs/design.md §6).

A lockstep flight's control thread spent nearly half its CPU in the log (MAVLink messages to
JSON, mcap's record framing, chunk compression), and there the vehicle and the companion take
turns, so the second core is the only real parallelism. This writer has FlightLogWriter's
API; the calling process does only what must be done at the call:

- the checks FlightLogWriter makes of its arguments (the same functions, so the same
  LogErrors at the same calls: a bad direction, time, pose name, compression, metadata, a
  state, event or metadata value JSON cannot hold; a pose's numbers are encoded in the child,
  so a bad one is reported from there, see Errors);
- the records that capture caller-owned objects: the state record and the events, the path
  and JSON metadata encoded to JSON (``encode_record``, ``event_records``: the fastest way to
  copy them, and no foreign type such as an enum member has to cross); a frame's bytes and,
  when the caller gives its decoded message, the message's field values and header (not the
  object: values as the caller set them, e.g. a sent setpoint's floats before they were packed
  to float32; the runner gives none with a received frame, which the child decodes); a
  pose's numbers;
- one reading of ``clock_ns`` per call, sent with it.

The calls are queued and sent to the child as one pickled batch, one pipe write, at every
STATE_BATCH-th state record (the end-of-tick write the runner makes once a step) or one
STATE_BATCH_S after the last send, and at every event, path, JSON metadata, ``flush`` and
``close``; frames and poses alone are sent after 64 calls or 1.5 x ``flush_interval_s`` (log
or wall time), the bound FlightLogWriter keeps for frames.
The child (log/writer_child.py) is a FlightLogWriter on the same file, fed the same calls in
the same order with the parent's clock readings: it decodes frames written without a
message, builds the Foxglove poses and transforms, adds every message and closes chunks on
the same 0.5 s rule, so the file is byte for byte the one FlightLogWriter writes for those
calls (tests/log/test_writer_process.py) wherever the clock reads the same within each call.

Crash safety: the parent's death closes the pipe; the child reads what was sent, then
finishes the file as ``close()`` does (summary and index included). A SIGKILLed parent loses
only its unsent calls (at most STATE_BATCH ticks, their frames and poses); a SIGKILL of
the whole process group (the child too) loses what FlightLogWriter would, the chunk in
progress (<= 0.5 s). The child ignores SIGINT and SIGTERM (Ctrl-C at a terminal reaches the
whole group, and the runner then finishes its stop handshake and closes the log) and ends
when the pipe closes.

Errors: the child reports its first errors (an I/O error such as a full disk, a value it
cannot encode) at once and counts the rest; the parent raises the first as a LogError at its
next batch (a ``write_state`` that sends, an event, a flush), or at ``close()``, which raises
one not raised yet. Nothing blocks on a report: the child sends at most a few. The child
counts the batches it has replayed in a page shared with the parent, and the parent waits
once more than MAX_LAG_BATCHES (about 0.3 s of a flight's ticks) are unreplayed: an error the
child meets reaches the flight within that bound, however busy the machine.

Processes (log/writer_zygote.py): the children are forked from a zygote, a single-threaded
interpreter started once per process with the writer's modules imported, since forking the
caller itself is unsafe once threads run (the lockstep vehicle's, a test runner's).
``close()`` waits for the child to end (its pidfd, on Linux). While batches come the child
polls the pipe every POLL_S rather than sleeping in read(): waking a sleeping reader costs
the writer, the control thread, a few microseconds a tick.
"""

from __future__ import annotations

import mmap
import os
import pickle
import select
import signal
import socket
import threading
import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from operator import attrgetter
from typing import Any, Literal

from ude_offboard.errors import LogError
from ude_offboard.log import schemas, writer_zygote
from ude_offboard.log.foxglove import LogLevel
from ude_offboard.log.topics import Direction
from ude_offboard.log.writer import MAX_PENDING, FlightLogWriter, check_options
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
from ude_offboard.log.writer_child import (
    CLASS,
    CLOSE,
    DONE,
    DONE_AT,
    EVENT,
    FLUSH,
    FRAME,
    LENGTH,
    MAX_LAG_BATCHES,
    META,
    PATH,
    POSE,
    STATE,
    frame,
    grow_pipe,
    shared_page,
)

CLOSE_TIMEOUT_S = 30.0  # close(): the child drains the pipe and finishes the file within this
FLUSH_TIMEOUT_S = 10.0
# The state records (one a control step) send the batch every STATE_BATCH of them, or once
# STATE_BATCH_S have passed since the last send: a send (the pickling's fixed cost, a pipe
# write: a system call) at every step cost the control thread ~6 us a step more, of ~55 for
# a step's logging calls; a SIGKILL of the caller loses what was not sent, at most 4 steps
# (20 ms of a 200 Hz flight).
STATE_BATCH = 4
STATE_BATCH_S = 0.02
_HEADER = attrgetter("msgId", "seq", "srcSystem", "srcComponent")


def _plain(text: str) -> str:
    # str subclasses (enum members) as plain str: the child must not import their modules
    return str.__str__(text)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


class BackgroundLogWriter(ClosingWriter):
    """FlightLogWriter's API, its work done in a child process (see the module docstring).

    The arguments are FlightLogWriter's; ``clock_ns`` is read once per call, in this process.
    Thread-safe; use as a context manager. ``message_count`` is known after ``close()``.
    Needs os.fork and Unix sockets (``open_log_writer`` falls back to FlightLogWriter).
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
    ) -> None:
        check_options(compression, flush_interval_s, dialect)
        records = {_plain(name): {_plain(k): _plain(v)
                                  for k, v in metadata_record(name, data).items()}
                   for name, data in (metadata or {}).items()}
        texts = [(_plain(name), json_metadata_text(name, obj))
                 for name, obj in (json_metadata or {}).items()]
        self.path = os.fspath(path)
        self.message_count = 0
        self._clock_ns = clock_ns
        self._lock = threading.Lock()
        self._send_interval_ns = int(1.5 * flush_interval_s * 1e9)
        self._state_batch_ns = int(STATE_BATCH_S * 1e9)
        self._states = 0  # state records in the batch
        self._batch: list[tuple[Any, ...]] = []
        self._batch_t0: int | None = None  # log time of the batch's first frame or pose
        self._now = self._last_send_clock = clock_ns()  # the latest reading, at the last send
        self._classes: dict[type, tuple[int, Callable[[Any], Any]]] = {}
        self._state_schema_sent = False
        self._closed = False
        self._pid: int | None = None
        self._pidfd: int | None = None
        self._replies = b""
        self._eof = False
        self._errors: list[LogError] = []
        self._raised = 0
        self._unreported: tuple[int, str, str | None] = (0, "", None)  # counted, the first
        self._flushed = 0
        self._flush_token = 0
        self._finished = False  # the child said it closed the file
        self._forked = False  # this is a copy in a process forked from the owner
        try:
            file_fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC,
                              0o666)
        except OSError as e:
            raise LogError(f"cannot create log file {self.path}: {e}", path=self.path) from e
        data_r, data_w = os.pipe()
        reply, child_reply = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        signal_fd = shared_page()
        try:
            grow_pipe(data_w)
            # The child counts its replies in a shared page: checking for one costs a byte's
            # read, not a system call, at every batch.
            self._signal = mmap.mmap(signal_fd, mmap.PAGESIZE)
            args = {"path": self.path, "metadata": records, "json_texts": texts,
                    "flush_interval_s": flush_interval_s, "chunk_size": chunk_size,
                    "compression": compression, "dialect": dialect,
                    "tf_interval_s": tf_interval_s, "clock0": self._last_send_clock}
            writer_zygote.request_child(args, [file_fd, data_r, child_reply.fileno(),
                                               signal_fd])
        except BaseException:
            os.close(data_w)
            reply.close()
            raise
        finally:
            os.close(file_fd)
            os.close(data_r)
            os.close(signal_fd)
            child_reply.close()
        self._data_w = data_w
        self._reply = reply
        self._signals_seen = 0
        self._batches_sent = 0  # mod 2**32, as the child counts them (DONE_AT)
        reply.setblocking(False)
        self.owner_pid = os.getpid()
        writer_zygote.LIVE.add(self)
        self._fds = weakref.finalize(self, _close_fds, data_w, reply, self._signal)
        self._fds.atexit = False  # shutdown() closes the writers at exit, then the zygote

    @property
    def pid(self) -> int | None:
        """The child's process id (None if it never started)."""
        with self._lock:
            deadline = time.monotonic() + FLUSH_TIMEOUT_S
            while self._pid is None and not self._eof and not self._closed:
                if not self._pump(deadline - time.monotonic()):
                    break
            return self._pid

    # -- the calls ---------------------------------------------------------------------------
    def write_frame(
        self,
        direction: Direction,
        log_time_ns: int,
        frame: bytes | bytearray,
        msg: Any = None,
        publish_time_ns: int | None = None,
    ) -> None:
        """FlightLogWriter.write_frame. ``msg``'s fields are read now."""
        check_frame(direction, log_time_ns, publish_time_ns)
        data = bytes(frame)
        with self._lock:
            if self._closed:
                self._check_open()
            snap = None if msg is None else self._snapshot(msg)
            clock = self._now = self._clock_ns()
            self._batch.append((FRAME, clock, "rx" if direction == "rx" else "tx",
                                log_time_ns, data, publish_time_ns, snap))
            self._maybe_send(log_time_ns, clock)

    def write_state(
        self, log_time_ns: int, state: Mapping[str, Any], publish_time_ns: int | None = None
    ) -> None:
        """FlightLogWriter.write_state; sends the batch every STATE_BATCH records or
        STATE_BATCH_S."""
        check_time(log_time_ns)
        if publish_time_ns is not None:
            check_time(publish_time_ns)
        payload = encode_record(state)
        with self._lock:
            if self._closed:
                self._check_open()
            schema = None
            if not self._state_schema_sent:
                schema = schemas.state_json_schema(state)
                self._state_schema_sent = True
            clock = self._now = self._clock_ns()
            self._batch.append((STATE, clock, log_time_ns, payload, publish_time_ns, schema))
            self._states += 1
            if (self._states >= STATE_BATCH
                    or clock - self._last_send_clock >= self._state_batch_ns):
                self._send()

    def write_event(self, log_time_ns: int, kind: str, text: str,
                    level: LogLevel = LogLevel.INFO, **fields: Any) -> None:
        """FlightLogWriter.write_event; sends the batch (the child flushes the file)."""
        event, log = event_records(log_time_ns, kind, text, level, fields)
        with self._lock:
            self._check_open()
            self._now = self._clock_ns()
            self._batch.append((EVENT, self._now, log_time_ns, event, log))
            self._send()

    def write_path(
        self, log_time_ns: int, poses: Sequence[tuple[Sequence[float], Sequence[float]]]
    ) -> None:
        """FlightLogWriter.write_path; sends the batch."""
        payload = path_record(log_time_ns, poses)
        check_time(log_time_ns)
        with self._lock:
            self._check_open()
            self._now = self._clock_ns()
            self._batch.append((PATH, self._now, log_time_ns, payload))
            self._send()

    def write_pose(
        self,
        log_time_ns: int,
        which: Literal["actual", "reference"],
        pos_ned_m: Sequence[float],
        q_wxyz: Sequence[float],
    ) -> None:
        """FlightLogWriter.write_pose (the pose, its transforms and world -> ned are made in
        the child)."""
        pose_topic(which)
        check_time(log_time_ns)
        pos, q = tuple(pos_ned_m), tuple(q_wxyz)
        with self._lock:
            if self._closed:
                self._check_open()
            clock = self._now = self._clock_ns()
            self._batch.append((POSE, clock, log_time_ns,
                                "actual" if which == "actual" else "reference", pos, q))
            self._maybe_send(log_time_ns, clock)

    def write_json_metadata(self, name: str, obj: Any) -> None:
        """FlightLogWriter.write_json_metadata; sends the batch."""
        text = json_metadata_text(name, obj)
        with self._lock:
            self._check_open()
            self._batch.append((META, _plain(name), text))
            self._send()

    def flush(self) -> None:
        """Send what is queued and wait until the child has closed its chunk and flushed the
        file (what a crash of either process can lose is now 0)."""
        with self._lock:
            if self._closed:
                return
            self._flush_token += 1
            token = self._flush_token
            self._now = self._clock_ns()
            self._batch.append((FLUSH, self._now, token))
            self._send()
            deadline = time.monotonic() + FLUSH_TIMEOUT_S
            while self._flushed < token and not self._eof:
                if not self._pump(deadline - time.monotonic()):
                    break
            self._raise_reported()
            if self._flushed < token:
                raise LogError(f"log {self.path}: expected the writer process to flush, "
                               f"found {'it gone' if self._eof else 'no answer'}",
                               path=self.path)

    def close(self) -> None:
        """Send the rest, let the child write the summary and close the file, wait for it to
        end. Raises the child's errors not raised yet. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            writer_zygote.LIVE.discard(self)
            try:
                self._now = self._clock_ns()
                self._batch.append((CLOSE, self._now))
                try:
                    self._send_batch()
                except LogError as e:
                    self._errors.append(e)
                deadline = time.monotonic() + CLOSE_TIMEOUT_S
                while not self._eof and self._pump(deadline - time.monotonic()):
                    pass
                if not self._eof:
                    self._kill()
                    self._errors.append(LogError(
                        f"log {self.path}: expected the writer process to finish the file in "
                        f"{CLOSE_TIMEOUT_S:g} s, found it still writing (killed)",
                        path=self.path))
                elif not self._finished and len(self._errors) == self._raised:
                    self._errors.append(LogError(
                        f"log {self.path}: expected the writer process to finish the file, "
                        f"found it ended without doing so", path=self.path))
                self._join(max(deadline - time.monotonic(), 1.0))
            finally:
                self._fds()
                if self._pidfd is not None:
                    os.close(self._pidfd)
                    self._pidfd = None
            self._raise_reported(closing=True)

    # -- internals (lock held) ----------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            if self._forked:
                raise LogError(f"log {self.path}: expected the process that opened the "
                               f"writer, found a process forked from it", path=self.path)
            raise LogError(f"log {self.path}: expected an open writer, found it closed",
                           path=self.path)

    def _snapshot(self, msg: Any) -> Any:
        """What the child needs to rebuild ``msg``: its class (by id) and its field and
        header values; False for a class without a name (raw topic only)."""
        cls = type(msg)
        entry = self._classes.get(cls)
        if entry is None:
            if not getattr(cls, "msgname", ""):
                return False
            names = tuple(cls.fieldnames)
            get = attrgetter(*names) if len(names) > 1 else (
                lambda m, names=names: tuple(getattr(m, n) for n in names))
            entry = self._classes[cls] = (len(self._classes), get)
            self._batch.append((CLASS, entry[0], cls))
        return (entry[0], entry[1](msg), _HEADER(msg.get_header()))

    def _maybe_send(self, log_time_ns: int, clock: int) -> None:
        """Frames and poses alone: send after MAX_PENDING calls or 1.5 x flush_interval_s of
        log or wall time (what FlightLogWriter.write_frame waits before encoding)."""
        if self._batch_t0 is None:
            self._batch_t0 = log_time_ns
        if (len(self._batch) >= MAX_PENDING
                or abs(log_time_ns - self._batch_t0) >= self._send_interval_ns
                or clock - self._last_send_clock >= self._send_interval_ns):
            self._send()

    def _send(self) -> None:
        self._send_batch()
        self._raise_reported()

    def _send_batch(self) -> None:
        batch, self._batch, self._batch_t0, self._states = self._batch, [], None, 0
        self._last_send_clock = self._now
        try:
            data = frame(batch)
        except Exception:  # a value pickle refuses: send the others, report each such one
            data = self._frame_each(batch)
        try:
            _write_all(self._data_w, data)
        except OSError as e:
            # the child has gone: what it said before going is the error to raise
            while not self._eof and self._pump(1.0):
                pass
            if len(self._errors) == self._raised:
                self._errors.append(LogError(
                    f"cannot write log file {self.path}: the writer process has ended ({e})",
                    path=self.path))
            return
        self._batches_sent = (self._batches_sent + 1) & 0xFFFFFFFF
        if self._signal[0] != self._signals_seen:
            self._signals_seen = self._signal[0]
            self._pump(0.0)
        if self._lag() > MAX_LAG_BATCHES:
            self._wait_for_child()

    def _lag(self) -> int:
        return (self._batches_sent - DONE.unpack_from(self._signal, DONE_AT)[0]) & 0xFFFFFFFF

    def _wait_for_child(self) -> None:
        """Back-pressure: wait until the child has replayed all but half of MAX_LAG_BATCHES.
        Without it a child slowed by a busy machine could lag by a whole flight, and an
        error it meets (a full disk) would reach the flight only at close(), after the
        flight had reported its result. Gives up with a LogError after FLUSH_TIMEOUT_S
        without the child's progress."""
        lag = self._lag()
        deadline = time.monotonic() + FLUSH_TIMEOUT_S
        while lag > MAX_LAG_BATCHES // 2 and not self._eof:
            self._pump(0.0005)  # waits, reads the child's errors and sees it end
            now_lag = self._lag()
            if now_lag < lag:
                lag, deadline = now_lag, time.monotonic() + FLUSH_TIMEOUT_S
            elif time.monotonic() > deadline:
                self._errors.append(LogError(
                    f"log {self.path}: expected the writer process to replay the batches "
                    f"sent, found it {lag} behind and stalled for {FLUSH_TIMEOUT_S:g} s",
                    path=self.path))
                return

    def _frame_each(self, batch: list[tuple[Any, ...]]) -> bytes:
        kept = []
        for rec in batch:
            try:
                pickle.dumps(rec, protocol=pickle.HIGHEST_PROTOCOL)
            except Exception as e:
                self._errors.append(LogError(
                    f"log record: expected values the writer process can receive, found "
                    f"{type(e).__name__}: {e}", path=self.path))
                continue
            kept.append(rec)
        return frame(kept)

    def _pump(self, timeout_s: float) -> bool:
        """Read the child's replies, waiting up to ``timeout_s`` for the first (0: none
        waiting); False on a timeout or at EOF."""
        if self._eof:
            return False
        if timeout_s > 0:
            ready, _, _ = select.select([self._reply], [], [], timeout_s)
            if not ready:
                return False
        try:
            data, fds, _, _ = socket.recv_fds(self._reply, 1 << 16, 1)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            data, fds = b"", []
        for fd in fds:
            if self._pidfd is None:
                os.set_inheritable(fd, False)
                self._pidfd = fd
            else:
                os.close(fd)
        if not data:
            self._eof = True
            return False
        self._replies += data
        while len(self._replies) >= LENGTH.size:
            (n,) = LENGTH.unpack_from(self._replies)
            if len(self._replies) < LENGTH.size + n:
                break
            reply = pickle.loads(self._replies[LENGTH.size:LENGTH.size + n])
            self._replies = self._replies[LENGTH.size + n:]
            self._on_reply(reply)
        return True

    def _on_reply(self, reply: tuple[Any, ...]) -> None:
        kind = reply[0]
        if kind == "started":
            self._pid = reply[1]
        elif kind == "error":
            self._errors.append(LogError(reply[1], path=reply[2]))
        elif kind == "flushed":
            self._flushed = max(self._flushed, reply[1])
        elif kind == "closed":
            self.message_count, self._unreported = reply[1], reply[2]
            self._finished = True

    def _raise_reported(self, closing: bool = False) -> None:
        """Raise the first error the child reported that was not raised yet, with the count
        of the others; at close also those it only counted."""
        pending = self._errors[self._raised:]
        more, text, path = self._unreported if closing else (0, "", None)
        if not pending and not more:
            return
        self._raised = len(self._errors)
        self._unreported = (0, "", None)
        first = pending[0] if pending else LogError(text, path=path)
        extra = len(pending) + more - 1
        if extra:
            raise LogError(f"{first} (and {extra} more errors)", path=first.path) from first
        raise first

    def _kill(self) -> None:
        if self._pidfd is not None:
            try:
                signal.pidfd_send_signal(self._pidfd, signal.SIGKILL)
            except (OSError, AttributeError):
                pass

    def _join(self, timeout_s: float) -> None:
        """Wait for the child to end: its pidfd becomes readable then (Linux); elsewhere
        its pid stops answering (the zygote's children are reaped at once)."""
        if self._pidfd is not None:
            select.select([self._pidfd], [], [], timeout_s)
            return
        if self._pid is None:
            return
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                os.kill(self._pid, 0)
            except (ProcessLookupError, PermissionError):
                return
            time.sleep(0.001)

    def forget_after_fork(self) -> None:
        """In a process forked from the owner: drop the copies of the pipes (no lock: another
        thread of the owner may have held it at the fork)."""
        self._closed = self._forked = True
        self._fds()
        if self._pidfd is not None:
            os.close(self._pidfd)
            self._pidfd = None


def _close_fds(data_w: int, reply: socket.socket, page: mmap.mmap) -> None:
    os.close(data_w)
    reply.close()
    page.close()


SUPPORTED = hasattr(os, "fork") and hasattr(socket, "send_fds") and hasattr(socket, "AF_UNIX")


def open_log_writer(
    path: str | os.PathLike[str],
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    **options: Any,
) -> BackgroundLogWriter | FlightLogWriter:
    """A BackgroundLogWriter where the platform has fork and Unix sockets, else a
    FlightLogWriter; the arguments are theirs."""
    if SUPPORTED:
        return BackgroundLogWriter(path, metadata, **options)
    return FlightLogWriter(path, metadata, **options)

