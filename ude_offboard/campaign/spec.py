"""A campaign file (TOML): what to fly, how often, under which uncertainty, judged how.

    [campaign]      name, cases, seed, duration_s, mode ("recovery" | "lissajous" | "hover"),
                    config (vehicle config: bundled name or path), presets, controllers,
                    control_hz, physics_hz, shard_cases, metrics_from_s, worst_cases,
                    output ("actuator": the cascade's torques fly the plant | "attitude":
                    q_m and F go to the vehicle's PX4 attitude and rate loops at the
                    config's [flight_stack] telemetry rate, docs/design.md §14)
    [recovery]      reference ("level_at_heading" | "identity"), start_altitude_m
    [success]       tilt_deg + within_s (recovery: tilt below tilt_deg by within_s),
                    max_error_m (tracking: peak position error after metrics_from_s);
                    always: every command valid and never below the ground (z > 0 NED)
    [initial]       attitude ("uniform": uniform on SO(3) | "level"), body_rate_max_rad_s
                    (uniform in the ball)
    [uncertainty]   mass_rel, inertia_rel (uniform +-, inertia per axis), com_offset_max_m
                    (uniform in the ball), motor_time_constant_s, thrust_scale ([lo, hi]
                    uniform; a single number: fixed)
    [wind]          mean_max_m_s (horizontal, direction and speed uniform), gust_std_m_s,
                    gust_time_constant_s, drag_linear_n_s_m, drag_quadratic_n_s2_m2
    [disturbance]   force_max_n, torque_max_nm (constant, uniform in the ball),
                    step_torque_max_nm + step_time_s (a torque step)
    [sensors]       position_noise_m, velocity_noise_m_s, gyro_noise_rad_s,
                    attitude_noise_rad (white, per axis standard deviations),
                    estimator ("none" | "gps_ekf": the estimate's slowly wandering bias plus
                    white noise on position, velocity and attitude, sim_vehicle/estimator.py),
                    delay_s (the controller's measurement this old, in whole control periods)

Every table but [campaign] is optional; an unknown key is a ConfigError naming it. Case k of
a campaign is drawn from SeedSequence(seed, spawn_key=(k,)) alone (campaign/cases.py), so a
case is the same whatever shard, worker or backend flies it (docs/design.md §14).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

from ude_offboard.config import read_toml
from ude_offboard.control.params import (
    Controller,
    check_nonnegative,
    check_positive,
    check_str,
    check_vec3,
)
from ude_offboard.control.vec import ZERO3, Vec3
from ude_offboard.errors import ConfigError

MODES = ("recovery", "lissajous", "hover")
REFERENCES = ("level_at_heading", "identity")
ATTITUDES = ("uniform", "level")
OUTPUTS = ("actuator", "attitude")
ESTIMATORS = ("none", "gps_ekf")  # sim_vehicle.estimator.MODELS' names (the layers keep
# sim_vehicle out of this module; campaign/batch.py looks the name up there)


def _range(key: str, value: object, positive: bool = False) -> tuple[float, float]:
    """[lo, hi] (a single number: both)."""
    check = check_positive if positive else check_nonnegative
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        v = check(key, value)
        return (v, v)
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ConfigError(key, "a number or [lo, hi]", value)
    lo, hi = check(f"{key}[0]", value[0]), check(f"{key}[1]", value[1])
    if lo > hi:
        raise ConfigError(f"{key}[1]", f">= {lo}", hi)
    return (lo, hi)


@dataclass(frozen=True)
class Recovery:
    reference: str = "level_at_heading"
    start_altitude_m: float = 20.0


@dataclass(frozen=True)
class Success:
    tilt_deg: float = 10.0
    within_s: float = 3.0
    max_error_m: float = 0.5


@dataclass(frozen=True)
class Initial:
    attitude: str = "level"
    body_rate_max_rad_s: float = 0.0


@dataclass(frozen=True)
class Uncertainty:
    mass_rel: float = 0.0
    inertia_rel: float = 0.0
    com_offset_max_m: float = 0.0
    motor_time_constant_s: tuple[float, float] | None = None  # None: the vehicle's own
    thrust_scale: tuple[float, float] = (1.0, 1.0)


@dataclass(frozen=True)
class WindSpec:
    mean_max_m_s: float = 0.0
    gust_std_m_s: Vec3 = ZERO3
    gust_time_constant_s: float = 1.0
    drag_linear_n_s_m: float = 0.0
    drag_quadratic_n_s2_m2: float = 0.0


@dataclass(frozen=True)
class Disturbance:
    force_max_n: float = 0.0
    torque_max_nm: float = 0.0
    step_torque_max_nm: float = 0.0
    step_time_s: float = float("inf")


@dataclass(frozen=True)
class SensorNoise:
    position_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    gyro_noise_rad_s: float = 0.0
    attitude_noise_rad: float = 0.0
    estimator: str = "none"
    delay_s: float = 0.0

    @property
    def any(self) -> bool:
        """Any white noise at all."""
        return (self.position_noise_m > 0.0 or self.velocity_noise_m_s > 0.0
                or self.gyro_noise_rad_s > 0.0 or self.attitude_noise_rad > 0.0)


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    cases: int
    seed: int
    duration_s: float
    mode: str
    config: str = "mambo"
    presets: tuple[str, ...] = ("default",)
    controllers: tuple[str, ...] = ("ude",)
    control_hz: float = 200.0
    physics_hz: float = 1000.0
    shard_cases: int = 1000  # a shard's size is fixed: the same arrays whatever the workers
    metrics_from_s: float = 0.0
    worst_cases: int = 5
    output: str = "actuator"
    recovery: Recovery = field(default_factory=Recovery)
    success: Success = field(default_factory=Success)
    initial: Initial = field(default_factory=Initial)
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    wind: WindSpec = field(default_factory=WindSpec)
    disturbance: Disturbance = field(default_factory=Disturbance)
    sensors: SensorNoise = field(default_factory=SensorNoise)

    @property
    def steps(self) -> int:
        return round(self.duration_s * self.control_hz)

    def as_dict(self) -> dict[str, Any]:
        """The spec as JSON-able values (an infinite time, "never", as None)."""
        def safe(x: Any) -> Any:
            if isinstance(x, dict):
                return {k: safe(v) for k, v in x.items()}
            if isinstance(x, (list, tuple)):
                return [safe(v) for v in x]
            return None if isinstance(x, float) and not math.isfinite(x) else x
        return safe(dataclasses.asdict(self))


def _table(doc: dict, key: str, cls: type, convert: dict[str, Any]) -> Any:
    t = doc.get(key, {})
    if not isinstance(t, dict):
        raise ConfigError(key, "a table", t)
    names = {f.name for f in dataclasses.fields(cls)}
    out = {}
    for k, v in t.items():
        if k not in names:
            raise ConfigError(f"{key}.{k}", "one of " + ", ".join(sorted(names)), "unknown key")
        out[k] = convert[k](f"{key}.{k}", v)
    return cls(**out)


def _int(key: str, value: object, lo: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ConfigError(key, f"an integer >= {lo}", value)
    return value


def _names(key: str, value: object, choices: tuple[str, ...] | None = None
           ) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise ConfigError(key, "a non-empty list of names", value)
    if choices is not None:
        for i, v in enumerate(value):
            check_str(f"{key}[{i}]", v, choices)
    return tuple(value)


def _nonneg(key: str, v: object) -> float:
    return check_nonnegative(key, v)


def _pos(key: str, v: object) -> float:
    return check_positive(key, v)


def spec_from_dict(doc: dict) -> CampaignSpec:
    """Build and check a CampaignSpec from a parsed campaign file (pure)."""
    if not isinstance(doc, dict):
        raise ConfigError("(top level)", "a table", doc)
    known = {"campaign", "recovery", "success", "initial", "uncertainty", "wind",
             "disturbance", "sensors"}
    for k in doc:
        if k not in known:
            raise ConfigError(k, "one of " + ", ".join(sorted(known)), "unknown key")
    c = doc.get("campaign")
    if not isinstance(c, dict):
        raise ConfigError("campaign", "a table", c)
    conv: dict[str, Any] = {
        "name": lambda k, v: v if isinstance(v, str) and v else _bad(k, "a name", v),
        "cases": _int, "seed": lambda k, v: _int(k, v, 0), "duration_s": _pos,
        "mode": lambda k, v: check_str(k, v, MODES),
        "config": lambda k, v: v if isinstance(v, str) and v else _bad(k, "a config", v),
        "presets": _names,
        "controllers": lambda k, v: _names(k, v, tuple(str(c) for c in Controller)),
        "control_hz": _pos, "physics_hz": _pos, "shard_cases": _int,
        "metrics_from_s": _nonneg, "worst_cases": lambda k, v: _int(k, v, 0),
        "output": lambda k, v: check_str(k, v, OUTPUTS),
    }
    top = _table(doc, "campaign", _Top, conv)
    for k in ("name", "cases", "seed", "duration_s", "mode"):
        if getattr(top, k) is None:
            raise ConfigError(f"campaign.{k}", "a value", "missing")
    spec = CampaignSpec(
        **{k: v for k, v in dataclasses.asdict(top).items() if v is not None},
        recovery=_table(doc, "recovery", Recovery, {
            "reference": lambda k, v: check_str(k, v, REFERENCES),
            "start_altitude_m": _nonneg}),
        success=_table(doc, "success", Success, {
            "tilt_deg": _pos, "within_s": _pos, "max_error_m": _pos}),
        initial=_table(doc, "initial", Initial, {
            "attitude": lambda k, v: check_str(k, v, ATTITUDES),
            "body_rate_max_rad_s": _nonneg}),
        uncertainty=_table(doc, "uncertainty", Uncertainty, {
            "mass_rel": _rel, "inertia_rel": _rel, "com_offset_max_m": _nonneg,
            "motor_time_constant_s": _range,
            "thrust_scale": lambda k, v: _range(k, v, positive=True)}),
        wind=_table(doc, "wind", WindSpec, {
            "mean_max_m_s": _nonneg,
            "gust_std_m_s": lambda k, v: check_vec3(k, v, positive=False),
            "gust_time_constant_s": _pos, "drag_linear_n_s_m": _nonneg,
            "drag_quadratic_n_s2_m2": _nonneg}),
        disturbance=_table(doc, "disturbance", Disturbance, {
            "force_max_n": _nonneg, "torque_max_nm": _nonneg, "step_torque_max_nm": _nonneg,
            "step_time_s": _nonneg}),
        sensors=_table(doc, "sensors", SensorNoise, {
            "position_noise_m": _nonneg, "velocity_noise_m_s": _nonneg,
            "gyro_noise_rad_s": _nonneg, "attitude_noise_rad": _nonneg,
            "estimator": lambda k, v: check_str(k, v, ESTIMATORS), "delay_s": _nonneg}),
    )
    if spec.metrics_from_s >= spec.duration_s:
        raise ConfigError("campaign.metrics_from_s", f"< duration_s = {spec.duration_s}",
                          spec.metrics_from_s)
    return spec


@dataclass(frozen=True)
class _Top:
    """[campaign] as written (None: not given)."""

    name: str | None = None
    cases: int | None = None
    seed: int | None = None
    duration_s: float | None = None
    mode: str | None = None
    config: str | None = None
    presets: tuple[str, ...] | None = None
    controllers: tuple[str, ...] | None = None
    control_hz: float | None = None
    physics_hz: float | None = None
    shard_cases: int | None = None
    metrics_from_s: float | None = None
    worst_cases: int | None = None
    output: str | None = None


def _rel(key: str, v: object) -> float:
    x = check_nonnegative(key, v)
    if x >= 1.0:
        raise ConfigError(key, "a fraction < 1", v)
    return x


def _bad(key: str, expected: str, found: object) -> Any:
    raise ConfigError(key, expected, found)


def campaign_path(name_or_path: str) -> Path:
    """A campaign file by path, or by bare name from the bundled configs/campaigns."""
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.exists():
        return p
    bundled = files("ude_offboard") / "configs" / "campaigns" / f"{p.stem}.toml"
    if bundled.is_file():
        return Path(str(bundled))
    raise ConfigError("campaign", "a campaign TOML file or a bundled campaign's name",
                      name_or_path)


def load_campaign(name_or_path: str) -> CampaignSpec:
    return spec_from_dict(read_toml(campaign_path(name_or_path)))
