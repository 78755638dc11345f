"""Replaying a log: `rerun` (the controller again on the logged telemetry) and `resend`.

--rerun rebuilds the controller and the mission from the log's metadata (the resolved
config and flight options), feeds them the logged telemetry frames in the order they were
received, and compares every command with the logged one, field by field and exactly: the
loop is deterministic (its only inputs are the telemetry and the step at which the session
became active, both in the log). Exit 1 with a summary of the first mismatches.

--to resends the vehicle's frames (exact bytes) at their recorded timing, scaled by
--speed, so a ground station can watch a past flight.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ude_offboard.control import Cascade
from ude_offboard.control.params import params_from_dict
from ude_offboard.errors import ConfigError, LogError
from ude_offboard.flight.spec import FlightSpec, build_mission, control_step, start_mission
from ude_offboard.link import Link, OffboardSession, SessionConfig, get_profile
from ude_offboard.link.codec import actuator_target, attitude_target
from ude_offboard.link.connection import mavlink
from ude_offboard.link.profiles import Output
from ude_offboard.log import read_log

MIN_SPEED, MAX_SPEED = 1e-3, 1e3  # resend pace: slower than real time by 1000x at most
PROGRESS_EVERY = 200  # steps or frames between progress calls (a display needs no more)
COMPARED = ("valid", "thrust_n", "torque_frd_nm", "q_m_wxyz", "omega_m_frd_rad_s", "q_r_wxyz")
SETPOINTS = ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET")


def _fields(msg: object) -> dict:
    d = msg.to_dict()  # type: ignore[attr-defined]
    d.pop("mavpackettype", None)
    return d


def _wire_fields(msg: object, like: object) -> dict:
    """`msg` as it reads after a trip through the wire (float32 fields), framed like `like`."""
    mav = mavlink.MAVLink(None, srcSystem=like.get_srcSystem(),  # type: ignore[attr-defined]
                          srcComponent=like.get_srcComponent())  # type: ignore[attr-defined]
    mav.seq = like.get_seq()  # type: ignore[attr-defined]
    return _fields(mav.decode(bytearray(msg.pack(mav))))  # type: ignore[attr-defined]


def _logged_setpoints(contents: object) -> dict[int, object]:
    """Sent setpoints by the vehicle tick they answer (time_boot_ms / time_usec)."""
    out: dict[int, object] = {}
    for _, msg in contents.mavlink("tx"):  # type: ignore[attr-defined]
        name = msg.get_type()
        if name == "SET_ATTITUDE_TARGET":
            out[int(msg.time_boot_ms) * 1000] = msg
        elif name == "SET_ACTUATOR_CONTROL_TARGET":
            out[int(msg.time_usec)] = msg
    return out


@dataclass
class RerunResult:
    steps: int = 0
    compared: int = 0
    frames_compared: int = 0
    mismatches: list[str] = field(default_factory=list)
    mismatch_count: int = 0
    truncated: bool = False
    recovered_messages: int = 0
    note: str = ""

    @property
    def ok(self) -> bool:
        return self.mismatch_count == 0 and self.compared > 0


def _same(a: object, b: object) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def rerun(path: str, max_reported: int = 10,
          progress: Callable[[int, int], None] | None = None) -> RerunResult:
    """`progress(steps replayed, steps logged)` is called every PROGRESS_EVERY steps."""
    contents = read_log(path)
    res = RerunResult(truncated=contents.truncated,
                      recovered_messages=contents.recovered_messages)
    config = contents.metadata_json("config")
    flight = contents.metadata_json("flight")
    if config is None or flight is None:
        raise LogError(f"{path}: expected 'config' and 'flight' metadata, found "
                       f"{sorted(contents.metadata)}")
    params = params_from_dict(config)
    try:
        spec = FlightSpec(**flight)
    except TypeError as e:
        raise LogError(f"{path}: flight options in the metadata do not match this version: "
                       f"{e}") from None
    mission, _ = build_mission(spec, params, csv_text=contents.metadata_json("trajectory"))
    cascade = Cascade(params)
    records = contents.state_records()
    logged_tx = _logged_setpoints(contents)
    profile = get_profile(spec.profile)
    # The live session only takes the vehicle's own messages, after its first HEARTBEAT:
    # feed the same filter (it sends nothing and reads no clock).
    session = OffboardSession(profile, params.vehicle, SessionConfig(output=spec.output))
    k = 0
    activated = False
    t_active = 0.0
    for _, msg in contents.mavlink("rx"):
        sample = session.on_message(msg, 0.0)
        if sample is None or not sample.new_tick:
            continue  # the runner skips unusable ticks the same way
        if k >= len(records):
            break  # the log ends (or was cut) before this step's state was written
        rec = records[k]
        k += 1
        res.steps += 1
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k, len(records))
        if rec["t_s"] != sample.t_s:
            res.mismatch_count += 1
            res.mismatches.append(f"step {k}: telemetry time {sample.t_s} != logged {rec['t_s']}")
            break
        if not rec["active"]:
            continue
        if not activated:
            activated = True
            t_active = sample.t_s
            cascade.reset()
            start_mission(spec, mission, sample.meas, session.airborne)
        # The mission clock is recomputed from the vehicle's time, not taken from the log.
        t_m = sample.t_s - t_active
        if t_m != rec["t_mission_s"]:
            res.mismatch_count += 1
            if len(res.mismatches) < max_reported:
                res.mismatches.append(f"t {rec['t_s']:.3f} s: mission time replayed {t_m} "
                                      f"!= logged {rec['t_mission_s']}")
        _, cmd = control_step(mission, cascade, t_m, sample.dt_s, sample.meas)
        mine = {
            "valid": cmd.valid,
            "thrust_n": cmd.thrust_n,
            "torque_frd_nm": list(cmd.torque_frd_nm),
            "q_m_wxyz": list(cmd.q_m_wxyz),
            "omega_m_frd_rad_s": list(cmd.omega_m_frd_rad_s),
            "q_r_wxyz": list(cascade.state.q_r_wxyz),
        }
        res.compared += 1
        diffs = [(name, mine[name], rec[name]) for name in COMPARED
                 if not _same(mine[name], rec[name])]
        sent = logged_tx.get(sample.time_boot_ms * 1000) if rec.get("sent") else None
        if sent is not None:
            res.frames_compared += 1
            tgt = {"target_system": sent.target_system, "target_component": sent.target_component}
            if spec.output == Output.ATTITUDE:
                again = attitude_target(cmd, params.vehicle, profile, sample.time_boot_ms, **tgt)
            else:
                again = actuator_target(cmd, params.vehicle, profile,
                                        sample.time_boot_ms * 1000, **tgt)
            a = _wire_fields(again, sent) if again is not None else {}
            b = _fields(sent)
            diffs += [(f"{sent.get_type()}.{k}", a.get(k), b[k]) for k in b
                      if not _same(a.get(k), b[k])]
        for name, replayed, logged in diffs:
            res.mismatch_count += 1
            if len(res.mismatches) < max_reported:
                res.mismatches.append(f"t {rec['t_s']:.3f} s: {name} replayed {replayed} "
                                      f"!= logged {logged}")
    if res.truncated:
        res.note = (f"log truncated: recovered {res.recovered_messages} messages, "
                    f"{len(records)} controller steps")
    return res


def resend(path: str, url: str, speed: float = 1.0,
           progress: Callable[[int, int], None] | None = None) -> int:
    """Send the logged vehicle frames to `url` at the recorded pace; returns frames sent.
    `progress(frames sent, frames)` is called every PROGRESS_EVERY frames."""
    if not MIN_SPEED <= speed <= MAX_SPEED:
        raise ConfigError("--speed", f"a number in [{MIN_SPEED:g}, {MAX_SPEED:g}]", speed)
    contents = read_log(path)
    frames = contents.frames("rx")
    if not frames:
        return 0
    out = Link(url)
    try:
        t0_log = frames[0].log_time_ns
        t0 = time.monotonic()
        for i, f in enumerate(frames, 1):
            if progress is not None and i % PROGRESS_EVERY == 0:
                progress(i, len(frames))
            due = t0 + (f.log_time_ns - t0_log) * 1e-9 / speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            out.write(f.data)
    finally:
        out.close()
    return len(frames)
