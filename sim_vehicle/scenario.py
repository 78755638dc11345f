"""Scenarios: the initial conditions, vehicle deviations and disturbances of one simulated
flight (the paper's Section V.C Cases I-III ship in configs/scenarios/).

TOML schema (every key optional; unknown keys are a ConfigError naming the key):

    description = "free text"
    physics_rate_hz = 1000.0          # RK4 rate of eqs (1)-(4)
    seed = 0                          # combined with the Plant's seed for every random draw
    angular_drag_n_m_s = 0.0          # angular damper, torque -k omega (PX4 SIH's SIH_KDW)

    [initial]
    pos_ned_m = [0.0, 0.0, 0.0]       # z <= 0 (z = 0: on the ground, landed)
    vel_ned_m_s = [0.0, 0.0, 0.0]     # given at release
    q_wxyz = [1.0, 0.0, 0.0, 0.0]     # body FRD -> NED; or, not both:
    euler_deg = [0.0, 0.0, 0.0]       # roll, pitch, yaw (ZYX), degrees
    omega_frd_rad_s = [0.0, 0.0, 0.0] # given at release
    release_time_s = 0.0              # held in the hand (pose fixed, accelerometer reads the
                                      # hand's reaction, |a| = g) until then
    release_after = "start"           # "start": release_time_s counts from t = 0;
                                      # "armed_offboard": from the first tick the vehicle is
                                      # armed in OFFBOARD (a hand waits for the motors to arm)
    motors_at_hover = false           # start with every rotor at the hover thrust (airborne
                                      # starts that must not drop while the motors spin up)

    [vehicle]                         # overrides of VehicleParams fields (configs/mambo.toml):
    mass_kg = 0.063                   # the TRUE vehicle, unknown to the controller

    [wind]                            # sim_vehicle.disturbances.WindParams
    mean_ned_m_s = [0.0, 0.0, 0.0]
    gust_std_m_s = [0.0, 0.0, 0.0]    # or one number for all axes
    gust_time_constant_s = 1.0
    drag_linear_n_s_m = 0.008
    drag_quadratic_n_s2_m2 = 0.006
    jet_width_m = 0.0                 # > 0: a fan jet, speed exp(-d^2/(2 w^2)) off its axis
    jet_axis_point_ned_m = [0.0, 0.0, -1.0]

    [payload]                         # sim_vehicle.disturbances.PayloadParams
    mass_kg = 0.0
    offset_frd_m = [0.0, 0.0, 0.0]    # from the geometric centre

    [[injection]]                     # any number; sim_vehicle.disturbances.Injection
    kind = "torque"                   # "torque" (FRD, N m, d_q) or "force" (NED, N, d_xi)
    value = [0.002, 0.002, 0.0]
    start_s = 20.0
    end_s = 1e9                       # optional: never ends
    ramp_s = 0.0                      # 0: a step

    [sensors]                         # sim_vehicle.sensors.SensorParams
    accel_noise_std_m_s2 = 0.0
    gyro_noise_std_rad_s = 0.0
    pos_noise_std_m = 0.0
    vel_noise_std_m_s = 0.0
    accel_bias_m_s2 = [0.0, 0.0, 0.0]
    gyro_bias_rad_s = [0.0, 0.0, 0.0]
    delay_samples = 0                 # 0 or 1
    estimator = "none"                # "gps_ekf": position, velocity, attitude are an
                                      # estimate with EKF-like errors (sim_vehicle/estimator.py)

`Scenario()` is the default: on the ground at the origin, level, no disturbance.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim_vehicle.disturbances import Injection, PayloadParams, WindParams
from sim_vehicle.sensors import SensorParams
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import VehicleParams, check_nonnegative, check_positive
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import ZERO3, Vec3
from ude_offboard.errors import ConfigError

UNIT_Q_TOLERANCE = 1e-3


def _vec(key: str, value: object, n: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(key, f"a list of {n} numbers", value)
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{key}[{i}]", "a finite number", v)
    return tuple(float(v) for v in value)


@dataclass(frozen=True)
class InitialState:
    """The `[initial]` table (euler_deg is converted to q_wxyz by the loader)."""

    pos_ned_m: Vec3 = ZERO3
    vel_ned_m_s: Vec3 = ZERO3
    q_wxyz: Quat = qm.IDENTITY
    omega_frd_rad_s: Vec3 = ZERO3
    release_time_s: float = 0.0
    release_after: str = "start"
    motors_at_hover: bool = False

    def __post_init__(self) -> None:
        p = "initial."
        for key in ("pos_ned_m", "vel_ned_m_s", "omega_frd_rad_s"):
            object.__setattr__(self, key, _vec(p + key, getattr(self, key), 3))
        q = _vec(p + "q_wxyz", self.q_wxyz, 4)
        n = math.sqrt(sum(v * v for v in q))
        if abs(n - 1.0) > UNIT_Q_TOLERANCE:
            raise ConfigError(p + "q_wxyz", f"a unit quaternion (|q| within {UNIT_Q_TOLERANCE})",
                              list(q))
        object.__setattr__(self, "q_wxyz", tuple(v / n for v in q))
        if self.pos_ned_m[2] > 0.0:
            raise ConfigError(p + "pos_ned_m[2]", "<= 0 (the ground is z = 0, NED)",
                              self.pos_ned_m[2])
        object.__setattr__(self, "release_time_s",
                           check_nonnegative(p + "release_time_s", self.release_time_s))
        if not isinstance(self.motors_at_hover, bool):
            raise ConfigError(p + "motors_at_hover", "true or false", self.motors_at_hover)
        if self.release_after not in RELEASE_AFTER:
            raise ConfigError(p + "release_after", " or ".join(map(repr, RELEASE_AFTER)),
                              self.release_after)


RELEASE_AFTER = ("start", "armed_offboard")


@dataclass(frozen=True)
class Scenario:
    description: str = "on the ground at the origin, level, no disturbance"
    physics_rate_hz: float = 1000.0
    seed: int = 0
    angular_drag_n_m_s: float = 0.0
    initial: InitialState = field(default_factory=InitialState)
    vehicle_overrides: dict[str, Any] = field(default_factory=dict)
    wind: WindParams = field(default_factory=WindParams)
    payload: PayloadParams = field(default_factory=PayloadParams)
    injections: tuple[Injection, ...] = ()
    sensors: SensorParams = field(default_factory=SensorParams)
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.description, str):
            raise ConfigError("description", "a string", self.description)
        rate = check_positive("physics_rate_hz", self.physics_rate_hz)
        if rate > 100_000.0:
            raise ConfigError("physics_rate_hz", "<= 100000", rate)
        object.__setattr__(self, "physics_rate_hz", rate)
        object.__setattr__(self, "angular_drag_n_m_s",
                           check_nonnegative("angular_drag_n_m_s", self.angular_drag_n_m_s))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("seed", "an integer >= 0", self.seed)
        object.__setattr__(self, "injections", tuple(self.injections))
        object.__setattr__(self, "vehicle_overrides", dict(self.vehicle_overrides))
        self.vehicle_params(bundled_params().vehicle)  # validate the overrides now

    @property
    def physics_dt_s(self) -> float:
        return 1.0 / self.physics_rate_hz

    def vehicle_params(self, base: VehicleParams) -> VehicleParams:
        """The true vehicle: `base` with this scenario's [vehicle] overrides."""
        names = {f.name for f in dataclasses.fields(VehicleParams)}
        for key in self.vehicle_overrides:
            if key not in names:
                raise ConfigError(f"vehicle.{key}", f"one of {sorted(names)}", key)
        ov = {k: (tuple(v) if isinstance(v, list) else v)
              for k, v in self.vehicle_overrides.items()}
        return dataclasses.replace(base, **ov)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (log metadata); scenario_from_dict(s.as_dict(), s.source) == s."""
        def conv(v: Any) -> Any:
            if isinstance(v, tuple):
                return [conv(x) for x in v]
            return v

        def table(obj: Any) -> dict[str, Any]:
            return {f.name: conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                    if not (f.name == "end_s" and math.isinf(getattr(obj, f.name)))}

        return {
            "description": self.description,
            "physics_rate_hz": self.physics_rate_hz,
            "seed": self.seed,
            "angular_drag_n_m_s": self.angular_drag_n_m_s,
            "initial": table(self.initial),
            "vehicle": {k: conv(v) for k, v in self.vehicle_overrides.items()},
            "wind": table(self.wind),
            "payload": table(self.payload),
            "injection": [table(i) for i in self.injections],
            "sensors": table(self.sensors),
        }


def _check_keys(table: object, name: str, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ConfigError(name, "a table", table)
    for key in table:
        if key not in allowed:
            where = f"{name}.{key}" if name else key
            raise ConfigError(where, f"one of {sorted(allowed)}", key)
    return table


def _fields(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if f.init}


def _build(cls: type, table: dict[str, Any], prefix: str, key_prefix: str | None = None) -> Any:
    try:
        return cls(**table)
    except ConfigError as e:
        if key_prefix is not None and e.key.startswith(prefix):
            raise ConfigError(key_prefix + e.key[len(prefix):], e.expected, e.found) from None
        raise


def scenario_from_dict(doc: dict[str, Any], source: str = "") -> Scenario:
    """Build and check a Scenario from a parsed TOML document (pure)."""
    top = {"description", "physics_rate_hz", "seed", "angular_drag_n_m_s", "initial",
           "vehicle", "wind", "payload", "injection", "sensors"}
    _check_keys(doc, "", top)
    kw: dict[str, Any] = {"source": source}
    for key in ("description", "physics_rate_hz", "seed", "angular_drag_n_m_s"):
        if key in doc:
            kw[key] = doc[key]
    if "initial" in doc:
        t = dict(_check_keys(doc["initial"], "initial", _fields(InitialState) | {"euler_deg"}))
        if "euler_deg" in t:
            if "q_wxyz" in t:
                raise ConfigError("initial.euler_deg", "either euler_deg or q_wxyz, not both",
                                  t["euler_deg"])
            r, p, y = _vec("initial.euler_deg", t.pop("euler_deg"), 3)
            t["q_wxyz"] = qm.from_euler_zyx(math.radians(r), math.radians(p), math.radians(y))
        kw["initial"] = _build(InitialState, t, "initial.")
    if "vehicle" in doc:
        names = _fields(VehicleParams)
        kw["vehicle_overrides"] = dict(_check_keys(doc["vehicle"], "vehicle", names))
    if "wind" in doc:
        kw["wind"] = _build(WindParams, _check_keys(doc["wind"], "wind", _fields(WindParams)),
                            "wind.")
    if "payload" in doc:
        kw["payload"] = _build(PayloadParams, _check_keys(doc["payload"], "payload",
                                                          _fields(PayloadParams)), "payload.")
    if "sensors" in doc:
        kw["sensors"] = _build(SensorParams, _check_keys(doc["sensors"], "sensors",
                                                         _fields(SensorParams)), "sensors.")
    if "injection" in doc:
        items = doc["injection"]
        if not isinstance(items, list):
            raise ConfigError("injection", "an array of tables ([[injection]])", items)
        out = []
        for i, t in enumerate(items):
            name = f"injection[{i}]"
            t = _check_keys(t, name, _fields(Injection))
            if "kind" not in t or "value" not in t:
                raise ConfigError(name, "keys kind and value", sorted(t))
            out.append(_build(Injection, t, "injection.", name + "."))
        kw["injections"] = tuple(out)
    return Scenario(**kw)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file; ConfigError (naming the key) on anything wrong."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(str(p), "a readable scenario file", e.strerror) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(p), "valid TOML", str(e)) from None
    return scenario_from_dict(doc, source=str(p))
