"""Value types crossing the control core's boundary: what it measures, what it is asked
to track, and what it commands. Units and frames are in the field names (docs/design.md §1).

Vectors are accepted as any length-3/4 sequence of floats and stored as float tuples; a
batch of vehicles stores a tuple of arrays (docs/design.md §14).
Construction never raises on non-finite values: the controllers flag them instead.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from ude_offboard.control.elementwise import ndarray
from ude_offboard.control.quaternion import IDENTITY, Quat, quat
from ude_offboard.control.vec import ZERO3, Vec3, is_finite, vec3

# Per-axis use of the outer loop (toss recovery enables the axes stage by stage):
#   "pos": position and velocity feedback;  "vel": velocity feedback only (position error
#   ignored);  "off": no feedback on that axis (its commanded acceleration is the reference
#   feed-forward only, so level flight horizontally and F = m g vertically).
AXIS_MODES = ("pos", "vel", "off")

_INF = math.inf


@dataclass(frozen=True, slots=True)
class Measurement:
    pos_ned_m: Vec3 = ZERO3
    vel_ned_m_s: Vec3 = ZERO3
    q_wxyz: Quat = IDENTITY
    omega_frd_rad_s: Vec3 = ZERO3
    accel_frd_m_s2: Vec3 = (0.0, 0.0, -9.81)  # specific force, as an IMU reads it

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", vec3(self.pos_ned_m))
        object.__setattr__(self, "vel_ned_m_s", vec3(self.vel_ned_m_s))
        object.__setattr__(self, "q_wxyz", quat(self.q_wxyz))
        object.__setattr__(self, "omega_frd_rad_s", vec3(self.omega_frd_rad_s))
        object.__setattr__(self, "accel_frd_m_s2", vec3(self.accel_frd_m_s2))

    def is_finite(self) -> bool:
        """Every value finite (a mask for a batch); one sum, as vec.is_finite."""
        a0, a1, a2 = self.pos_ned_m
        b0, b1, b2 = self.vel_ned_m_s
        c0, c1, c2, c3 = self.q_wxyz
        d0, d1, d2 = self.omega_frd_rad_s
        e0, e1, e2 = self.accel_frd_m_s2
        s = a0 + a1 + a2 + b0 + b1 + b2 + c0 + c1 + c2 + c3 + d0 + d1 + d2 + e0 + e1 + e2
        return -_INF < s < _INF if s.__class__ is float else is_finite((s,))


@dataclass(frozen=True, slots=True)
class Reference:
    """What to track. With `attitude_wxyz` set the position loop and thrust vectoring are
    bypassed (attitude-only mode) and `thrust_n` is the collective thrust."""

    pos_ned_m: Vec3 = ZERO3
    vel_ned_m_s: Vec3 = ZERO3
    acc_ned_m_s2: Vec3 = ZERO3
    yaw_rad: float = 0.0
    axis_modes: tuple[str, str, str] = ("pos", "pos", "pos")
    attitude_wxyz: Quat | None = None
    thrust_n: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", vec3(self.pos_ned_m))
        object.__setattr__(self, "vel_ned_m_s", vec3(self.vel_ned_m_s))
        object.__setattr__(self, "acc_ned_m_s2", vec3(self.acc_ned_m_s2))
        if self.yaw_rad.__class__ is not ndarray:  # an array: one heading per vehicle
            object.__setattr__(self, "yaw_rad", float(self.yaw_rad))
        modes = tuple(self.axis_modes)
        if len(modes) != 3 or any(m not in AXIS_MODES for m in modes):
            raise ValueError(f"axis_modes: expected 3 of {AXIS_MODES}, found {modes!r}")
        object.__setattr__(self, "axis_modes", modes)
        if self.attitude_wxyz is not None:
            object.__setattr__(self, "attitude_wxyz", quat(self.attitude_wxyz))
        if self.thrust_n is not None and self.thrust_n.__class__ is not ndarray:
            object.__setattr__(self, "thrust_n", float(self.thrust_n))

    def is_finite(self) -> bool:
        """Every value finite (a mask for a batch); one sum, as vec.is_finite."""
        a0, a1, a2 = self.pos_ned_m
        b0, b1, b2 = self.vel_ned_m_s
        c0, c1, c2 = self.acc_ned_m_s2
        s = a0 + a1 + a2 + b0 + b1 + b2 + c0 + c1 + c2 + self.yaw_rad
        if self.attitude_wxyz is not None:
            s = s + sum(self.attitude_wxyz)
        if self.thrust_n is not None:
            s = s + self.thrust_n
        return -_INF < s < _INF if s.__class__ is float else is_finite((s,))


@dataclass(frozen=True, slots=True)
class Command:
    """One control step's output.

    q_m_wxyz / omega_m_frd_rad_s are the reference model's q_m / omega_m: what an
    attitude loop should track (the `attitude` output path sends them). torque_frd_nm is the
    attitude law's torque (the `actuator` path sends it). `valid` is False when an input
    was non-finite or the step was rejected; the runner then owns the failsafe.
    """

    thrust_n: float = 0.0
    torque_frd_nm: Vec3 = ZERO3
    q_m_wxyz: Quat = IDENTITY
    omega_m_frd_rad_s: Vec3 = ZERO3
    valid: bool = False
    saturated: tuple[str, ...] = field(default=())  # names of limits active this step


_SET_THRUST, _SET_TORQUE, _SET_Q_M, _SET_OMEGA_M, _SET_VALID, _SET_SATURATED = (
    Command.__dict__[f].__set__ for f in (  # type: ignore[attr-defined]
        "thrust_n", "torque_frd_nm", "q_m_wxyz", "omega_m_frd_rad_s", "valid", "saturated"))
_new = object.__new__


def command(thrust_n: float, torque_frd_nm: Vec3, q_m_wxyz: Quat, omega_m_frd_rad_s: Vec3,
            valid: bool, saturated: tuple[str, ...]) -> Command:
    """`Command(...)` in half the time (the frozen dataclass's __init__ goes through
    object.__setattr__ per field: 2 us of the 200 Hz step; this sets the slots directly).
    The same object: equal, hashable, frozen."""
    c = _new(Command)
    _SET_THRUST(c, thrust_n)
    _SET_TORQUE(c, torque_frd_nm)
    _SET_Q_M(c, q_m_wxyz)
    _SET_OMEGA_M(c, omega_m_frd_rad_s)
    _SET_VALID(c, valid)
    _SET_SATURATED(c, saturated)
    return c


@runtime_checkable
class Mission(Protocol):
    """What the loop asks of a mission once per control step (missions.py, sequence.py,
    toss_recovery.py). While `motors_enabled` is False the loop commands zero thrust and keeps
    the cascade reset (the toss before its launch)."""

    @property
    def stage(self) -> int: ...

    @property
    def stage_name(self) -> str: ...

    @property
    def done(self) -> bool: ...

    @property
    def motors_enabled(self) -> bool: ...

    def reference(self, t_s: float, meas: Measurement) -> Reference: ...

    def reset(self) -> None: ...


class StagedMission:
    """The state every mission that moves through named stages shares: the current stage
    (an index into `STAGE_NAMES`) and whether it is done."""

    STAGE_NAMES: Mapping[int, str] | Sequence[str] = ("",)
    motors_enabled = True
    _stage = 0
    _done = False

    @property
    def stage(self) -> int:
        return self._stage

    @property
    def stage_name(self) -> str:
        return self.STAGE_NAMES[self._stage]

    @property
    def done(self) -> bool:
        return self._done

    def reset(self) -> None:
        self._stage = 0
        self._done = False
