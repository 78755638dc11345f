"""The cascade of the paper's Fig. 2: position law -> thrust vectoring (13) -> reference model
(14) -> attitude law, with the position and attitude laws either the UDE ones (eqs (5)-(12),
(15)-(31)) or the hybrid comparison controller of [1] (Section V.C.3), selected by
`ControllerParams.controller`. Both use the same limits, thrust vectoring and reference model;
the hybrid attitude law tracks (q_m, omega_m, d omega_m) like the UDE one.

Attitude-only mode (Reference.attitude_wxyz set, for the recovery stages of Section V.C.1):
the position law and (13) are bypassed; q_r is the given attitude and F the given thrust
(m g when thrust_n is None), clamped to the thrust limits.

The two laws are chosen once, in __init__: in hybrid mode no UDE law is built (the UDE
attributes are None) and in UDE mode no hybrid one; `update` calls the UDE laws directly and
the hybrid ones through the adapters that give their results the UDE laws' form.

Robustness of `update` (it never raises on data; a wrong type is a programming error and
raises as usual):
- a non-finite measurement or reference, a zero quaternion, or dt_s <= 0 / non-finite gives
  Command(valid=False) holding the last valid command's values; no internal state changes;
- dt_s > MAX_DT_S (a telemetry gap) is clamped to MAX_DT_S for the integrators and the step
  reports "dt_clamped" in Command.saturated;
- finite inputs so large that the command overflows also give valid=False, and reset the
  controller (its integrators would stay non-finite).
Torques are saturated per axis to vehicle.torque_max_nm ("torque_x|y|z" in Command.saturated),
the force by the tilt and thrust limits ("tilt", "thrust"). A command whose omega_m exceeds
vehicle.rate_max_rad_s, or whose thrust leaves 0..vehicle.thrust_max_n, is invalid.

`state` (for the log) holds the UDE laws' disturbance estimates of eqs (11) and (30), filters
that no command depends on. They are run when read (decision, control/diagnostics.py): read
after every step, as the flight log, the replays and a campaign's recorded flights read it,
they are the filters of every step, bit for bit; a caller that only steps (a campaign's batch,
benchmarks/step_time.py) runs them in one step of every diagnostics.HISTORY; read at any
time, they are exact.

A batch of N vehicles (Measurement and Reference components that are arrays of shape (N,),
docs/design.md §14) goes through the same laws. Its checks are per element: the Command's
`valid` is a mask, an invalid vehicle's command holds its last valid values, and
`saturated` is empty (the limit masks are on the laws); there is no per-vehicle reason and
no reset on overflow (a campaign ends a vehicle's flight at its first invalid command).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass
from enum import StrEnum
from operator import call

from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.attitude_ude import UNSATURATED, AttitudeUde
from ude_offboard.control.elementwise import ndarray
from ude_offboard.control.hybrid import HybridAttitude, HybridPosition
from ude_offboard.control.params import Controller, ControllerParams
from ude_offboard.control.position_ude import PositionUde
from ude_offboard.control.quaternion import IDENTITY, Quat, normalize, qnorm
from ude_offboard.control.reference_model import ReferenceModel
from ude_offboard.control.thrust_vectoring import attitude_from_force, limit_force
from ude_offboard.control.types import Command, Measurement, Reference, command
from ude_offboard.control.vec import ZERO3, Vec3

MAX_DT_S = 0.1  # longer steps are integrated as this long
_INF = math.inf
_new = object.__new__


class CascadeMode(StrEnum):
    NONE = "none"  # before the first step
    POSITION = "position"  # the position law drives q_r through (13)
    ATTITUDE = "attitude"  # attitude-only flight: q_r and F given (Reference.attitude_wxyz)


# The members as module names: an enum member read as a class attribute costs a descriptor
# call in CPython 3.11, a tenth of a microsecond each time `update` would read one.
_POSITION, _ATTITUDE = CascadeMode.POSITION, CascadeMode.ATTITUDE

# Command.saturated for every combination of the limit flags (two lookups per step instead of
# building the tuple): by the torque flags, then by the tilt, thrust and dt flags as bits.
_TORQUE_NAMES = ("torque_x", "torque_y", "torque_z")
_SATURATED = {
    sat: tuple(("tilt",) * (k & 1) + ("thrust",) * (k >> 1 & 1)
               + tuple(name for name, s in zip(_TORQUE_NAMES, sat, strict=True) if s)
               + ("dt_clamped",) * (k >> 2 & 1) for k in range(8))
    for sat in itertools.product((False, True), repeat=3)}


@dataclass(frozen=True, slots=True)
class CascadeState:
    """Snapshot of the controller internals after a step (for the log; no stage info)."""

    controller: str = "ude"
    mode: str = CascadeMode.NONE
    valid: bool = False
    reason: str = "not started"  # why the last step was invalid, "" when valid
    axis_modes: tuple[str, str, str] = ("off", "off", "off")
    pos_err_ned_m: Vec3 = ZERO3
    vel_err_ned_m_s: Vec3 = ZERO3
    d_xi_hat_ned_n: Vec3 = ZERO3  # UDE force-disturbance estimate (11), N
    d_q_hat_frd_nm: Vec3 = ZERO3  # UDE torque-disturbance estimate (30) x J, N m
    f_xi_ned_n: Vec3 = (0.0, 0.0, 0.0)  # F_xi after the limits
    q_r_wxyz: Quat = IDENTITY
    q_m_wxyz: Quat = IDENTITY
    omega_m_frd_rad_s: Vec3 = ZERO3
    domega_m_frd_rad_s2: Vec3 = ZERO3
    q_e_wxyz: Quat = IDENTITY
    thrust_n: float = 0.0
    torque_frd_nm: Vec3 = ZERO3
    tilt_limited: bool = False
    thrust_limited: bool = False
    torque_saturated: tuple[bool, bool, bool] = (False, False, False)
    dt_clamped: bool = False
    hybrid_h: float = 0.0  # hysteresis variable of [1] (0 with the UDE controller)
    hybrid_jumps: int = 0  # jumps of h since reset
    hybrid_energy: float = 0.0  # the jump-set energy of [1]

    def as_dict(self) -> dict[str, object]:
        out: dict[str, object] = {}
        for name in self.__slots__:  # type: ignore[attr-defined]
            v = getattr(self, name)
            out[name] = list(v) if isinstance(v, tuple) else v
        return out


_STATE_SETTERS = tuple(CascadeState.__dict__[name].__set__
                       for name in CascadeState.__slots__)  # type: ignore[attr-defined]


def _cascade_state(*values: object) -> CascadeState:
    """`CascadeState(*values)` (the fields in their order) in two thirds of the time: the
    frozen dataclass's __init__ goes through object.__setattr__ per field, 3 us of each
    logged tick; this sets the slots directly, in one pass in C. The same object: equal,
    hashable, frozen."""
    state = _new(CascadeState)
    deque(map(call, _STATE_SETTERS, itertools.repeat(state), values), maxlen=0)
    return state


class Cascade:
    """`update(dt_s, meas, ref) -> Command` at the control rate; `state` after each step."""

    # Slots: the 200 Hz step stores several of these, and a slot store is cheaper.
    __slots__ = ("_axis_modes", "_hover", "_last", "_laws", "_mode", "_out", "_q_e",
                 "_rate_limits", "_rate_max", "_reason", "_tan_tilt", "_thrust_max",
                 "_thrust_rounded", "_valid", "attitude_ude", "hybrid_attitude",
                 "hybrid_position", "params", "position_ude", "reference_model")

    def __init__(self, params: ControllerParams) -> None:
        self.params = params
        v = params.vehicle
        self._hover = v.hover_thrust_n
        self._rate_max, self._thrust_max = v.rate_max_rad_s, v.thrust_max_n
        self._rate_limits = (*(-r for r in v.rate_max_rad_s), *v.rate_max_rad_s)
        self._thrust_rounded = v.thrust_max_n * (1.0 + 1e-9)  # see `update`
        self._tan_tilt = math.tan(math.radians(params.position.tilt_max_deg))
        self.reference_model = ReferenceModel(params.reference_model)
        self.position_ude: PositionUde | None = None
        self.attitude_ude: AttitudeUde | None = None
        self.hybrid_position: HybridPosition | None = None
        self.hybrid_attitude: HybridAttitude | None = None
        if params.controller == Controller.HYBRID:
            assert params.hybrid is not None  # ControllerParams checks it
            self.hybrid_position = HybridPosition(params.hybrid, v)
            self.hybrid_attitude = HybridAttitude(params.hybrid, v)
            self._laws: tuple = (self.reference_model, self.hybrid_position,
                                 self.hybrid_attitude)
        else:
            self.position_ude = PositionUde(params.position, v)
            self.attitude_ude = AttitudeUde(params.attitude, v)
            self._laws = (self.reference_model, self.position_ude, self.attitude_ude)
        self.reset()

    def reset(self) -> None:
        for law in self._laws:
            law.reset()
        self._last = Command()
        self._mode = CascadeMode.NONE
        self._reason = "not started"
        self._valid = False
        self._axis_modes: tuple[str, str, str] = ("off", "off", "off")
        self._q_e: Quat = IDENTITY
        # The last valid step: F_xi, q_r, thrust, torque, the tilt, thrust and torque limit
        # flags, dt clamped (one tuple: one store per step).
        self._out: tuple = ((0.0, 0.0, self._hover), IDENTITY, 0.0, ZERO3, False, False,
                            (False, False, False), False)

    def _invalid(self, reason: str) -> Command:
        self._valid = False
        self._reason = reason
        last = self._last
        return Command(last.thrust_n, last.torque_frd_nm, last.q_m_wxyz,
                       last.omega_m_frd_rad_s, False, ("invalid",))

    # -- the hybrid laws in the UDE laws' form ------------------------------------------
    def _hybrid_position_law(self, dt: float, meas: Measurement, ref: Reference
                             ) -> tuple[Vec3, bool, bool]:
        pos = self.params.position
        f_raw = self.hybrid_position.update(dt, meas, ref)
        return limit_force(f_raw, pos.thrust_min_n, pos.thrust_max_n, self._tan_tilt)

    def _hybrid_attitude_law(self, dt: float, q: Quat, omega: Vec3, q_m: Quat, omega_m: Vec3,
                             domega_m: Vec3) -> tuple[Vec3, tuple[bool, bool, bool], Quat]:
        tau_raw = self.hybrid_attitude.update(dt, q, omega, q_m, omega_m, domega_m)
        tau_max = self.params.vehicle.torque_max_nm
        tau = tuple(ew.clip(tau_raw[i], -tau_max[i], tau_max[i]) if ew.is_batch(tau_raw[i])
                    else max(-tau_max[i], min(tau_max[i], tau_raw[i])) for i in range(3))
        sat = tuple(tau[i] != tau_raw[i] for i in range(3))
        m0, m1, m2, m3 = q_m
        q0, q1, q2, q3 = q
        return (tau, sat,  # type: ignore[return-value]
                qm.product(m0, -m1, -m2, -m3, q0, q1, q2, q3))  # q_e = q_m* (x) q

    def _reset_attitude_law(self) -> None:
        (self.hybrid_attitude or self.attitude_ude).reset()

    def update(self, dt_s: float, meas: Measurement, ref: Reference) -> Command:
        dt = dt_s
        if dt.__class__ is not float:
            try:
                dt = float(dt_s)
            except (TypeError, ValueError):
                return self._invalid("dt_s is not a number")
        if not 0.0 < dt < _INF:  # NaN too
            return self._invalid(f"dt_s = {dt!r} (expected > 0)")
        # Inputs of the wrong type are refused by name here; an exception from inside the
        # laws is a bug and propagates.
        if meas.__class__ is not Measurement and not isinstance(meas, Measurement):
            return self._invalid(f"measurement is a {type(meas).__name__}, not a Measurement")
        if ref.__class__ is not Reference and not isinstance(ref, Reference):
            return self._invalid(f"reference is a {type(ref).__name__}, not a Reference")
        q_meas, q_ref = meas.q_wxyz, ref.attitude_wxyz
        qn = qnorm(q_meas)
        batch = qn.__class__ is ndarray
        if batch:  # the same checks, per vehicle (module docstring)
            ok = meas.is_finite() & ref.is_finite() & (qn > 1e-6)
            if q_ref is not None:
                ok = ok & (qm.qnorm(q_ref) >= 1e-6)
        else:
            if not meas.is_finite():
                return self._invalid("non-finite measurement")
            if not ref.is_finite():
                return self._invalid("non-finite reference")
            if not qn > 1e-6:
                return self._invalid("zero attitude quaternion")
        dt_clamped = dt > MAX_DT_S
        if dt_clamped:
            dt = MAX_DT_S
        q = normalize(q_meas, qn)
        omega = meas.omega_frd_rad_s
        attitude_only = q_ref is not None
        if attitude_only:
            if not batch and qm.qnorm(q_ref) < 1e-6:
                return self._invalid("zero reference quaternion")
            if self._mode is not _ATTITUDE:
                # Entering attitude-only flight (recovery stage 2): the reference model
                # restarts at the measured attitude and rate, the attitude law afresh.
                self.reference_model.reset()
                self._reset_attitude_law()
                self._mode = _ATTITUDE
            q_r = qm.normalize(q_ref)
            pos = self.params.position
            thrust = self._hover if ref.thrust_n is None else ref.thrust_n
            thrust_lim = (thrust < pos.thrust_min_n) | (thrust > pos.thrust_max_n)
            if thrust_lim is not False:
                thrust = ew.clip(thrust, pos.thrust_min_n, pos.thrust_max_n)
            tilt_lim = False
            f_xi = qm.rotate(q, (0.0, 0.0, thrust))  # what this thrust amounts to, as F_xi
            if self.position_ude is not None:
                self.position_ude.disable(f_xi)
            self._axis_modes = ("off", "off", "off")
        else:
            self._mode = _POSITION
            self._axis_modes = ref.axis_modes
            pu = self.position_ude
            if pu is not None:
                f_xi = pu.update(dt, meas, ref)
                tilt_lim, thrust_lim, thrust = pu.tilt_limited, pu.thrust_limited, pu.thrust_n
            else:
                f_xi, tilt_lim, thrust_lim = self._hybrid_position_law(dt, meas, ref)
                thrust = None  # |F_xi|, from attitude_from_force
            thrust, q_r = attitude_from_force(f_xi, ref.yaw_rad, thrust)
        q_m, omega_m, domega_m = self.reference_model.update(dt, q_r, q, omega, attitude_only)
        au = self.attitude_ude
        if au is not None:
            tau = au.update(dt, q, omega, q_m, omega_m, domega_m)
            sat, self._q_e = au.saturated, au.q_e
        else:
            tau, sat, self._q_e = self._hybrid_attitude_law(dt, q, omega, q_m, omega_m,
                                                            domega_m)
        if batch:
            return self._batch_command(ok, thrust, tau, q_m, omega_m, sat, f_xi, q_r,
                                       tilt_lim, thrust_lim, dt_clamped)
        w0, w1, w2 = omega_m
        t0, t1, t2 = tau
        if not -_INF < thrust + t0 + t1 + t2 + w0 + w1 + w2 < _INF:
            # A NaN or infinity anywhere makes the sum one: finite but absurd inputs
            # overflowed the integrators. Start afresh next step.
            last = self._last
            self.reset()
            self._last = last
            return self._invalid("non-finite command")
        # Physical limits, before anything leaves the core: a command the vehicle cannot
        # follow (or float32 cannot carry) is invalid, never clipped into a plausible one.
        lo0, lo1, lo2, r0, r1, r2 = self._rate_limits
        if not (lo0 <= w0 <= r0 and lo1 <= w1 <= r1 and lo2 <= w2 <= r2):
            return self._invalid(f"omega_m {tuple(round(w, 2) for w in omega_m)} rad/s beyond "
                                 f"vehicle.rate_max_rad_s {self._rate_max}")
        t_max = self._thrust_max
        if t_max < thrust <= self._thrust_rounded:
            # |F_xi| rounded one step over a preset thrust limit that is the vehicle's own:
            # that is the limit, not a command beyond it.
            thrust = t_max
        if not 0.0 <= thrust <= t_max:
            return self._invalid(f"thrust {thrust:g} N outside 0..{t_max:g} N")
        if sat is UNSATURATED and tilt_lim is False and thrust_lim is False \
                and dt_clamped is False:
            limits = ()  # the common step, without the table's lookups
        else:
            limits = _SATURATED[sat][tilt_lim + 2 * thrust_lim + 4 * dt_clamped]
        cmd = command(thrust, tau, q_m, omega_m, True, limits)
        self._last = cmd
        self._valid, self._reason = True, ""
        self._out = (f_xi, q_r, thrust, tau, tilt_lim, thrust_lim, sat, dt_clamped)
        return cmd

    def _batch_command(self, ok: ew.Real, thrust: ew.Real, tau: Vec3, q_m: Quat,
                       omega_m: Vec3, sat: tuple, f_xi: Vec3, q_r: Quat, tilt_lim: ew.Real,
                       thrust_lim: ew.Real, dt_clamped: bool) -> Command:
        """The checks of `update` per vehicle: finite, within the rate and thrust limits."""
        v = self.params.vehicle
        rate_max, t_max = v.rate_max_rad_s, v.thrust_max_n
        # |F_xi| rounded one step over the vehicle's own limit is that limit (as `update`).
        thrust = ew.where((thrust > t_max) & (thrust <= t_max * (1.0 + 1e-9)), t_max, thrust)
        fin = ew.isfinite(thrust + tau[0] + tau[1] + tau[2] + omega_m[0] + omega_m[1]
                          + omega_m[2])
        valid = (ok & fin & (abs(omega_m[0]) <= rate_max[0]) & (abs(omega_m[1]) <= rate_max[1])
                 & (abs(omega_m[2]) <= rate_max[2]) & (thrust >= 0.0) & (thrust <= t_max))
        last = self._last
        w = ew.where
        cmd = Command(w(valid, thrust, last.thrust_n),
                      tuple(w(valid, tau[i], last.torque_frd_nm[i]) for i in range(3)),
                      tuple(w(valid, q_m[i], last.q_m_wxyz[i]) for i in range(4)),
                      tuple(w(valid, omega_m[i], last.omega_m_frd_rad_s[i]) for i in range(3)),
                      valid, ())  # type: ignore[arg-type]
        self._last = cmd
        self._valid, self._reason = valid, ""
        self._out = (f_xi, q_r, cmd.thrust_n, tau, tilt_lim, thrust_lim, sat, dt_clamped)
        return cmd

    @property
    def state(self) -> CascadeState:
        rm = self.reference_model
        hp, ha = self.hybrid_position, self.hybrid_attitude
        if hp is not None and ha is not None:
            pos_err, vel_err = hp.xi_e, hp.v_e
            d_xi, d_q = ZERO3, ZERO3
            h, jumps, energy = float(ha.h), int(ha.jumps), float(ha.energy)
        else:
            pu, au = self.position_ude, self.attitude_ude
            pos_err, vel_err, d_xi, d_q = pu.pos_err, pu.vel_err, pu.d_xi_hat, au.d_q_hat
            h, jumps, energy = 0.0, 0, 0.0
        f_xi, q_r, thrust, tau, tilt_lim, thrust_lim, sat, dt_clamped = self._out
        return _cascade_state(  # CascadeState's fields, in order
            self.params.controller, self._mode, self._valid, self._reason, self._axis_modes,
            pos_err, vel_err, d_xi, d_q, f_xi, q_r, rm.q_m, rm.omega_m, rm.domega_m,
            self._q_e, thrust, tau, tilt_lim, thrust_lim, sat, dt_clamped, h, jumps, energy)
