"""Where a lockstep flight's work runs: its threads on one CPU, its log writer on the others
(docs/design.md §10).

In lockstep the companion's control thread and the vehicle's thread take turns: one sends,
the other wakes, never both at once (the interpreter lock would serialize them anyway). On
two CPUs the scheduler still moves them apart, and every datagram then wakes a thread on the
other CPU: an inter-processor interrupt, in a virtual machine an exit to the host, and a cold
cache. The log writer's child (log/writer_process.py) is the flight's one piece of parallel
work. Kept on one CPU, the two threads hand over as a local context switch, and the child
has the other CPU to itself. Measured on the 2-core development machine, a 74 s Case II
flight: 10.5 -> 8.9 s wall, and the control thread's CPU 9.2 -> 8.0 s.

Pinning only pays when a CPU is free for the flight and one for the child: on a busy machine
a pinned flight cannot move away from a CPU another process wants. So ``auto`` pins only
when, at the flight's start, no other task is runnable on more than the CPUs left for the
child (on two CPUs: nothing else runnable).
The flight's results never depend on it: lockstep fixes the flight whatever the speed.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal

from ude_offboard.log import writer_zygote

Placement = Literal["auto", "pinned", "free"]
PLACEMENTS: tuple[Placement, ...] = ("auto", "pinned", "free")


def _current_cpu() -> int | None:
    """The CPU the calling thread runs on now (Linux), else None."""
    try:
        with open("/proc/thread-self/stat") as f:
            return int(f.read().rpartition(")")[2].split()[36])
    except (OSError, ValueError, IndexError):
        return None


def _others_idle(cpus: set[int]) -> bool:
    """No more tasks runnable right now than this thread and CPUs to spare for the rest
    (Linux's /proc/loadavg: its fourth field counts the runnable tasks, this one included).
    An instant's count, not the load average: that lags by a minute, and in a virtual
    machine kernel threads can hold it near 1 on an idle machine."""
    try:
        with open("/proc/loadavg") as f:
            runnable = int(f.read().split()[3].partition("/")[0])
    except (OSError, ValueError, IndexError):
        return False
    return runnable <= len(cpus) - 1


@contextmanager
def lockstep_placement(placement: Placement = "auto") -> Iterator[int | None]:
    """The calling thread (and the threads it starts, which inherit its CPUs) on one CPU,
    the log writer children forked meanwhile on the others; yields that CPU, or None when
    nothing was pinned (``free``; ``auto`` on a busy machine; one CPU; no affinity calls).
    The thread's CPUs are given back at the end."""
    if placement not in PLACEMENTS:
        raise ValueError(f"placement: expected one of {', '.join(PLACEMENTS)}, "
                         f"found {placement!r}")
    if placement == "free" or not hasattr(os, "sched_setaffinity"):
        yield None
        return
    cpus = set(os.sched_getaffinity(0))
    if len(cpus) < 2 or (placement == "auto" and not _others_idle(cpus)):
        yield None
        return
    here = _current_cpu()
    cpu = here if here in cpus else min(cpus)
    os.sched_setaffinity(0, {cpu})
    writer_zygote.place_children(frozenset(cpus - {cpu}))
    try:
        yield cpu
    finally:
        writer_zygote.place_children(None)
        os.sched_setaffinity(0, cpus)
