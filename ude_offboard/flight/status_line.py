"""The runner's status lines: what a display (cli/display.py) draws of a flight, without
the runner and the link behind it (the report's and the CLI's imports, docs/design.md §7.2)."""

from __future__ import annotations


class StatusLine(str):
    """A line for the `status` callback: the text, printable as it is, with the figures it
    states as attributes, so that a display can draw them its own way (the CLI: a live line
    with the mission's progress and ETA on a terminal, cli/display.py). Times are mission
    time (0 when the session became ACTIVE, docs/design.md §10) beside the vehicle's."""

    event: str  # the event's kind, "" for the periodic status line
    t_s: float  # vehicle time, s
    t_mission_s: float | None  # mission time, s; None before the session is ACTIVE
    plan_s: float  # the mission's planned length, mission s (its progress: t_mission_s / plan_s)
    stage: str  # the mission stage, or the session's state before and after the mission
    error_m: float | None  # |position error|, m; None when no reference is flown
    setpoint_rate_hz: float | None  # setpoints sent over the last vehicle second

    def __new__(cls, text: str, *, event: str, t_s: float, t_mission_s: float | None,
                plan_s: float, stage: str, error_m: float | None = None,
                setpoint_rate_hz: float | None = None) -> StatusLine:
        line = super().__new__(cls, text)
        line.event, line.t_s, line.t_mission_s = event, t_s, t_mission_s
        line.plan_s, line.stage, line.error_m = plan_s, stage, error_m
        line.setpoint_rate_hz = setpoint_rate_hz
        return line


def format_times(t_mission_s: float | None, t_s: float) -> str:
    """Mission time with the vehicle's beside it, as every status and event line shows them."""
    mission = "      -" if t_mission_s is None else f"{t_mission_s:7.2f}"
    return f"{mission} s (vehicle {t_s:7.2f} s)"
