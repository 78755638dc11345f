"""The cascade of the paper's Fig. 2: position law -> thrust vectoring (13) -> reference model
(14) -> attitude law, with the position and attitude laws either the UDE ones (eqs (5)-(12),
(15)-(31)) or the hybrid comparison controller of [1] (Section V.C.3), selected by
`ControllerParams.controller`. Both use the same limits, thrust vectoring and reference model;
the hybrid attitude law tracks (q_m, omega_m, d omega_m) like the UDE one.

Attitude-only mode (Reference.attitude_wxyz set, for the recovery stages of Section V.C.1):
the position law and (13) are bypassed; q_r is the given attitude and F the given thrust
(m g when thrust_n is None), clamped to the thrust limits.

The two laws are chosen once, in __init__: in hybrid mode no UDE law is built (the UDE
attributes are None) and in UDE mode no hybrid one.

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

A batch of N vehicles (Measurement and Reference components that are arrays of shape (N,),
docs/design.md §14) goes through the same laws. Its checks are per element: the Command's
`valid` is a mask, an invalid vehicle's command holds its last valid values, and
`saturated` is empty (the limit masks are on the laws); there is no per-vehicle reason and
no reset on overflow (a campaign ends a vehicle's flight at its first invalid command).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.attitude_ude import AttitudeUde
from ude_offboard.control.elementwise import ndarray
from ude_offboard.control.hybrid import HybridAttitude, HybridPosition
from ude_offboard.control.params import Controller, ControllerParams
from ude_offboard.control.position_ude import PositionUde
from ude_offboard.control.quaternion import IDENTITY, Quat
from ude_offboard.control.reference_model import ReferenceModel
from ude_offboard.control.thrust_vectoring import attitude_from_force, limit_force
from ude_offboard.control.types import Command, Measurement, Reference, command
from ude_offboard.control.vec import ZERO3, Vec3

MAX_DT_S = 0.1  # longer steps are integrated as this long


class CascadeMode(StrEnum):
    NONE = "none"  # before the first step
    POSITION = "position"  # the position law drives q_r through (13)
    ATTITUDE = "attitude"  # attitude-only flight: q_r and F given (Reference.attitude_wxyz)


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


class Cascade:
    """`update(dt_s, meas, ref) -> Command` at the control rate; `state` after each step."""

    def __init__(self, params: ControllerParams) -> None:
        self.params = params
        v = params.vehicle
        self._hover = v.hover_thrust_n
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
            self._position_law = self._hybrid_position_law
            self._attitude_law = self._hybrid_attitude_law
            self._laws: tuple = (self.reference_model, self.hybrid_position,
                                 self.hybrid_attitude)
        else:
            self.position_ude = PositionUde(params.position, v)
            self.attitude_ude = AttitudeUde(params.attitude, v)
            self._position_law = self._ude_position_law
            self._attitude_law = self._ude_attitude_law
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
        self._f_xi: Vec3 = (0.0, 0.0, self._hover)
        self._q_r: Quat = IDENTITY
        self._tilt_lim = self._thrust_lim = self._dt_clamped = False
        self._torque_sat = (False, False, False)
        self._torque: Vec3 = ZERO3
        self._thrust = 0.0
        self._q_e: Quat = IDENTITY

    def _invalid(self, reason: str) -> Command:
        self._valid = False
        self._reason = reason
        last = self._last
        return Command(last.thrust_n, last.torque_frd_nm, last.q_m_wxyz,
                       last.omega_m_frd_rad_s, False, ("invalid",))

    # -- the two laws, as chosen in __init__ ------------------------------------------
    def _ude_position_law(self, dt: float, meas: Measurement, ref: Reference
                          ) -> tuple[Vec3, bool, bool]:
        pu = self.position_ude
        f_xi = pu.update(dt, meas, ref)
        return f_xi, pu.tilt_limited, pu.thrust_limited

    def _hybrid_position_law(self, dt: float, meas: Measurement, ref: Reference
                             ) -> tuple[Vec3, bool, bool]:
        pos = self.params.position
        f_raw = self.hybrid_position.update(dt, meas, ref)
        return limit_force(f_raw, pos.thrust_min_n, pos.thrust_max_n, self._tan_tilt)

    def _ude_attitude_law(self, dt: float, q: Quat, omega: Vec3, q_m: Quat, omega_m: Vec3,
                          domega_m: Vec3) -> tuple[Vec3, tuple[bool, bool, bool], Quat]:
        au = self.attitude_ude
        tau = au.update(dt, q, omega, q_m, omega_m, domega_m)
        return tau, au.saturated, au.q_e

    def _hybrid_attitude_law(self, dt: float, q: Quat, omega: Vec3, q_m: Quat, omega_m: Vec3,
                             domega_m: Vec3) -> tuple[Vec3, tuple[bool, bool, bool], Quat]:
        tau_raw = self.hybrid_attitude.update(dt, q, omega, q_m, omega_m, domega_m)
        tau_max = self.params.vehicle.torque_max_nm
        tau = tuple(ew.clip(tau_raw[i], -tau_max[i], tau_max[i]) if ew.is_batch(tau_raw[i])
                    else max(-tau_max[i], min(tau_max[i], tau_raw[i])) for i in range(3))
        sat = tuple(tau[i] != tau_raw[i] for i in range(3))
        return tau, sat, qm.multiply(qm.conjugate(q_m), q)  # type: ignore[return-value]

    def _reset_attitude_law(self) -> None:
        (self.hybrid_attitude or self.attitude_ude).reset()

    def update(self, dt_s: float, meas: Measurement, ref: Reference) -> Command:
        try:
            dt = float(dt_s)
        except (TypeError, ValueError):
            return self._invalid("dt_s is not a number")
        if not math.isfinite(dt) or dt <= 0.0:
            return self._invalid(f"dt_s = {dt!r} (expected > 0)")
        # Inputs of the wrong type are refused by name here; an exception from inside the
        # laws is a bug and propagates.
        if not isinstance(meas, Measurement):
            return self._invalid(f"measurement is a {type(meas).__name__}, not a Measurement")
        if not isinstance(ref, Reference):
            return self._invalid(f"reference is a {type(ref).__name__}, not a Reference")
        batch = meas.q_wxyz[0].__class__ is ndarray
        qn = qm.qnorm(meas.q_wxyz)
        if batch:  # the same checks, per vehicle (module docstring)
            ok = meas.is_finite() & ref.is_finite() & (qn > 1e-6)
            if ref.attitude_wxyz is not None:
                ok = ok & (qm.qnorm(ref.attitude_wxyz) >= 1e-6)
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
        q = qm.normalize(meas.q_wxyz, qn)
        omega = meas.omega_frd_rad_s
        p = self.params
        pos = p.position
        tilt_lim = thrust_lim = False
        if ref.attitude_wxyz is not None:
            if not batch and qm.qnorm(ref.attitude_wxyz) < 1e-6:
                return self._invalid("zero reference quaternion")
            if self._mode != CascadeMode.ATTITUDE:
                # Entering attitude-only flight (recovery stage 2): the reference model
                # restarts at the measured attitude and rate, the attitude law afresh.
                self.reference_model.reset()
                self._reset_attitude_law()
                self._mode = CascadeMode.ATTITUDE
            q_r = qm.normalize(ref.attitude_wxyz)
            thrust = self._hover if ref.thrust_n is None else ref.thrust_n
            thrust_lim = (thrust < pos.thrust_min_n) | (thrust > pos.thrust_max_n)
            if thrust_lim is not False:
                thrust = ew.clip(thrust, pos.thrust_min_n, pos.thrust_max_n)
            f_xi = qm.rotate(q, (0.0, 0.0, thrust))  # what this thrust amounts to, as F_xi
            if self.position_ude is not None:
                self.position_ude.disable(f_xi)
            self._axis_modes = ("off", "off", "off")
        else:
            self._mode = CascadeMode.POSITION
            self._axis_modes = ref.axis_modes
            f_xi, tilt_lim, thrust_lim = self._position_law(dt, meas, ref)
            thrust, q_r = attitude_from_force(f_xi, ref.yaw_rad)
        q_m, omega_m, domega_m = self.reference_model.update(
            dt, q_r, q, omega, attitude_only=self._mode == CascadeMode.ATTITUDE)
        tau, sat, self._q_e = self._attitude_law(dt, q, omega, q_m, omega_m, domega_m)
        if batch:
            return self._batch_command(ok, thrust, tau, q_m, omega_m, sat, f_xi, q_r,
                                       tilt_lim, thrust_lim, dt_clamped)
        if not math.isfinite(thrust + tau[0] + tau[1] + tau[2] + omega_m[0] + omega_m[1]
                             + omega_m[2]):  # a NaN or infinity anywhere makes the sum one
            # Finite but absurd inputs overflowed the integrators: start afresh next step.
            last = self._last
            self.reset()
            self._last = last
            return self._invalid("non-finite command")
        # Physical limits, before anything leaves the core: a command the vehicle cannot
        # follow (or float32 cannot carry) is invalid, never clipped into a plausible one.
        rate_max = p.vehicle.rate_max_rad_s
        if (abs(omega_m[0]) > rate_max[0] or abs(omega_m[1]) > rate_max[1]
                or abs(omega_m[2]) > rate_max[2]):
            return self._invalid(f"omega_m {tuple(round(w, 2) for w in omega_m)} rad/s beyond "
                                 f"vehicle.rate_max_rad_s {rate_max}")
        t_max = p.vehicle.thrust_max_n
        if t_max < thrust <= t_max * (1.0 + 1e-9):
            # |F_xi| rounded one step over a preset thrust limit that is the vehicle's own:
            # that is the limit, not a command beyond it.
            thrust = t_max
        if not 0.0 <= thrust <= t_max:
            return self._invalid(f"thrust {thrust:g} N outside 0..{p.vehicle.thrust_max_n:g} N")
        flags: list[str] = []
        if tilt_lim:
            flags.append("tilt")
        if thrust_lim:
            flags.append("thrust")
        for i, name in enumerate(("torque_x", "torque_y", "torque_z")):
            if sat[i]:
                flags.append(name)
        if dt_clamped:
            flags.append("dt_clamped")
        cmd = command(thrust, tau, q_m, omega_m, True, tuple(flags))  # type: ignore[arg-type]
        self._last = cmd
        self._valid, self._reason = True, ""
        self._f_xi, self._q_r, self._thrust, self._torque = f_xi, q_r, thrust, tau
        self._tilt_lim, self._thrust_lim, self._dt_clamped = tilt_lim, thrust_lim, dt_clamped
        self._torque_sat = sat  # type: ignore[assignment]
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
        self._f_xi, self._q_r, self._thrust, self._torque = f_xi, q_r, cmd.thrust_n, tau
        self._tilt_lim, self._thrust_lim, self._dt_clamped = tilt_lim, thrust_lim, dt_clamped
        self._torque_sat = sat  # type: ignore[assignment]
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
        return CascadeState(
            controller=self.params.controller, mode=self._mode, valid=self._valid,
            reason=self._reason, axis_modes=self._axis_modes,
            pos_err_ned_m=pos_err, vel_err_ned_m_s=vel_err,
            d_xi_hat_ned_n=d_xi, d_q_hat_frd_nm=d_q, f_xi_ned_n=self._f_xi,
            q_r_wxyz=self._q_r, q_m_wxyz=rm.q_m, omega_m_frd_rad_s=rm.omega_m,
            domega_m_frd_rad_s2=rm.domega_m, q_e_wxyz=self._q_e, thrust_n=self._thrust,
            torque_frd_nm=self._torque, tilt_limited=self._tilt_lim,
            thrust_limited=self._thrust_lim, torque_saturated=self._torque_sat,
            dt_clamped=self._dt_clamped, hybrid_h=h, hybrid_jumps=jumps, hybrid_energy=energy)
