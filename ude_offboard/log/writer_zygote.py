"""The zygote of BackgroundLogWriter's children (docs/design.md §6; log/writer_process.py).

A single-threaded interpreter started once per process (``python -c``, with the caller's
sys.path) that has imported the writer's modules and forks one child per writer on request,
in a few milliseconds. Forking the caller itself is unsafe once it runs threads (the lockstep
vehicle's, a test runner's); multiprocessing's spawn imports the writer's modules again for
each log (~0.15 s of CPU), and its forkserver re-imports the caller's ``__main__`` in every
child (0.5-0.7 s each under a script that imports the flight code, and a script without a
``__name__`` guard would run again). Requests carry the child's file descriptors (SCM_RIGHTS)
and are not answered: the child reports to its writer. The zygote ignores SIGINT and
SIGCHLD (the kernel reaps its children at once); when the socket from the caller closes (it
exited, was killed, or called ``shutdown()``) it waits for the children still finishing their
files, then ends. At exit the caller closes its open writers, then stops the zygote. A
process forked from the caller drops its copies of every writer's descriptors
(``os.register_at_fork``), so a child still sees EOF when the caller dies.
"""

from __future__ import annotations

import atexit
import importlib
import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import threading
import traceback
import weakref
from typing import Any, Protocol

from ude_offboard.errors import LogError
from ude_offboard.log.writer_child import LENGTH, child_main, frame

PRELOAD = ("pymavlink.dialects.v20.ardupilotmega",)  # the default dialect
_BOOT = ("import sys, json; sys.path[:] = json.loads(sys.argv[1]); "
         "from ude_offboard.log.writer_zygote import zygote_main; zygote_main(int(sys.argv[2]))")


class Writer(Protocol):
    """What the zygote's bookkeeping needs of a BackgroundLogWriter."""

    owner_pid: int

    def close(self) -> None: ...

    def forget_after_fork(self) -> None: ...


_lock = threading.Lock()
_zygote: tuple[subprocess.Popen[bytes], socket.socket, int] | None = None  # (proc, sock, pid)
LIVE: weakref.WeakSet[Writer] = weakref.WeakSet()  # the open writers, closed at exit
_hooks_installed = False
_child_cpus: frozenset[int] | None = None  # where new children run (place_children)


def place_children(cpus: frozenset[int] | None) -> None:
    """Run the children forked from now on on ``cpus`` (None: on the CPUs of the thread that
    opens the log). A lockstep flight keeps its own threads on one CPU and its log writer
    off it (flight/cpu_placement.py)."""
    global _child_cpus
    _child_cpus = cpus


def _start_zygote() -> tuple[subprocess.Popen[bytes], socket.socket, int]:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-c", _BOOT, json.dumps([os.fspath(p) for p in sys.path]),
             str(theirs.fileno())],
            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    except BaseException:
        ours.close()
        raise
    finally:
        theirs.close()
    return proc, ours, os.getpid()


def request_child(args: dict[str, Any], fds: list[int]) -> None:
    """Ask the zygote for a child running ``child_main`` on ``fds``; no answer is awaited
    (the child reports to its writer)."""
    global _zygote, _hooks_installed
    # The child's CPUs are always sent: the zygote keeps those of the thread that started it.
    cpus = _child_cpus if _child_cpus is not None else (
        frozenset(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None)
    message = frame({**args, "cpus": cpus})
    with _lock:
        if not _hooks_installed:
            os.register_at_fork(after_in_child=_after_fork_in_child)
            atexit.register(shutdown)
            _hooks_installed = True
        for attempt in (0, 1):
            if _zygote is None or _zygote[0].poll() is not None:
                if _zygote is not None:
                    _zygote[1].close()
                _zygote = _start_zygote()
            sock = _zygote[1]
            try:
                sent = socket.send_fds(sock, [message], fds)
                sock.sendall(message[sent:])
                return
            except OSError as e:  # the zygote has died: start another, once
                sock.close()
                try:
                    _zygote[0].wait(5.0)
                except subprocess.TimeoutExpired:
                    _zygote[0].kill()
                    _zygote[0].wait()
                _zygote = None
                if attempt:
                    raise LogError(f"cannot start the log writer process: {e}",
                                   path=args["path"]) from e


def shutdown() -> None:
    """Close every open BackgroundLogWriter of this process and stop the zygote (at exit;
    the next writer starts another)."""
    global _zygote
    for writer in list(LIVE):
        if writer.owner_pid == os.getpid():
            try:
                writer.close()
            except LogError as e:
                print(f"ude-offboard: {e}", file=sys.stderr)
    with _lock:
        if _zygote is None or _zygote[2] != os.getpid():
            _zygote = None
            return
        proc, sock, _ = _zygote
        _zygote = None
        sock.close()  # the zygote's EOF: it ends
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _after_fork_in_child() -> None:
    global _zygote
    if _zygote is not None:
        _zygote[1].close()
        _zygote = None
    for writer in list(LIVE):
        writer.forget_after_fork()
    LIVE.clear()


def zygote_main(fd: int) -> None:
    """The zygote: import the writer's modules once, then fork a child per request until
    the socket from the parent closes. Single-threaded, so forking is safe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # the kernel reaps the children
    for name in PRELOAD:
        importlib.import_module(name)
    sock = socket.socket(fileno=fd)
    while True:
        request = _recv_request(sock)
        if request is None:
            # The parent has closed or gone: wait for the children still finishing their
            # files (with SIGCHLD ignored, waitpid returns once none is left), so none is
            # left without its parent.
            try:
                os.waitpid(-1, 0)
            except ChildProcessError:
                pass
            return
        args, fds = request
        if len(fds) != 4:
            for f in fds:
                os.close(f)
            continue
        cpus = args.pop("cpus", None)
        if os.fork() == 0:
            code = 1
            try:
                sock.close()
                signal.signal(signal.SIGCHLD, signal.SIG_DFL)
                if cpus:
                    try:
                        os.sched_setaffinity(0, cpus)
                    except OSError:  # CPUs gone since the request: run where allowed
                        pass
                child_main(*fds, args)
                code = 0
            except BaseException:
                traceback.print_exc()
            finally:
                os._exit(code)
        for f in fds:
            os.close(f)


def _recv_exact(sock: socket.socket, n: int) -> bytes | None:
    out = b""
    while len(out) < n:
        chunk = sock.recv(n - len(out))
        if not chunk:
            return None
        out += chunk
    return out


def _recv_request(sock: socket.socket) -> tuple[dict[str, Any], list[int]] | None:
    """One request: its length's first bytes carry the descriptors."""
    head, fds, _, _ = socket.recv_fds(sock, LENGTH.size, 4)
    if not head:
        return None
    rest = _recv_exact(sock, LENGTH.size - len(head))
    if rest is None:
        return None
    (n,) = LENGTH.unpack(head + rest)
    payload = _recv_exact(sock, n)
    if payload is None:
        return None
    return pickle.loads(payload), fds

