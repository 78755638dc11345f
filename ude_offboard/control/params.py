"""Frozen, validated parameter records for the control core (and the vehicle they model).

Each record checks itself in __post_init__ and raises ConfigError naming the key, what was
expected and what was found. Building them from TOML tables is `params_from_dict`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING

from ude_offboard.control.vec import Vec3
from ude_offboard.errors import ConfigError

if TYPE_CHECKING:
    from ude_offboard.control.hybrid import HybridParams
    from ude_offboard.control.toss_recovery import TossParams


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


def check_vec3(key: str, value: object, *, positive: bool = True) -> Vec3:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value, value, value]
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ConfigError(key, "a list of 3 numbers", value)
    check = check_positive if positive else check_nonnegative
    return tuple(check(f"{key}[{i}]", v) for i, v in enumerate(value))  # type: ignore[return-value]


@dataclass(frozen=True)
class VehicleParams:
    """The `[vehicle]` table: the nominal model (Assumption 1) and the actuator limits."""

    name: str = "parrot-mambo"
    mass_kg: float = 0.063
    inertia_kg_m2: Vec3 = (5.82857e-5, 7.16914e-5, 1.0e-4)
    gravity_m_s2: float = 9.81
    arm_length_m: float = 0.0624
    rotor_thrust_min_n: float = 0.0
    rotor_thrust_max_n: float = 0.30
    rotor_torque_per_thrust_m: float = 0.005
    motor_time_constant_s: float = 0.01
    thrust_max_n: float = 1.2
    torque_max_nm: Vec3 = (0.026474, 0.026474, 0.003)

    def __post_init__(self) -> None:
        p = "vehicle."
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(p + "name", "a non-empty string", self.name)
        for key in ("mass_kg", "gravity_m_s2", "arm_length_m", "rotor_thrust_max_n",
                    "rotor_torque_per_thrust_m", "thrust_max_n"):
            object.__setattr__(self, key, check_positive(p + key, getattr(self, key)))
        for key in ("rotor_thrust_min_n", "motor_time_constant_s"):
            object.__setattr__(self, key, check_nonnegative(p + key, getattr(self, key)))
        for key in ("inertia_kg_m2", "torque_max_nm"):
            object.__setattr__(self, key, check_vec3(p + key, getattr(self, key)))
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

    k1: Vec3 = (1.0, 1.0, 1.0)  # 1/s^2, K1 of eq (9)
    k2: Vec3 = (2.0, 2.0, 2.0)  # 1/s, K2 of eq (9)
    t_xi_s: Vec3 = (1.0 / 15.0, 1.0 / 15.0, 1.0 / 20.0)  # s, filter time constants T_xi
    tilt_max_deg: float = 60.0  # limit on the angle between r_F and up, (0, 90)
    thrust_min_n: float = 0.05  # > 0 keeps r_F away from +b3, the singularity of (13)
    thrust_max_n: float = 1.2  # <= vehicle.thrust_max_n
    init: str = "zero_estimate"  # one of INIT_POLICIES

    def __post_init__(self) -> None:
        p = "position."
        for key in ("k1", "k2", "t_xi_s"):
            object.__setattr__(self, key, check_vec3(p + key, getattr(self, key)))
        object.__setattr__(self, "tilt_max_deg",
                           check_range(p + "tilt_max_deg", self.tilt_max_deg, 0.0, 90.0))
        for key in ("thrust_min_n", "thrust_max_n"):
            object.__setattr__(self, key, check_positive(p + key, getattr(self, key)))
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
    authority (~370 rad/s^2 roll/pitch for the Mambo) yet level it fast enough to catch a
    toss before the ground."""

    a_m1: Vec3 = (2025.0, 2025.0, 25.0)
    a_m2: Vec3 = (90.0, 90.0, 10.0)
    a_m1_attitude_only: Vec3 = (625.0, 625.0, 25.0)
    a_m2_attitude_only: Vec3 = (50.0, 50.0, 10.0)

    def __post_init__(self) -> None:
        for key in ("a_m1", "a_m2", "a_m1_attitude_only", "a_m2_attitude_only"):
            object.__setattr__(self, key, check_vec3("reference_model." + key, getattr(self, key)))


@dataclass(frozen=True)
class AttitudeUdeParams:
    """`attitude`: C1, C2 of eqs (20), (27) and the filter time constants T_q of G_fq (31)."""

    c1: Vec3 = (1.0, 1.0, 1.0)
    c2: Vec3 = (2.0, 2.0, 2.0)
    t_q_s: Vec3 = (1.0 / 60.0, 1.0 / 50.0, 1.0 / 20.0)

    def __post_init__(self) -> None:
        for key in ("c1", "c2", "t_q_s"):
            object.__setattr__(self, key, check_vec3("attitude." + key, getattr(self, key)))


CONTROLLERS = ("ude", "hybrid")


def _hybrid_params_cls() -> type:
    # Imported lazily: hybrid.py builds on this module.
    from ude_offboard.control.hybrid import HybridParams

    return HybridParams


def _default_hybrid() -> object:
    return _hybrid_params_cls()()


def _toss_params_cls() -> type:
    from ude_offboard.control.toss_recovery import TossParams

    return TossParams


def _default_toss() -> object:
    return _toss_params_cls()()


@dataclass(frozen=True)
class ControllerParams:
    """Everything the cascade needs: one resolved preset plus the vehicle."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    controller: str = "ude"
    position: PositionUdeParams = field(default_factory=PositionUdeParams)
    reference_model: ReferenceModelParams = field(default_factory=ReferenceModelParams)
    attitude: AttitudeUdeParams = field(default_factory=AttitudeUdeParams)
    hybrid: HybridParams = field(default_factory=_default_hybrid)
    preset: str = "default"
    toss: TossParams = field(default_factory=_default_toss)  # Section V.C.1 thresholds

    def __post_init__(self) -> None:
        check_str("controller", self.controller, CONTROLLERS)
        if not isinstance(self.preset, str) or not self.preset:
            raise ConfigError("preset", "a non-empty string", self.preset)
        for key, cls in (("vehicle", VehicleParams), ("position", PositionUdeParams),
                         ("reference_model", ReferenceModelParams),
                         ("attitude", AttitudeUdeParams), ("hybrid", _hybrid_params_cls()),
                         ("toss", _toss_params_cls())):
            if not isinstance(getattr(self, key), cls):
                raise ConfigError(key, f"a {cls.__name__}", type(getattr(self, key)).__name__)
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


# The sub-tables of a preset and the record each becomes.
_SECTIONS: dict[str, Callable[[], type]] = {
    "position": lambda: PositionUdeParams,
    "reference_model": lambda: ReferenceModelParams,
    "attitude": lambda: AttitudeUdeParams,
    "hybrid": _hybrid_params_cls,
    "toss": _toss_params_cls,
}


def _build(cls: type, key: str, table: object) -> object:
    """`cls(**table)`, with unknown keys and non-tables turned into ConfigError."""
    if not isinstance(table, dict):
        raise ConfigError(key, "a table", table)
    names = {f.name for f in fields(cls) if f.init}
    for k in table:
        if k not in names:
            raise ConfigError(f"{key}.{k}", "one of " + ", ".join(sorted(names)), "unknown key")
    return cls(**table)


def params_from_dict(doc: dict, preset: str = "default",
                     controller: str | None = None) -> ControllerParams:
    """Build ControllerParams from a parsed config (pure; `load_params` reads the file).

    `doc` is either a config file ({"vehicle": ..., "presets": {name: {...}}}; `preset`
    selects one) or the resolved form `params_to_dict` returns. `controller` overrides the
    preset's choice. Every key is checked; unknown keys are errors naming the dotted key.
    """
    if not isinstance(doc, dict):
        raise ConfigError("(top level)", "a table", doc)
    if "presets" in doc:
        unknown = set(doc) - {"vehicle", "presets"}
        if unknown:
            k = sorted(unknown)[0]
            raise ConfigError(k, "one of presets, vehicle", "unknown key")
        presets = doc["presets"]
        if not isinstance(presets, dict):
            raise ConfigError("presets", "a table of presets", presets)
        if preset not in presets:
            raise ConfigError("presets", "a preset named " + repr(preset)
                              + " (have: " + ", ".join(sorted(presets)) + ")", "none")
        body = presets[preset]
        prefix = f"presets.{preset}."
        if not isinstance(body, dict):
            raise ConfigError(prefix[:-1], "a table", body)
        vehicle_table = doc.get("vehicle", {})
        name = preset
    else:
        body = {k: v for k, v in doc.items() if k not in ("vehicle", "preset")}
        prefix = ""
        vehicle_table = doc.get("vehicle", {})
        name = doc.get("preset", preset)
    allowed = set(_SECTIONS) | {"controller"}
    for k in body:
        if k not in allowed:
            raise ConfigError(prefix + k, "one of " + ", ".join(sorted(allowed)), "unknown key")
    kwargs: dict[str, object] = {"preset": name}
    try:
        kwargs["vehicle"] = _build(VehicleParams, "vehicle", vehicle_table)
        for key, cls in _SECTIONS.items():
            if key in body:
                kwargs[key] = _build(cls(), key, body[key])
        kwargs["controller"] = controller if controller is not None else body.get("controller",
                                                                                  "ude")
        return ControllerParams(**kwargs)  # type: ignore[arg-type]
    except ConfigError as e:
        if prefix and not e.key.startswith("vehicle"):
            raise ConfigError(prefix + e.key, e.expected, e.found) from None
        raise
    except TypeError as e:  # a required field missing from a table
        raise ConfigError(prefix.rstrip(".") or "(top level)", "a complete table", str(e)) from None


def _jsonable(value: object) -> object:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    return value


def params_to_dict(p: ControllerParams) -> dict:
    """The resolved parameters as plain JSON types; `params_from_dict` reads it back."""
    out: dict[str, object] = {"preset": p.preset, "controller": p.controller}
    for key in ("vehicle", *_SECTIONS):
        rec = getattr(p, key)
        out[key] = {f.name: _jsonable(getattr(rec, f.name)) for f in fields(rec) if f.init}
    return out
