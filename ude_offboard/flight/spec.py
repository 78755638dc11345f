"""What to fly: the flight options (`FlightSpec`), the mission they build, and the one control
step that the live loop (runner.py) and `replay --rerun` (replay.py) share, so that a rerun
is the same computation.

Every flight default is declared once: here, or for the link's settings in
`link.session.SessionConfig` (which FlightSpec's defaults read), or for configs in config.py.
The CLI takes its defaults from these (`flight_default`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from ude_offboard import __version__
from ude_offboard.config import DEFAULT_PRESET
from ude_offboard.control import Cascade, Command, Measurement, Mission, Reference
from ude_offboard.control.envelope import check_mission
from ude_offboard.control.identification import (
    DoubletParams,
    IdentificationPlan,
    probed,
    schedule_span_s,
)
from ude_offboard.control.missions import CsvTrajectory, Hover, Lissajous
from ude_offboard.control.params import CONTROLLERS, ControllerParams, params_to_dict
from ude_offboard.control.sequence import FlightPlan
from ude_offboard.control.toss_recovery import TossRecovery
from ude_offboard.errors import ConfigError
from ude_offboard.flight.verdict import VerdictRules
from ude_offboard.link.profiles import OUTPUTS, PROFILES, Output
from ude_offboard.link.session import SessionConfig


class MissionKind(StrEnum):
    HOVER = "hover"
    LISSAJOUS = "lissajous"  # the paper's Cases II/III curve
    TOSS = "toss"  # the five-stage recovery of Case I
    TRAJECTORY = "trajectory"  # a CSV file
    IDENTIFY = "identify"  # hover with attitude doublets (`ude-offboard identify`)


MISSIONS = tuple(m.value for m in MissionKind)


class Origin(StrEnum):
    """Where a mission's (0, 0, 0) is."""

    TAKEOFF = "takeoff"  # the vehicle's position when the flight starts (altitude: above it
    #                      when it starts on the ground; an air start keeps the local altitude)
    LOCAL = "local"  # the flight stack's local origin (its EKF origin, not always the pad)


ORIGINS = tuple(o.value for o in Origin)


def _session_default(name: str) -> Any:
    return SessionConfig.__dataclass_fields__[name].default


@dataclass(frozen=True)
class FlightSpec:
    """What to fly and how: everything the CLI's flight options resolve to."""

    connect: str
    output: str = field(default=_session_default("output"))
    mission: str = MissionKind.LISSAJOUS
    trajectory_csv: str | None = None
    duration_s: float = 60.0
    config_path: str | None = None  # None: the bundled Mambo config
    preset: str = DEFAULT_PRESET
    controller: str | None = None  # None: the preset's
    profile: str = "px4"
    log_path: str | None = None
    rate_hz: float = field(default=_session_default("rate_hz"))
    stale_s: float = field(default=_session_default("stale_s"))
    min_rate_hz: float = field(default=_session_default("min_rate_hz"))
    max_rtt_s: float = field(default=_session_default("max_rtt_s"))
    setup_timeout_s: float = 30.0
    arm_order: str | None = None  # None: the profile's ("mode_then_arm" for PX4)
    signing_key_file: str | None = None  # MAVLink 2 signing (config.read_signing_key)
    origin: str = Origin.TAKEOFF
    altitude_m: float | None = None  # hover / Lissajous altitude above the origin (None: 1 m)
    center_ne_m: tuple[float, float] | None = None  # hover / Lissajous centre (None: 0, 0)
    vehicle_sysid: int = 1  # the vehicle's MAVLink system id; 0: the first autopilot heard
    max_error_m: float = field(default=VerdictRules.__dataclass_fields__["max_error_m"].default)
    set_params: bool = False  # set the profile's setpoint parameters (ArduPilot) if wrong
    arming_delay_s: float | None = None  # motors idle after arming; None: the profile's
    identify_amplitude_deg: float = 5.0  # --mission identify: roll/pitch doublets (yaw 2x)

    def __post_init__(self) -> None:
        if self.output not in OUTPUTS:
            raise ConfigError("output", " | ".join(OUTPUTS), self.output)
        object.__setattr__(self, "output", Output(self.output))
        if self.origin not in ORIGINS:
            raise ConfigError("origin", " | ".join(ORIGINS), self.origin)
        object.__setattr__(self, "origin", Origin(self.origin))
        if self.altitude_m is not None and not (
                isinstance(self.altitude_m, (int, float)) and math.isfinite(self.altitude_m)
                and self.altitude_m > 0):
            raise ConfigError("altitude", "a number of metres > 0", self.altitude_m)
        if self.center_ne_m is not None:
            c = self.center_ne_m
            if not (isinstance(c, (list, tuple)) and len(c) == 2 and all(
                    isinstance(v, (int, float)) and math.isfinite(v) for v in c)):
                raise ConfigError("center", "N,E in metres", c)
            object.__setattr__(self, "center_ne_m", (float(c[0]), float(c[1])))
        if self.mission not in MISSIONS:
            raise ConfigError("mission", " | ".join(MISSIONS), self.mission)
        object.__setattr__(self, "mission", MissionKind(self.mission))
        if self.controller is not None and self.controller not in CONTROLLERS:
            raise ConfigError("controller", " | ".join(CONTROLLERS), self.controller)
        if self.profile not in PROFILES:
            raise ConfigError("profile", " | ".join(sorted(PROFILES)), self.profile)
        if isinstance(self.vehicle_sysid, bool) or not isinstance(self.vehicle_sysid, int) \
                or not 0 <= self.vehicle_sysid <= 255:
            raise ConfigError("vehicle-sysid", "an integer 0..255", self.vehicle_sysid)
        if self.mission == MissionKind.TRAJECTORY and not self.trajectory_csv:
            raise ConfigError("trajectory", "a CSV file for --mission trajectory", None)
        for key, value in (("duration", self.duration_s), ("setup-timeout", self.setup_timeout_s),
                           ("rate", self.rate_hz), ("stale", self.stale_s),
                           ("min-rate-hz", self.min_rate_hz), ("max-rtt", self.max_rtt_s),
                           ("max-error-m", self.max_error_m),
                           ("amplitude-deg", self.identify_amplitude_deg)):
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise ConfigError(key, "a number > 0", value)

    def as_dict(self) -> dict[str, Any]:
        """The options as plain JSON types (the log's `flight` metadata; `FlightSpec(**d)`)."""
        return {k: (str(v) if isinstance(v, StrEnum) else list(v) if isinstance(v, tuple)
                    else v) for k, v in dataclasses.asdict(self).items()}


def flight_default(name: str) -> Any:
    """FlightSpec's default for a field (the CLI's defaults come from here)."""
    return FlightSpec.__dataclass_fields__[name].default


def read_trajectory(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError("trajectory", "a readable CSV file", f"{path}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError("trajectory", "a UTF-8 text CSV file", f"{path}: binary data") from None


def build_mission(spec: FlightSpec, params: ControllerParams, csv_text: str | None = None
                  ) -> tuple[Mission, float]:
    """The mission and the total plan time to fly (take-off and ramp included).

    `csv_text` is the trajectory file's content when it is already at hand (replay keeps
    it in the log's metadata); otherwise the file named in the spec is read. A mission whose
    reference leaves the geofence or the vehicle's speed and acceleration limits is refused
    here, before take-off (control/envelope.py)."""
    v, fence = params.vehicle, params.geofence
    if spec.mission == MissionKind.TOSS:
        if params.toss is None:
            raise ConfigError(f"presets.{params.preset}.toss", "a [toss] table for --mission "
                              "toss", "missing")
        hold = (0.0, 0.0, -params.toss.height_m)
        why = fence.breach(hold) if fence is not None else None
        if why is not None:
            raise ConfigError("toss.height_m", "a hold point inside the geofence", why)
        return TossRecovery(params.toss, v), spec.duration_s
    north, east = spec.center_ne_m or (0.0, 0.0)
    if spec.mission == MissionKind.HOVER:
        mission: Mission = Hover((north, east, -(spec.altitude_m or 1.0)))
        plan = FlightPlan(mission, ramp_s=0.0)
        span_s = 1.0
    elif spec.mission == MissionKind.IDENTIFY:
        if spec.output != Output.ATTITUDE:
            raise ConfigError("output", "'attitude' for --mission identify (it identifies the "
                              "flight stack's attitude loop)", spec.output)
        a = spec.identify_amplitude_deg
        probe = DoubletParams(amplitude_deg=a, yaw_amplitude_deg=2.0 * a,
                              max_tilt_deg=max(20.0, 3.0 * a))
        mission = Hover((north, east, -(spec.altitude_m or 1.0)))
        plan = IdentificationPlan(mission, probe)
        span_s = schedule_span_s(probe)
        check_mission(mission, 1.0, v, fence, source=str(spec.mission))
        return plan, plan.mission_start_s + span_s
    elif spec.mission == MissionKind.LISSAJOUS:
        mission = Lissajous(center_ne_m=(north, east), altitude_m=spec.altitude_m or 1.0)
        plan = FlightPlan(mission)
        span_s = spec.duration_s
    else:
        path = Path(spec.trajectory_csv or "")
        text = csv_text if csv_text is not None else read_trajectory(path)
        csv = CsvTrajectory.from_text(text, source=str(path))
        mission, plan = csv, FlightPlan(csv, ramp_s=0.0)
        span_s = csv.start_time_s + csv.knots_s[-1]
    check_mission(mission, span_s, v, fence, source=str(spec.trajectory_csv or spec.mission))
    return plan, plan.mission_start_s + spec.duration_s


def start_mission(spec: FlightSpec, mission: Mission, meas: Measurement, airborne: bool
                  ) -> None:
    """The flight starts (the session is ACTIVE): place the mission (`--origin`). The live
    loop and replay --rerun both call this, at the same step."""
    if spec.origin == Origin.TAKEOFF and isinstance(mission, FlightPlan):
        n, e, d = meas.pos_ned_m
        mission.origin_ned_m = (n, e, 0.0 if airborne else d)


def mission_abort(mission: Mission) -> str | None:
    """Why the mission asks to stop and land now (the identification's tilt bound), or None."""
    return mission.abort_reason if isinstance(mission, IdentificationPlan) else None


def mission_origin(mission: Mission) -> tuple[float, float, float]:
    """Where the mission's (0, 0, 0) is (the geofence is centred on it)."""
    return mission.origin_ned_m if isinstance(mission, FlightPlan) else (0.0, 0.0, 0.0)


def control_step(mission: Mission, cascade: Cascade, t_m: float, dt_s: float,
                 meas: Measurement) -> tuple[Reference, Command]:
    """One controlled step: the mission's reference at mission time t_m, then the cascade."""
    ref = mission.reference(t_m, meas)
    if isinstance(mission, IdentificationPlan):
        return ref, probed(cascade.update(dt_s, meas, ref), mission.attitude_probe(t_m))
    if mission.motors_enabled:
        return ref, cascade.update(dt_s, meas, ref)
    # Waiting for the launch (toss stage 1): motors off, nothing integrates; the first
    # controlled step starts the reference model at the measured attitude.
    cascade.reset()
    return ref, Command(thrust_n=0.0, q_m_wxyz=meas.q_wxyz, valid=True)


def log_metadata(spec: FlightSpec, params: ControllerParams, extra: dict | None = None
                 ) -> dict[str, Any]:
    """The log's metadata records: the resolved config, the flight options, the software."""
    meta: dict[str, Any] = {
        "config": params_to_dict(params),
        "flight": spec.as_dict(),
        "software": {"package": "ude-offboard", "version": __version__,
                     "command_line": " ".join(sys.argv)},
        **(extra or {}),
    }
    if spec.mission == MissionKind.TRAJECTORY:
        meta["trajectory"] = read_trajectory(Path(spec.trajectory_csv or ""))
    return meta
