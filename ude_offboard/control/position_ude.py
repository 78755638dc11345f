"""UDE position law, paper eqs (5)-(12), with first-order filters G_fxi = 1/(T_xi s + 1).

Errors (5): xi_e = xi_r - xi, v_e = v_r - v. With the filter of (11), (I - G)^-1 = 1 + 1/(T s)
and (I - G)^-1 G s = 1/T, so (12) per axis is
    w    = K1 xi_e + K2 v_e
    u_xi = dv_r + w + (1/T) integral(w) + (1/T) v_e
    F_xi = m (g - u_xi)                                          (from (7))
Comparing (12) with (10), u_xi = dv_r + w - d_hat/m, the estimate the law acts on is
    d_hat / m = -(1/T) (integral(w) + v_e),
which obeys T d(d_hat)/dt + d_hat = m (dv - u_xi): eq (11) with u_xi the COMMANDED virtual
control. In the cascade the attitude lags its command, so that quantity also carries the
difference between commanded and achieved acceleration. The reported `d_xi_hat` is eq (11)
literally, with F_xi = q (x) [0, F] (x) q* the force of eq (6) at the measured attitude:
    T d(d_xi_hat / m)/dt + d_xi_hat / m = dv - (g - F_xi / m),
with dv the velocity difference over the step (the filter smooths it). It equals the law's
estimate when the attitude is on its command, and estimates a constant d_xi with time constant
T in the closed loop (diagnostic only: the law is (12) as above). No command depends on it, so
it is computed when read: `update` keeps what each step's filter update takes, the property
`d_xi_hat` runs the filter over the steps kept (control/diagnostics.py).
Nominal closed loop per axis: (s + 1/T)(s^2 + K2 s + K1).

Axis modes (Reference.axis_modes): "pos" as above; "vel" drops the position error (xi_e = 0);
"off" gives u_xi = dv_r (the reference feed-forward, i.e. F = m g in hover) and clears the axis.
When an axis goes from "off" (or from reset) to "pos"/"vel" its integral is initialized by
`PositionUdeParams.init` (see params.INIT_POLICIES); "vel" <-> "pos" keeps the state.

Anti-windup: the integrals of the horizontal axes stop while the tilt limit is active, and all
integrals stop while the thrust limit is active (conditional integration; the limits are those
of thrust_vectoring.limit_force, applied here before the command leaves).

One vehicle (floats) or a batch (arrays, docs/design.md §14): the axis modes and the
enabled flags are the same for every vehicle of a batch; the limits are per element.
"""

from __future__ import annotations

import math

from ude_offboard.control import diagnostics
from ude_offboard.control.diagnostics import HISTORY
from ude_offboard.control.elementwise import sqrt
from ude_offboard.control.params import PositionUdeParams, VehicleParams
from ude_offboard.control.thrust_vectoring import limit_force
from ude_offboard.control.types import Measurement, Reference
from ude_offboard.control.vec import COMPONENTS, ZERO3, Vec3

_NO_AXES = (False, False, False)
_ALL_AXES = (True, True, True)


def _off_axes(modes: tuple[str, str, str], x: Vec3, x_off: Vec3) -> Vec3:
    """x with the "off" axes' values x_off: for u_xi the feed-forward alone (no feedback),
    for an estimate 0 (none)."""
    return (x_off[0] if modes[0] == "off" else x[0], x_off[1] if modes[1] == "off" else x[1],
            x_off[2] if modes[2] == "off" else x[2])


class PositionUde:
    """Eq (12) per NED axis; `update` returns the limited F_xi (N, NED)."""

    # Slots: the 200 Hz step stores a dozen attributes here, and a slot store is cheaper.
    __slots__ = ("_dt", "_est", "_filter", "_filtering", "_g", "_gains", "_inv_t", "_kept",
                 "_m", "_off", "_q_prev", "_steady", "_tan_tilt", "_v_prev", "d_xi_law",
                 "enabled", "f_xi", "f_xi_raw", "integral", "params", "pos_err",
                 "thrust_limited", "thrust_n", "tilt_limited", "u_prev", "vehicle", "vel_err")

    def __init__(self, params: PositionUdeParams, vehicle: VehicleParams) -> None:
        self.params = params
        self.vehicle = vehicle
        self._m = vehicle.mass_kg
        self._g = vehicle.gravity_m_s2
        self._inv_t = tuple(1.0 / t for t in params.t_xi_s)
        # K1, K2, 1 / T_xi and -m / T_xi per axis, and -m, in the order `update` unpacks them
        self._gains = (*params.k1, *params.k2, *self._inv_t,
                       *(-self._m * t for t in self._inv_t), -self._m)
        self._tan_tilt = math.tan(math.radians(params.tilt_max_deg))
        self._dt = 0.0  # the step the filter constants below are for
        self._filter = (0.0, 0.0, 0.0, 1.0, 1.0, 1.0)  # dt / T_xi, 1 + dt / T_xi per axis
        # Per step, what eq (11) takes (dt, q, v, the previous thrust, the axes that start,
        # the law's estimate), until `d_xi_hat` is read (control/diagnostics.py).
        self._kept = diagnostics.history()
        self.reset()

    def reset(self) -> None:
        self.integral: list[float] = [0.0, 0.0, 0.0]  # integral(w) per axis, m/s
        self.enabled: list[bool] = [False, False, False]
        self.u_prev: Vec3 = ZERO3  # last commanded u_xi per axis, m/s^2
        self.pos_err: Vec3 = ZERO3
        self.vel_err: Vec3 = ZERO3
        self.d_xi_law: Vec3 = ZERO3
        self.f_xi_raw: Vec3 = (0.0, 0.0, self._m * self._g)
        self.f_xi: Vec3 = self.f_xi_raw
        self.tilt_limited = False
        self.thrust_limited = False
        # The eq (11) filter as of the last step it was run for: d_xi_hat / m per axis, the
        # attitude and velocity of that step.
        self._est: Vec3 = ZERO3
        self._q_prev: tuple[float, float, float, float] | None = None
        self._v_prev: Vec3 = ZERO3
        self._kept.clear()
        self._filtering = False  # False: the next step starts the filter on every axis
        self._off: tuple[str, str, str] | None = None  # the last step's modes, if any is "off"
        # The axis modes last flown with every axis on and enabled: the same modes again need
        # no per-axis switching.
        self._steady: tuple[str, str, str] | None = None
        self.thrust_n = self._m * self._g  # |F_xi|, the thrust of the returned force, N

    def disable(self, f_xi_applied: Vec3 | None = None) -> None:
        """All axes off (attitude-only flight): the next enable initializes afresh.

        `f_xi_applied` (the F_xi the attitude-only command amounts to) sets the acceleration a
        "bumpless" enable continues from."""
        self.enabled = [False, False, False]
        self.integral = [0.0, 0.0, 0.0]
        self._steady = None
        self._filtering = False
        if f_xi_applied is not None:
            m, g = self._m, self._g
            f = f_xi_applied
            self.u_prev = (-f[0] / m, -f[1] / m, g - f[2] / m)

    def update(self, dt_s: float, meas: Measurement, ref: Reference) -> Vec3:
        m, g = self._m, self._g
        xr0, xr1, xr2 = ref.pos_ned_m
        vr0, vr1, vr2 = ref.vel_ned_m_s
        ar = ar0, ar1, ar2 = ref.acc_ned_m_s2
        x0, x1, x2 = meas.pos_ned_m
        v = v0, v1, v2 = meas.vel_ned_m_s
        modes = m0, m1, m2 = ref.axis_modes
        k10, k11, k12, k20, k21, k22, t0, t1, t2, n0, n1, n2, neg_m = self._gains
        pe0, pe1, pe2 = xr0 - x0, xr1 - x1, xr2 - x2  # (5)
        ve0, ve1, ve2 = vr0 - v0, vr1 - v1, vr2 - v2
        # w = K1 xi_e + K2 v_e, without the position error on a "vel" axis
        w0 = k10 * (pe0 if m0 == "pos" else 0.0) + k20 * ve0
        w1 = k11 * (pe1 if m1 == "pos" else 0.0) + k21 * ve1
        w2 = k12 * (pe2 if m2 == "pos" else 0.0) + k22 * ve2
        enabled, integral = self.enabled, self.integral
        fresh = _NO_AXES  # the axes switched on this step
        switching = False  # an axis is off or switched on
        if modes is not self._steady:
            switching = "off" in modes or not (enabled[0] and enabled[1] and enabled[2])
            if switching:
                self._steady = None
                fresh = self._switch_axes(modes, (w0, w1, w2), (ve0, ve1, ve2), ar)
            else:
                self._steady = modes
        # (12); an "off" axis gets its values below
        i0, i1, i2 = integral
        s0, s1, s2 = i0 + ve0, i1 + ve1, i2 + ve2
        u0, u1, u2 = ar0 + w0 + t0 * s0, ar1 + w1 + t1 * s1, ar2 + w2 + t2 * s2
        dl0, dl1, dl2 = n0 * s0, n1 * s1, n2 * s2  # the estimate (12) acts on
        # What eq (11) takes this step (it runs when `d_xi_hat` is read); every axis starts
        # from the law's estimate after a reset or `disable`.
        if not self._filtering:
            fresh = _ALL_AXES
            self._filtering = True
        d_law = (dl0, dl1, dl2)
        kept = self._kept
        kept.append((dt_s, meas.q_wxyz, v, self.thrust_n, fresh, d_law))
        if len(kept) >= HISTORY:  # nobody reads: run the filter now (control/diagnostics.py)
            self._run_filter()
        if switching:
            self._off = modes if "off" in modes else None
            u = u0, u1, u2 = _off_axes(modes, (u0, u1, u2), ar)
            d_law = _off_axes(modes, d_law, ZERO3)
        else:
            self._off = None
            u = (u0, u1, u2)
        f_raw = (neg_m * u0, neg_m * u1, m * (g - u2))  # F_xi = m (g - u_xi)
        params = self.params
        f, tilt_lim, thrust_lim = limit_force(
            f_raw, params.thrust_min_n, params.thrust_max_n, self._tan_tilt)
        # Conditional integration: an axis that is off or held by its limit keeps its
        # integral; a held batch axis steps by a 0/1 factor (x 1.0, + 0.0 exact), one mask
        # per axis.
        self.integral = new = [i0 + w0 * dt_s, i1 + w1 * dt_s, i2 + w2 * dt_s]
        hold_xy = thrust_lim | tilt_lim
        if switching or hold_xy is not False:
            w = (w0, w1, w2)
            for i in COMPONENTS:
                hold = (hold_xy if i < 2 else thrust_lim) if enabled[i] else True
                if hold is True:
                    new[i] = integral[i]
                elif hold is not False:
                    new[i] = integral[i] + w[i] * dt_s * (hold ^ True)
        self.u_prev = u
        fx, fy, fz = f
        f2 = fx * fx + fy * fy + fz * fz
        self.thrust_n = math.sqrt(f2) if f2.__class__ is float else sqrt(f2)
        self.pos_err, self.vel_err, self.d_xi_law = (pe0, pe1, pe2), (ve0, ve1, ve2), d_law
        self.f_xi_raw, self.f_xi = f_raw, f
        self.tilt_limited, self.thrust_limited = tilt_lim, thrust_lim
        return f

    @property
    def d_xi_hat(self) -> Vec3:
        """Eq (11)'s estimate, N per NED axis (0 on an "off" axis), its filter first run over
        the steps kept (`_run_filter`)."""
        if self._kept:
            self._run_filter()
        e0, e1, e2 = self._est
        m = self._m
        d = (m * e0, m * e1, m * e2)
        off = self._off
        return d if off is None else _off_axes(off, d, ZERO3)

    def _run_filter(self) -> None:
        """Eq (11)'s filter over the steps kept, in order: with the force of eq (6) over each
        step (previous thrust, the attitude at both ends of the step); an axis that starts
        (every axis, after a reset) starts from the law's estimate. An "off" axis's filter
        value is not used: it restarts when the axis is switched on."""
        m = self._m
        kept = self._kept
        if kept:
            g = self._g
            q_prev, v_prev, (e0, e1, e2) = self._q_prev, self._v_prev, self._est
            for dt_s, q, v, thrust, fresh, d_law in kept:
                if fresh is not _ALL_AXES:
                    # F_xi / F = R b3 (third column of the rotation matrix), averaged over
                    # the step
                    a0, a1, a2, a3 = q_prev
                    b0, b1, b2, b3 = q
                    k = 0.5 * thrust / m  # the previous thrust
                    minus_2k = k * -2.0
                    ua0 = minus_2k * (a1 * a3 + a0 * a2 + b1 * b3 + b0 * b2)
                    ua1 = minus_2k * (a2 * a3 - a0 * a1 + b2 * b3 - b0 * b1)
                    ua2 = g - k * (2.0 - 2.0 * (a1 * a1 + a2 * a2 + b1 * b1 + b2 * b2))
                    if dt_s != self._dt:
                        self._set_step(dt_s)
                    c0, c1, c2, d0, d1, d2 = self._filter
                    p0, p1, p2 = v_prev
                # backward Euler of the filter; dv over the step = the velocity difference
                v0, v1, v2 = v
                f0, f1, f2 = fresh
                e0, e1, e2 = (
                    d_law[0] / m if f0 else (e0 + c0 * ((v0 - p0) / dt_s - ua0)) / d0,
                    d_law[1] / m if f1 else (e1 + c1 * ((v1 - p1) / dt_s - ua1)) / d1,
                    d_law[2] / m if f2 else (e2 + c2 * ((v2 - p2) / dt_s - ua2)) / d2)
                q_prev, v_prev = q, v
            kept.clear()
            self._q_prev, self._v_prev, self._est = q_prev, v_prev, (e0, e1, e2)

    def _set_step(self, dt_s: float) -> None:
        inv_t = self._inv_t
        c0, c1, c2 = dt_s * inv_t[0], dt_s * inv_t[1], dt_s * inv_t[2]
        self._dt, self._filter = dt_s, (c0, c1, c2, 1.0 + c0, 1.0 + c1, 1.0 + c2)

    def _switch_axes(self, modes: tuple[str, str, str], w: Vec3, vel_err: Vec3, acc_ref: Vec3
                     ) -> tuple[bool, bool, bool]:
        """An "off" axis is disabled and its integral cleared; an axis switched on this step
        gets its initial integral (`init`). Returns which axes were switched on."""
        enabled, integral = self.enabled, self.integral
        fresh = [False, False, False]
        for i in COMPONENTS:
            if modes[i] == "off":
                enabled[i] = False
                integral[i] = 0.0
            elif not enabled[i]:
                enabled[i] = fresh[i] = True
                integral[i] = self._initial_integral(i, w[i], vel_err[i], acc_ref[i])
        return (fresh[0], fresh[1], fresh[2])

    def _initial_integral(self, i: int, w: float, ve: float, acc_ref: float) -> float:
        policy = self.params.init
        if policy == "zero_state":
            return 0.0
        if policy == "bumpless":
            # u_xi = dv_r + w + (I + v_e)/T  ==  previous u  ->  solve for I.
            return self.params.t_xi_s[i] * (self.u_prev[i] - acc_ref - w) - ve
        return -ve  # zero_estimate: d_xi_hat = 0
