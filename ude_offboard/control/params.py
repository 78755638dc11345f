"""Every frozen, validated parameter record of the control core, and the one set of validators.

Each record checks itself in __post_init__ and raises ConfigError naming the dotted key, what
was expected and what was found. Gains have no defaults here: the bundled TOML presets are
their one source (`ude_offboard.config.bundled_params` resolves one). Building records from
TOML tables is `params_from_dict`; a table that lacks a key is an error naming that key.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from enum import StrEnum

from ude_offboard.control.vec import Vec3
from ude_offboard.errors import ConfigError


def check_finite(key: str, value: object) -> float:
    """A finite real number (bool is not a number here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(key, "a finite number", value)
    return float(value)


def check_positive(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(key, "a finite number > 0", value)
    if not value > 0.0:
        raise ConfigError(key, "a number > 0", value)
    return float(value)


def check_nonnegative(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(key, "a finite number >= 0", value)
    if value < 0.0:
        raise ConfigError(key, "a number >= 0", value)
    return float(value)


_VEC3_CHECKS = {"positive": check_positive, "nonnegative": check_nonnegative,
                "finite": check_finite}


def check_vec3(key: str, value: object, *, positive: bool = True, kind: str | None = None
               ) -> Vec3:
    """Three numbers (a scalar stands for all three). `kind`: "positive" (the default, or
    `positive=False` for "nonnegative") or "finite"."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value, value, value]
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ConfigError(key, "a list of 3 numbers", value)
    check = _VEC3_CHECKS[kind or ("positive" if positive else "nonnegative")]
    return tuple(check(f"{key}[{i}]", v) for i, v in enumerate(value))  # type: ignore[return-value]


def check_point(key: str, value: object) -> Vec3:
    """A point or vector given as a whole: 3 finite numbers (errors name the whole key)."""
    try:
        v = tuple(float(x) for x in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ConfigError(key, "a list of 3 numbers", value) from None
    if len(v) != 3:
        raise ConfigError(key, "a list of 3 numbers", value)
    if not all(math.isfinite(x) for x in v):
        raise ConfigError(key, "3 finite numbers", value)
    return v  # type: ignore[return-value]


def check_str(key: str, value: object, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(key, "one of " + ", ".join(repr(c) for c in choices), value)
    return value


def check_range(key: str, value: object, lo: float, hi: float) -> float:
    """A finite number in the open interval (lo, hi)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(key, f"a finite number in ({lo:g}, {hi:g})", value)
    if not lo < value < hi:
        raise ConfigError(key, f"a number in ({lo:g}, {hi:g})", value)
    return float(value)


def _check_fields(rec: object, prefix: str, keys: tuple[str, ...],
                  check: Callable[[str, object], object]) -> None:
    for key in keys:
        object.__setattr__(rec, key, check(prefix + key, getattr(rec, key)))


class Controller(StrEnum):
    """Which position and attitude laws the cascade runs."""

    UDE = "ude"  # eqs (5)-(12) and (15)-(31)
    HYBRID = "hybrid"  # the comparison controller of [1] (Section V.C.3)


CONTROLLERS = tuple(c.value for c in Controller)


@dataclass(frozen=True)
class VehicleParams:
    """The `[vehicle]` table: the nominal model (Assumption 1) and the actuator limits."""

    name: str
    mass_kg: float
    inertia_kg_m2: Vec3
    gravity_m_s2: float
    arm_length_m: float
    rotor_thrust_min_n: float
    rotor_thrust_max_n: float
    rotor_torque_per_thrust_m: float
    motor_time_constant_s: float
    thrust_max_n: float
    torque_max_nm: Vec3
    rate_max_rad_s: Vec3  # body rates a command may ask for (the gyro's range): beyond, invalid
    speed_max_m_s: float  # fastest reference a mission may ask for (checked before take-off)
    accel_max_m_s2: float  # largest reference acceleration a mission may ask for

    def __post_init__(self) -> None:
        p = "vehicle."
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(p + "name", "a non-empty string", self.name)
        _check_fields(self, p, ("mass_kg", "gravity_m_s2", "arm_length_m", "rotor_thrust_max_n",
                                "rotor_torque_per_thrust_m", "thrust_max_n", "speed_max_m_s",
                                "accel_max_m_s2"), check_positive)
        _check_fields(self, p, ("rotor_thrust_min_n", "motor_time_constant_s"),
                      check_nonnegative)
        _check_fields(self, p, ("inertia_kg_m2", "torque_max_nm", "rate_max_rad_s"), check_vec3)
        if self.rotor_thrust_min_n >= self.rotor_thrust_max_n:
            raise ConfigError(p + "rotor_thrust_min_n", "< rotor_thrust_max_n",
                              self.rotor_thrust_min_n)
        if 4.0 * self.rotor_thrust_max_n <= self.mass_kg * self.gravity_m_s2:
            raise ConfigError(p + "rotor_thrust_max_n",
                              "4 x max rotor thrust > m g (able to hover)",
                              self.rotor_thrust_max_n)

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2


# Position-loop initialization when an axis is switched on (from "off", or at the first step):
#   "zero_estimate": the UDE filter of eq (11) starts empty, d_xi_hat = 0, so the first command
#                    is the feed-forward plus K1 xi_e + K2 v_e (integral state = -v_e);
#   "zero_state":    the literal closed form with integral(w) = 0, so d_xi_hat starts at
#                    -m v_e / T_xi (a kick proportional to the velocity error);
#   "bumpless":      the integral is chosen so the commanded acceleration on that axis equals
#                    the one of the previous step (the feed-forward dv_r while it was "off").
INIT_POLICIES = ("zero_estimate", "zero_state", "bumpless")


@dataclass(frozen=True)
class PositionUdeParams:
    """`position`: eqs (9)-(12) gains per NED axis and the thrust / tilt limits before (13)."""

    k1: Vec3  # 1/s^2, K1 of eq (9)
    k2: Vec3  # 1/s, K2 of eq (9)
    t_xi_s: Vec3  # s, filter time constants T_xi
    tilt_max_deg: float  # limit on the angle between r_F and up, (0, 90)
    thrust_min_n: float  # > 0 keeps r_F away from +b3, the singularity of (13)
    thrust_max_n: float  # <= vehicle.thrust_max_n
    init: str  # one of INIT_POLICIES

    def __post_init__(self) -> None:
        p = "position."
        _check_fields(self, p, ("k1", "k2", "t_xi_s"), check_vec3)
        object.__setattr__(self, "tilt_max_deg",
                           check_range(p + "tilt_max_deg", self.tilt_max_deg, 0.0, 90.0))
        _check_fields(self, p, ("thrust_min_n", "thrust_max_n"), check_positive)
        if self.thrust_min_n >= self.thrust_max_n:
            raise ConfigError(p + "thrust_min_n", f"< thrust_max_n ({self.thrust_max_n:g})",
                              self.thrust_min_n)
        check_str(p + "init", self.init, INIT_POLICIES)


@dataclass(frozen=True)
class ReferenceModelParams:
    """`reference_model`: A_m1 (1/s^2) and A_m2 (1/s) of eq (14), per body axis.

    `a_m1`, `a_m2` shape the attitude reference while the position loop flies; the
    `*_attitude_only` pair is used in attitude-only flight (the recovery stage of Section
    V.C.1), where the reference starts far from q_r and should stay near the vehicle's torque
    authority yet level it fast enough to catch a toss before the ground."""

    a_m1: Vec3
    a_m2: Vec3
    a_m1_attitude_only: Vec3
    a_m2_attitude_only: Vec3

    def __post_init__(self) -> None:
        _check_fields(self, "reference_model.",
                      ("a_m1", "a_m2", "a_m1_attitude_only", "a_m2_attitude_only"), check_vec3)


@dataclass(frozen=True)
class AttitudeUdeParams:
    """`attitude`: C1, C2 of eqs (20), (27) and the filter time constants T_q of G_fq (31)."""

    c1: Vec3
    c2: Vec3
    t_q_s: Vec3

    def __post_init__(self) -> None:
        _check_fields(self, "attitude.", ("c1", "c2", "t_q_s"), check_vec3)


@dataclass(frozen=True)
class HybridParams:
    """`hybrid`: the gains of the comparison controller of [1] (control/hybrid.py)."""

    k1: Vec3  # 1/s: position error -> velocity demand
    k2: Vec3  # N s/m: velocity error -> force
    lambda1: Vec3  # m/s: saturation level of the position term
    lambda2: Vec3  # N: saturation level of the feedback force
    delta: float  # hysteresis half-width on h q_e0, in (0, 1)
    j_u: Vec3  # J^U weights of the jump-set energy
    kp: Vec3  # N m per unit q_ev
    kd: Vec3  # s: rate gain is kp kd, N m s/rad
    energy_gate: bool  # use the printed energy condition in the jump set
    jump_energy_max: float  # the printed "2 kd delta" as a scalar (hybrid.py, item 6)

    def __post_init__(self) -> None:
        p = "hybrid."
        _check_fields(self, p, ("k1", "k2", "lambda1", "lambda2", "j_u", "kp", "kd"), check_vec3)
        object.__setattr__(self, "jump_energy_max",
                           check_positive(p + "jump_energy_max", self.jump_energy_max))
        object.__setattr__(self, "delta", check_range(p + "delta", self.delta, 0.0, 1.0))
        if not isinstance(self.energy_gate, bool):
            raise ConfigError(p + "energy_gate", "true or false", self.energy_gate)


@dataclass(frozen=True)
class TossParams:
    """`toss`: the thresholds of the five-stage recovery (Section V.C.1, toss_recovery.py)."""

    launch_accel_m_s2: float  # stage 1 -> 2: averaged ||a|| below this
    launch_window_s: float  # averaging window for ||a||
    level_angle_deg: float  # stage 2 -> 3: |roll|, |pitch| below this
    level_rate_rad_s: float  # stage 2 -> 3: |omega_1|, |omega_2| below this
    height_m: float  # stages 3-5: xi_r3 = -height_m (NED)
    vz_max_m_s: float  # stage 3 -> 4: |v_3| below this
    vxy_max_m_s: float  # stage 4 -> 5: |v_1|, |v_2| at most this

    def __post_init__(self) -> None:
        _check_fields(self, "toss.", ("launch_accel_m_s2", "launch_window_s", "level_rate_rad_s",
                                      "height_m", "vz_max_m_s", "vxy_max_m_s"), check_positive)
        object.__setattr__(self, "level_angle_deg",
                           check_range("toss.level_angle_deg", self.level_angle_deg, 0.0, 90.0))


@dataclass(frozen=True)
class GeofenceParams:
    """`[geofence]`: a box about the mission origin (NED), and the altitudes it spans.

    Leaving it in flight stops the flight and lands; a mission whose reference leaves it is
    refused before take-off (control/envelope.py)."""

    half_size_ne_m: tuple[float, float]  # |north|, |east| at most this from the origin
    altitude_max_m: float  # -z at most this
    altitude_min_m: float  # -z at least this (0: the ground at the origin; below: < 0)

    def __post_init__(self) -> None:
        p = "geofence."
        v = self.half_size_ne_m
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ConfigError(p + "half_size_ne_m", "2 numbers [north, east]", v)
        object.__setattr__(self, "half_size_ne_m", (check_positive(p + "half_size_ne_m[0]", v[0]),
                                                    check_positive(p + "half_size_ne_m[1]", v[1])))
        _check_fields(self, p, ("altitude_max_m", "altitude_min_m"), check_finite)
        if not self.altitude_min_m < self.altitude_max_m:
            raise ConfigError(p + "altitude_min_m", f"< altitude_max_m ({self.altitude_max_m:g})",
                              self.altitude_min_m)

    def breach(self, pos_ned_m: Vec3) -> str | None:
        """Why a position is outside the fence, or None when it is inside."""
        n, e, d = pos_ned_m
        hn, he = self.half_size_ne_m
        if not (abs(n) <= hn and abs(e) <= he):
            return (f"({n:.2f}, {e:.2f}) m north/east is outside the {2 * hn:g} x {2 * he:g} m "
                    "geofence box")
        if not -d <= self.altitude_max_m:
            return f"altitude {-d:.2f} m is above the geofence's {self.altitude_max_m:g} m"
        if not -d >= self.altitude_min_m:
            return f"altitude {-d:.2f} m is below the geofence's {self.altitude_min_m:g} m"
        return None


@dataclass(frozen=True)
class FlightStackParams:
    """`[flight_stack]`: what the companion's outer loop sees of the flight stack and its
    estimator (control/analysis.py models `--output attitude` with it, control/tuning.py
    designs against it). Optional: None when the config has no such table.

    The attitude response is the flight stack's closed attitude loop from a
    SET_ATTITUDE_TARGET sent to the ATTITUDE_QUATERNION received, fitted per body axis as
    wn^2 / (s^2 + 2 zeta wn s + wn^2) times a pure delay (the link's loopback both ways is
    inside the delay)."""

    attitude_wn_rad_s: Vec3  # [roll, pitch, yaw] natural frequency of the closed loop
    attitude_zeta: Vec3  # [roll, pitch, yaw] damping ratio
    attitude_delay_s: Vec3  # [roll, pitch, yaw] pure delay, send -> attitude received
    telemetry_rate_hz: float  # telemetry ticks (so control steps) as they really arrive
    # The link's round trip (a sample's age at receipt plus the command's way back): inside
    # attitude_delay_s already; on its own it delays the thrust path.
    telemetry_latency_s: float
    position_noise_m: Vec3  # [north, east, down] 1-sigma of the position estimate's error
    velocity_noise_m_s: Vec3  # [north, east, down] 1-sigma of the velocity estimate's error
    velocity_drag_1_s: float  # linear drag per unit mass, v' = ... - drag v (airframe)

    def __post_init__(self) -> None:
        p = "flight_stack."
        _check_fields(self, p, ("attitude_wn_rad_s", "attitude_zeta"), check_vec3)
        _check_fields(self, p, ("attitude_delay_s", "position_noise_m", "velocity_noise_m_s"),
                      lambda k, v: check_vec3(k, v, positive=False))
        object.__setattr__(self, "telemetry_rate_hz",
                           check_positive(p + "telemetry_rate_hz", self.telemetry_rate_hz))
        _check_fields(self, p, ("telemetry_latency_s", "velocity_drag_1_s"), check_nonnegative)


@dataclass(frozen=True)
class ControllerParams:
    """Everything the cascade needs: one resolved preset plus the vehicle.

    `hybrid` and `toss` are None when the preset has no such table: then the hybrid
    controller, or the toss mission, is refused for that preset."""

    vehicle: VehicleParams
    controller: str
    position: PositionUdeParams
    reference_model: ReferenceModelParams
    attitude: AttitudeUdeParams
    hybrid: HybridParams | None
    preset: str
    toss: TossParams | None
    geofence: GeofenceParams | None = None  # the config's [geofence]; None: no fence
    # the config's [flight_stack]; None: not described (analyze --output attitude refuses)
    flight_stack: FlightStackParams | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "controller",
                           Controller(check_str("controller", self.controller, CONTROLLERS)))
        if not isinstance(self.preset, str) or not self.preset:
            raise ConfigError("preset", "a non-empty string", self.preset)
        if self.geofence is not None and not isinstance(self.geofence, GeofenceParams):
            raise ConfigError("geofence", "a GeofenceParams", type(self.geofence).__name__)
        if self.flight_stack is not None and not isinstance(self.flight_stack,
                                                            FlightStackParams):
            raise ConfigError("flight_stack", "a FlightStackParams",
                              type(self.flight_stack).__name__)
        for key, cls in _RECORDS.items():
            rec = getattr(self, key)
            if rec is None and key in _OPTIONAL:
                continue
            if not isinstance(rec, cls):
                raise ConfigError(key, f"a {cls.__name__}", type(rec).__name__)
        if self.controller == Controller.HYBRID and self.hybrid is None:
            raise ConfigError("hybrid", "a [hybrid] table for controller 'hybrid'", "none")
        v, pos = self.vehicle, self.position
        if pos.thrust_max_n > v.thrust_max_n:
            raise ConfigError("position.thrust_max_n",
                              f"<= vehicle.thrust_max_n ({v.thrust_max_n:g})", pos.thrust_max_n)
        if pos.thrust_max_n <= v.hover_thrust_n:
            raise ConfigError("position.thrust_max_n", f"> m g ({v.hover_thrust_n:g} N)",
                              pos.thrust_max_n)
        if pos.thrust_min_n >= v.hover_thrust_n:
            raise ConfigError("position.thrust_min_n", f"< m g ({v.hover_thrust_n:g} N)",
                              pos.thrust_min_n)


# The records of ControllerParams and the TOML table each comes from; the sub-tables of a
# preset are all but `vehicle`.
_RECORDS: dict[str, type] = {
    "vehicle": VehicleParams,
    "position": PositionUdeParams,
    "reference_model": ReferenceModelParams,
    "attitude": AttitudeUdeParams,
    "hybrid": HybridParams,
    "toss": TossParams,
}
_SECTIONS = tuple(k for k in _RECORDS if k != "vehicle")
_OPTIONAL = ("hybrid", "toss")


def record_from_table(cls: type, key: str, table: object) -> object:
    """`cls(**table)`; unknown and missing keys and non-tables are ConfigErrors naming them."""
    if not isinstance(table, dict):
        raise ConfigError(key, "a table", table)
    names = [f.name for f in fields(cls) if f.init]
    for k in table:
        if k not in names:
            raise ConfigError(f"{key}.{k}", "one of " + ", ".join(sorted(names)), "unknown key")
    for k in names:
        if k not in table:
            raise ConfigError(f"{key}.{k}", "a value (every key of the table is required)",
                              "missing")
    return cls(**table)


def params_from_dict(doc: dict, preset: str = "default",
                     controller: str | None = None) -> ControllerParams:
    """Build ControllerParams from a parsed config (pure; `load_params` reads the file).

    `doc` is either a config file ({"vehicle": ..., "presets": {name: {...}}}; `preset`
    selects one) or the resolved form `params_to_dict` returns. `controller` overrides the
    preset's choice. Every key is checked; unknown or missing keys are errors naming the
    dotted key.
    """
    if not isinstance(doc, dict):
        raise ConfigError("(top level)", "a table", doc)
    if "presets" in doc:
        unknown = set(doc) - {"vehicle", "presets", "geofence", "flight_stack"}
        if unknown:
            k = sorted(unknown)[0]
            raise ConfigError(k, "one of flight_stack, geofence, presets, vehicle",
                              "unknown key")
        presets = doc["presets"]
        if not isinstance(presets, dict) or not presets:
            raise ConfigError("presets", "a table of presets", presets)
        if preset not in presets:
            raise ConfigError("presets", "a preset named one of " + ", ".join(sorted(presets)),
                              preset)
        body = presets[preset]
        prefix = f"presets.{preset}."
        if not isinstance(body, dict):
            raise ConfigError(prefix[:-1], "a table", body)
        name = preset
    else:
        body = {k: v for k, v in doc.items()
                if k not in ("vehicle", "preset", "geofence", "flight_stack")}
        prefix = ""
        name = doc.get("preset", preset)
    if "vehicle" not in doc:
        raise ConfigError("vehicle", "a [vehicle] table", "missing")
    allowed = (*_SECTIONS, "controller")
    for k in body:
        if k not in allowed:
            raise ConfigError(prefix + k, "one of " + ", ".join(sorted(allowed)), "unknown key")
    kwargs: dict[str, object] = {"preset": name}
    try:
        kwargs["vehicle"] = record_from_table(VehicleParams, "vehicle", doc["vehicle"])
        if "geofence" in doc:
            kwargs["geofence"] = record_from_table(GeofenceParams, "geofence", doc["geofence"])
        if "flight_stack" in doc:
            kwargs["flight_stack"] = record_from_table(FlightStackParams, "flight_stack",
                                                       doc["flight_stack"])
        for key in _SECTIONS:
            if key in body:
                kwargs[key] = record_from_table(_RECORDS[key], key, body[key])
            elif key in _OPTIONAL:
                kwargs[key] = None
            else:
                raise ConfigError(key, f"a [{prefix}{key}] table", "missing")
        if controller is None and "controller" not in body:
            raise ConfigError("controller", "ude or hybrid", "missing")
        kwargs["controller"] = controller if controller is not None else body["controller"]
        return ControllerParams(**kwargs)  # type: ignore[arg-type]
    except ConfigError as e:
        if prefix and not e.key.startswith(("vehicle", "geofence", "flight_stack")):
            raise ConfigError(prefix + e.key, e.expected, e.found) from None
        raise


def _jsonable(value: object) -> object:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    return value


def params_to_dict(p: ControllerParams) -> dict:
    """The resolved parameters as plain JSON types; `params_from_dict` reads it back."""
    out: dict[str, object] = {"preset": p.preset, "controller": str(p.controller)}
    for key in (*_RECORDS, "geofence", "flight_stack"):
        rec = getattr(p, key)
        if rec is not None:
            out[key] = {f.name: _jsonable(getattr(rec, f.name)) for f in fields(rec) if f.init}
    return out
