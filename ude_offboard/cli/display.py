"""What a command prints while it works, and where (docs/design.md §7.1).

- The result, a table or with `--json` one JSON object (with the package's `version`), goes
  to stdout, always.
- Messages (what is flown, where a log or figure went, how a flight ended) go to stdout, or
  to stderr with `--json` so that stdout holds the object alone; `--quiet` drops them.
  `--verbose` adds a flight's event stream and its status lines (mission time beside the
  vehicle's, flight/status_line.StatusLine).
- Progress is drawn on stderr only when stderr is a terminal and not `--quiet`: a bar with
  ETA per flight (mission seconds, `demo`, `fly`, `experiment`), per log (`replay`), or a
  spinner with the elapsed time (plotting, which reports no steps). In a pipe nothing is
  drawn, so logs and captured output hold the same lines run to run.

The library below the CLI never draws: it takes optional callbacks (`status`, `progress`) and
this module turns them into a display (the layer rule, docs/design.md §2.1).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any, TextIO

from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    SpinnerColumn,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from ude_offboard import __version__
from ude_offboard.analysis.report import json_safe
from ude_offboard.flight.status_line import StatusLine

REFRESH_HZ = 4  # redraws per second of a live display: enough for seconds-long steps


def _is_terminal(stream: TextIO | None) -> bool:
    try:
        return stream is not None and stream.isatty()
    except (AttributeError, ValueError):  # a replaced or closed stream
        return False


def json_text(command: str, fields: Mapping[str, Any]) -> str:
    """One JSON object: `version` (the package's), `command`, then the fields; non-finite
    numbers as null (NaN is not JSON)."""
    doc = {"version": __version__, "command": command, **fields}
    return json.dumps(json_safe(doc), indent=2, allow_nan=False)


class Bars:
    """The tasks of one live display; every method does nothing when nothing is drawn."""

    def __init__(self, progress: Progress | None) -> None:
        self._p = progress

    def add(self, description: str, total: float | None = None) -> TaskID | None:
        if self._p is None:
            return None
        return self._p.add_task(description, total=total, done="", note="")

    def update(self, task: TaskID | None, completed: float | None = None,
               total: float | None = None, done: str | None = None,
               note: str | None = None) -> None:
        if self._p is None or task is None:
            return
        fields: dict[str, Any] = {}
        if done is not None:
            fields["done"] = done
        if note is not None:
            fields["note"] = note
        if total is not None:
            self._p.update(task, total=total)
        self._p.update(task, completed=completed, **fields)

    def finish(self, task: TaskID | None, note: str | None = None) -> None:
        if self._p is None or task is None:
            return
        total = next(t.total for t in self._p.tasks if t.id == task)
        if total is None:
            self._p.update(task, total=1.0)
            total = 1.0
        self.update(task, completed=total, note=note)
        self._p.stop_task(task)


class Display:
    """A command's output, from its `--quiet`, `--verbose` and `--json` options."""

    def __init__(self, quiet: bool = False, verbose: bool = False,
                 json_out: bool = False) -> None:
        self.quiet = quiet
        self.verbose = verbose and not quiet
        self.json = json_out
        self.live = not quiet and _is_terminal(sys.stderr)
        self._progress: Progress | None = None

    @classmethod
    def from_args(cls, args: Any) -> Display:
        return cls(quiet=bool(getattr(args, "quiet", False)),
                   verbose=bool(getattr(args, "verbose", False)),
                   json_out=bool(getattr(args, "json", False)))

    # -- text ----------------------------------------------------------------------
    def result(self, text: str) -> None:
        """The table or the JSON object: stdout, whatever the options."""
        print(text, flush=True)

    def result_json(self, command: str, fields: Mapping[str, Any]) -> None:
        self.result(json_text(command, fields))

    def message(self, text: str) -> None:
        """A line about the work (not the result): dropped with --quiet."""
        if not self.quiet:
            self._emit(text, sys.stderr if self.json else sys.stdout)

    def detail(self, text: str) -> None:
        """A line of the event stream: --verbose only."""
        if self.verbose:
            self._emit(text, sys.stderr if self.json else sys.stdout)

    def _emit(self, text: str, stream: TextIO) -> None:
        p = self._progress
        if p is not None and (stream is sys.stderr or _is_terminal(stream)):
            # Above the live display (the same terminal): rich keeps the bars below it.
            p.console.print(text, markup=False, highlight=False, emoji=False,
                            soft_wrap=True)
        else:
            print(text, file=stream, flush=True)

    # -- progress ------------------------------------------------------------------
    @contextmanager
    def bars(self) -> Iterator[Bars]:
        """A live display on stderr for the `with` block (a terminal only), cleared at its
        end so that the result follows the messages."""
        if not self.live or self._progress is not None:
            yield Bars(self._progress)
            return
        progress = Progress(
            SpinnerColumn(), TextColumn("{task.description}"), BarColumn(bar_width=30),
            TextColumn("{task.fields[done]}"), TimeElapsedColumn(), TextColumn("ETA"),
            TimeRemainingColumn(), TextColumn("{task.fields[note]}"),
            console=Console(stderr=True, force_terminal=True, highlight=False),
            transient=True, redirect_stdout=False, redirect_stderr=False,
            refresh_per_second=REFRESH_HZ)
        with progress:
            self._progress = progress
            try:
                yield Bars(progress)
            finally:
                self._progress = None

    @contextmanager
    def spinner(self, description: str) -> Iterator[None]:
        """For work that reports no steps: a spinner with the elapsed time."""
        with self.bars() as bars:
            task = bars.add(description)
            yield
            bars.finish(task)


class FlightView:
    """A flight's `status` callback on the display: on a terminal, a bar of mission seconds
    against the plan with ETA, the stage and |e|; with --verbose every event line and, in a
    pipe, every periodic status line (on a terminal the bar shows those)."""

    def __init__(self, display: Display, bars: Bars, name: str) -> None:
        self.display = display
        self.bars = bars
        self.name = name
        self.task = bars.add(name)

    def __call__(self, line: str) -> None:
        s = line if isinstance(line, StatusLine) else None
        if s is None or s.event or not self.display.live:
            self.display.detail(line)
        if s is not None and not s.event:
            self.show(s)

    def show(self, s: StatusLine) -> None:
        note = f"{s.stage}"
        if s.error_m is not None:
            note += f"  |e| {s.error_m * 1000:.1f} mm"
        if s.t_mission_s is None:
            self.bars.update(self.task, done="set-up", note=note)
            return
        plan = s.plan_s if math.isfinite(s.plan_s) and s.plan_s > 0 else None
        # Past the plan the vehicle lands: the bar stays full, the stage (STOPPING) says so.
        t = min(max(0.0, s.t_mission_s), plan) if plan else max(0.0, s.t_mission_s)
        self.bars.update(self.task, completed=t, total=plan,
                         done=f"{t:5.1f}/{s.plan_s:.0f} s", note=note)

    def finish(self, note: str | None = None) -> None:
        self.bars.finish(self.task, note)
