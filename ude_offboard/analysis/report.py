"""Flight reports: the paper's Table II metrics and link health, from a flight's records.

Inputs are the per-step `/ude/state` records the runner logs (see flight/runner.py for the
fields), the send times of the setpoints and the logged events. Metrics:
- position RMSE per axis (m) of pos_ned_m against the position reference;
- roll, pitch, yaw tracking RMSE (deg), each against q_m (the reference model's output,
  what the attitude loop tracks) and against q_r (the thrust-vectoring target): the error is
  the ZYX Euler angle difference wrapped to (-180, 180], as the paper plots E_Roll etc.;
- setpoint rate (Hz) and receive-to-send latency p50/p99 (ms);
- failsafe, mode-drop and stage events.
The default window is the mission proper: the records after the flight plan's take-off,
settle and ramp stages (or all active records for missions without them).

One time base: mission time, the seconds since the session became ACTIVE (armed and in
OFFBOARD: the runner's mission clock, `t_mission_s`, docs/design.md §10), for the window,
the stages and the events, with the vehicle time (`t_s`, since boot) beside it. `build_report`
takes its window in vehicle time (the experiments compute theirs so); `report_from_flight`
takes the user's in mission time. The events' own `t_s` is the session's clock (the wall
clock against a real vehicle); their vehicle time is found from their log time and the state
records' (the vehicle time of the last record logged before the event plus the log time
since), so a fail-stop is listed at the mission second it happened.

Reading (`read_flight`): the log once, only `/ude/state` and `/ude/events`, and of each state
record only the fields the report (and, for `--plots`, the figures) use: a 60 s lockstep log
reports in under a second (docs/design.md §6).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ude_offboard.control import quaternion as qm
from ude_offboard.control.sequence import PREPARATION_STAGES
from ude_offboard.flight.verdict import VERDICT_EVENT, VerdictTracker
from ude_offboard.link.session_events import FAULT_EVENTS
from ude_offboard.log import EVENTS_TOPIC, STATE_TOPIC, read_log
from ude_offboard.log.reader import FlightLogContents

# The /ude/state fields the report reads (read_flight decodes only these).
REPORT_FIELDS: tuple[str, ...] = (
    "t_s", "t_mission_s", "active", "stage_name", "sent", "latency_s", "pos_ned_m",
    "pos_ref_ned_m", "q_wxyz", "q_m_wxyz", "q_r_wxyz",
)


@dataclass(frozen=True)
class FlightReport:
    """Times in mission time (s since ACTIVE) unless named _vehicle_. ``events``: the logged
    events ({kind, text, t_s: the session's clock}) with ``t_vehicle_s`` and ``t_mission_s``
    where the log gives them."""

    window_s: tuple[float, float]
    samples: int
    rmse_pos_m: tuple[float, float, float]
    rmse_att_vs_qm_deg: tuple[float, float, float]
    rmse_att_vs_qr_deg: tuple[float, float, float]
    max_pos_err_m: tuple[float, float, float]
    setpoint_rate_hz: float
    latency_p50_ms: float
    latency_p99_ms: float
    events: list[dict] = field(default_factory=list)
    stages: dict[str, float] = field(default_factory=dict)  # stage name -> first time (s)
    recovered_note: str = ""
    verdict: dict = field(default_factory=dict)  # flight/verdict.py Verdict.as_dict()
    window_vehicle_s: tuple[float, float] = (math.nan, math.nan)
    mission_start_vehicle_s: float = math.nan  # vehicle time of mission time 0

    def to_json(self) -> str:
        """JSON with null where a metric has no value (NaN is not JSON)."""
        return json.dumps(json_safe(asdict(self)), indent=2, allow_nan=False)


def json_safe(x: object) -> object:
    """Plain JSON types with None for a non-finite float (NaN is not JSON)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def euler_deg(q: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    """(N, 3) ZYX roll, pitch, yaw (deg) of N quaternions (w, x, y, z), in one call of the
    control core's conversion on arrays (control/elementwise.py)."""
    a = np.asarray(q, dtype=float).reshape(-1, 4)
    if not len(a):
        return np.zeros((0, 3))
    return np.degrees(np.column_stack(qm.to_euler_zyx((a[:, 0], a[:, 1], a[:, 2], a[:, 3]))))


def euler_errors_deg(q: Sequence[Sequence[float]], q_ref: Sequence[Sequence[float]]) -> np.ndarray:
    """(N, 3) roll/pitch/yaw differences euler(q_ref) - euler(q), wrapped, in degrees."""
    return _wrap_deg(euler_deg(q_ref) - euler_deg(q))


def rms(x: np.ndarray) -> tuple[float, ...]:
    """Per-column RMS of an (N, k) array; NaN for each column when N = 0."""
    if x.size == 0:
        return (math.nan,) * x.shape[1]
    return tuple(float(v) for v in np.sqrt(np.mean(x * x, axis=0)))


def peak(x: np.ndarray) -> tuple[float, ...]:
    """Per-column max |x| of an (N, k) array; NaN for each column when N = 0."""
    if x.size == 0:
        return (math.nan,) * x.shape[1]
    return tuple(float(v) for v in np.max(np.abs(x), axis=0))


def mission_start_s(records: Sequence[Mapping]) -> float:
    """Vehicle time (s) at which the mission clock started: the first ACTIVE record's t_s
    minus its t_mission_s (the runner's clock, started on the first tick after ACTIVE; the
    same for every active record, so also for a subset of them); NaN when the flight never
    became ACTIVE."""
    for r in records:
        if r.get("active", True):
            return float(r["t_s"]) - float(r.get("t_mission_s", 0.0))
    return math.nan


def vehicle_times_s(log_times_ns: Sequence[int], state_log_times_ns: Sequence[int],
                    state_t_s: Sequence[float]) -> list[float]:
    """The vehicle time at each of ``log_times_ns``: that of the last state record logged at
    or before it (the first one, for earlier times) plus the log time since. NaN without
    state records."""
    if not len(state_t_s):
        return [math.nan] * len(log_times_ns)
    order = np.argsort(np.asarray(state_log_times_ns, dtype=np.int64), kind="stable")
    ref_ns = np.asarray(state_log_times_ns, dtype=np.int64)[order]
    ref_t = np.asarray(state_t_s, dtype=float)[order]
    at = np.asarray(log_times_ns, dtype=np.int64)
    i = np.clip(np.searchsorted(ref_ns, at, side="right") - 1, 0, len(ref_ns) - 1)
    return (ref_t[i] + (at - ref_ns[i]) * 1e-9).tolist()


def default_window(records: Sequence[Mapping]) -> tuple[float, float]:
    """Vehicle-time window of the mission proper: after take-off, settle and ramp."""
    active = [r for r in records if r.get("active", True)]
    mission = [r for r in active if r.get("stage_name") not in PREPARATION_STAGES]
    use = mission or active
    if not use:
        return (math.nan, math.nan)
    return (float(use[0]["t_s"]), float(use[-1]["t_s"]))


def build_report(
    records: Sequence[Mapping],
    setpoint_times_s: Iterable[float] = (),
    events: Iterable[Mapping] = (),
    window: tuple[float, float] | None = None,
) -> FlightReport:
    if window is None:
        window = default_window(records)
    t0, t1 = window
    sel = [r for r in records if r.get("active", True) and t0 <= r["t_s"] <= t1]
    pos = np.array([r["pos_ned_m"] for r in sel], dtype=float).reshape(-1, 3)
    ref = np.array([r["pos_ref_ned_m"] for r in sel], dtype=float).reshape(-1, 3)
    e_pos = ref - pos
    q = [r["q_wxyz"] for r in sel]
    e_qm = euler_errors_deg(q, [r["q_m_wxyz"] for r in sel])
    e_qr = euler_errors_deg(q, [r["q_r_wxyz"] for r in sel])
    lat = np.array([r.get("latency_s") for r in sel if r.get("sent")], dtype=float)
    lat = lat[np.isfinite(lat)]
    times = sorted(t for t in setpoint_times_s if t0 <= t <= t1)
    rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0
    start = mission_start_s(records)
    stages: dict[str, float] = {}
    for r in records:
        stages.setdefault(str(r.get("stage_name", "")), float(r["t_s"]) - start)
    listed = []
    for e in events:
        ev = dict(e)
        if "t_vehicle_s" in ev:
            ev["t_mission_s"] = float(ev["t_vehicle_s"]) - start
        listed.append(ev)
    return FlightReport(
        window_s=(float(t0) - start, float(t1) - start),
        window_vehicle_s=(float(t0), float(t1)),
        mission_start_vehicle_s=start,
        samples=len(sel),
        rmse_pos_m=rms(e_pos),  # type: ignore[arg-type]
        rmse_att_vs_qm_deg=rms(e_qm),  # type: ignore[arg-type]
        rmse_att_vs_qr_deg=rms(e_qr),  # type: ignore[arg-type]
        max_pos_err_m=peak(e_pos),  # type: ignore[arg-type]
        setpoint_rate_hz=float(rate),
        latency_p50_ms=float(np.percentile(lat, 50) * 1e3) if lat.size else math.nan,
        latency_p99_ms=float(np.percentile(lat, 99) * 1e3) if lat.size else math.nan,
        events=listed,
        stages=stages,
    )


def format_report(rep: FlightReport, title: str = "Tracking (Table II metrics)") -> str:
    def f(v: float, nd: int) -> str:
        return "-" if not math.isfinite(v) else f"{v:.{nd}f}"

    lines = [
        f"{title}: window {f(rep.window_s[0], 2)}-{f(rep.window_s[1], 2)} s mission time "
        f"(vehicle {f(rep.window_vehicle_s[0], 2)}-{f(rep.window_vehicle_s[1], 2)} s), "
        f"{rep.samples} samples",
        f"{'metric':<26}{'x / roll':>12}{'y / pitch':>12}{'z / yaw':>12}",
        f"{'position RMSE (m)':<26}" + "".join(f"{f(v, 4):>12}" for v in rep.rmse_pos_m),
        f"{'position max |err| (m)':<26}" + "".join(f"{f(v, 4):>12}" for v in rep.max_pos_err_m),
        f"{'attitude RMSE vs q_m (deg)':<26}"
        + "".join(f"{f(v, 3):>12}" for v in rep.rmse_att_vs_qm_deg),
        f"{'attitude RMSE vs q_r (deg)':<26}"
        + "".join(f"{f(v, 3):>12}" for v in rep.rmse_att_vs_qr_deg),
        f"setpoint rate {f(rep.setpoint_rate_hz, 1)} Hz; receive-to-send latency "
        f"p50 {f(rep.latency_p50_ms, 3)} ms, p99 {f(rep.latency_p99_ms, 3)} ms",
    ]
    if rep.stages:
        lines.append("stages (mission time): "
                     + ", ".join(f"{k} @ {f(v, 2)} s" for k, v in rep.stages.items()))
    notable = [e for e in rep.events if e.get("kind") in FAULT_EVENTS]
    lines.append(f"events: {len(rep.events)} ({len(notable)} failsafe/mode-drop)")
    for e in notable:
        lines.append(f"  {f(e.get('t_mission_s', math.nan), 2):>8} s (vehicle "
                     f"{f(e.get('t_vehicle_s', math.nan), 2)} s): {e.get('kind')}: "
                     f"{e.get('text', '')}")
    if rep.recovered_note:
        lines.append(rep.recovered_note)
    if rep.verdict:
        reasons = rep.verdict.get("reasons") or []
        lines.append(f"verdict: {rep.verdict.get('verdict')}"
                     + (f" ({'; '.join(reasons)})" if reasons else ""))
    return "\n".join(lines)


@dataclass
class FlightLog:
    """What a command reads of a log, once (`read_flight`): the contents of the topics the
    report needs, and the state records with only the ``fields`` asked for."""

    contents: FlightLogContents
    records: list[dict[str, Any]]


def read_flight(path: str, fields: Sequence[str] = REPORT_FIELDS,
                estimate: str = "companion") -> FlightLog:
    """Read a log for `report_from_flight` (and plots.plot_flight, given its fields too).
    estimate="ulog" reads every topic (the imported `/px4/...` ones)."""
    topics = None if estimate == "ulog" else (STATE_TOPIC, EVENTS_TOPIC)
    contents = read_log(path, topics=topics)
    return FlightLog(contents, contents.state_records(tuple(dict.fromkeys(fields))))


def report_from_flight(flight: FlightLog, window: tuple[float, float] | None = None,
                       estimate: str = "companion") -> FlightReport:
    """The report of a flight read by `read_flight`. ``window``: mission time (s).
    estimate="ulog": of PX4's onboard estimate, added by `import FLIGHT.ulg --into LOG`
    (log/ulog_import.py)."""
    contents, records = flight.contents, flight.records
    state_msgs, event_msgs = contents.messages(STATE_TOPIC), contents.messages(EVENTS_TOPIC)
    t_vehicle = vehicle_times_s([m.log_time_ns for m in event_msgs],
                                [m.log_time_ns for m in state_msgs], [r["t_s"] for r in records])
    events = [{**m.value, "t_vehicle_s": t} for m, t in zip(event_msgs, t_vehicle, strict=True)]
    start = mission_start_s(records)
    if window is not None:
        window = (window[0] + start, window[1] + start)
    if estimate == "ulog":
        from ude_offboard.log.ulog_import import with_onboard_estimate  # only for this case

        records = with_onboard_estimate(contents, records)
    sent = [r["t_s"] for r in records if r.get("sent")]
    rep = build_report(records, sent, events, window)
    verdict = contents.metadata_json(VERDICT_EVENT)
    if verdict is None:
        # A log without the verdict record: the companion never finished the flight (killed,
        # crashed, cut log). Judge what the log holds, and that it did not finish; the
        # tracker needs every field of the records.
        tracker = VerdictTracker()
        for rec in contents.state_records():
            tracker.on_record(rec)
        for ev in events:
            tracker.on_event(ev)
        verdict = tracker.verdict(False, "the log ends without a verdict: the companion did "
                                         "not finish the flight").as_dict()
    note = ""
    if contents.truncated:
        note = (f"log truncated: recovered {contents.recovered_messages} messages"
                + (f" ({contents.error})" if contents.error else ""))
    return FlightReport(**{**rep.__dict__, "recovered_note": note, "verdict": verdict})


def report_from_log(path: str, window: tuple[float, float] | None = None,
                    estimate: str = "companion") -> FlightReport:
    """The report of a (possibly truncated) log file; ``window`` in mission time (s)."""
    return report_from_flight(read_flight(path, estimate=estimate), window, estimate)
