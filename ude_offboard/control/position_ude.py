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
T in the closed loop (diagnostic only: the law is (12) as above).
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

from ude_offboard.control.elementwise import sqrt
from ude_offboard.control.params import PositionUdeParams, VehicleParams
from ude_offboard.control.thrust_vectoring import limit_force
from ude_offboard.control.types import Measurement, Reference
from ude_offboard.control.vec import ZERO3, Vec3


class PositionUde:
    """Eq (12) per NED axis; `update` returns the limited F_xi (N, NED)."""

    def __init__(self, params: PositionUdeParams, vehicle: VehicleParams) -> None:
        self.params = params
        self.vehicle = vehicle
        self._m = vehicle.mass_kg
        self._g = vehicle.gravity_m_s2
        self._inv_t = tuple(1.0 / t for t in params.t_xi_s)
        self._tan_tilt = math.tan(math.radians(params.tilt_max_deg))
        self.reset()

    def reset(self) -> None:
        self.integral: list[float] = [0.0, 0.0, 0.0]  # integral(w) per axis, m/s
        self.enabled: list[bool] = [False, False, False]
        self.u_prev: list[float] = [0.0, 0.0, 0.0]  # last commanded u_xi per axis, m/s^2
        self.pos_err: Vec3 = ZERO3
        self.vel_err: Vec3 = ZERO3
        self.d_xi_hat: Vec3 = ZERO3
        self.d_xi_law: Vec3 = ZERO3
        self.f_xi_raw: Vec3 = (0.0, 0.0, self._m * self._g)
        self.f_xi: Vec3 = self.f_xi_raw
        self.tilt_limited = False
        self.thrust_limited = False
        self._est: list[float] = [0.0, 0.0, 0.0]  # d_xi_hat / m per axis (eq (11) filter)
        self._q_prev: tuple[float, float, float, float] | None = None
        self._v_prev: Vec3 = ZERO3
        self._thrust_prev = 0.0

    def disable(self, f_xi_applied: Vec3 | None = None) -> None:
        """All axes off (attitude-only flight): the next enable initializes afresh.

        `f_xi_applied` (the F_xi the attitude-only command amounts to) sets the acceleration a
        "bumpless" enable continues from."""
        self.enabled = [False, False, False]
        self.integral = [0.0, 0.0, 0.0]
        self._q_prev = None
        if f_xi_applied is not None:
            m, g = self._m, self._g
            f = f_xi_applied
            self.u_prev = [-f[0] / m, -f[1] / m, g - f[2] / m]

    def update(self, dt_s: float, meas: Measurement, ref: Reference) -> Vec3:
        m, g = self._m, self._g
        xr, vr, ar = ref.pos_ned_m, ref.vel_ned_m_s, ref.acc_ned_m_s2
        x, v = meas.pos_ned_m, meas.vel_ned_m_s
        k1, k2 = self.params.k1, self.params.k2
        pos_err = (xr[0] - x[0], xr[1] - x[1], xr[2] - x[2])  # (5)
        vel_err = (vr[0] - v[0], vr[1] - v[1], vr[2] - v[2])
        u = [0.0, 0.0, 0.0]
        w = [0.0, 0.0, 0.0]
        d_hat = [0.0, 0.0, 0.0]
        d_law = [0.0, 0.0, 0.0]  # the estimate (12) acts on
        integral = self.integral
        fresh = [False, False, False]
        for i in range(3):
            mode = ref.axis_modes[i]
            if mode == "off":
                self.enabled[i] = False
                integral[i] = 0.0
                u[i] = ar[i]
                continue
            inv_t = self._inv_t[i]
            xe = pos_err[i] if mode == "pos" else 0.0
            ve = vel_err[i]
            wi = k1[i] * xe + k2[i] * ve
            if not self.enabled[i]:
                self.enabled[i] = fresh[i] = True
                integral[i] = self._initial_integral(i, wi, ve, ar[i])
            s = integral[i] + ve
            u[i] = ar[i] + wi + inv_t * s  # (12)
            w[i] = wi
            d_hat[i] = d_law[i] = -m * inv_t * s
        # Eq (11) with the force of eq (6) over the last step (previous thrust, the attitude at
        # both ends of the step).
        q = meas.q_wxyz
        if self._q_prev is not None:
            # F_xi / F = R b3 (third column of the rotation matrix), averaged over the step
            a0, a1, a2, a3 = self._q_prev
            b0, b1, b2, b3 = q
            k = 0.5 * self._thrust_prev / m
            u_act = (-k * 2.0 * (a1 * a3 + a0 * a2 + b1 * b3 + b0 * b2),
                     -k * 2.0 * (a2 * a3 - a0 * a1 + b2 * b3 - b0 * b1),
                     g - k * (2.0 - 2.0 * (a1 * a1 + a2 * a2 + b1 * b1 + b2 * b2)))
        est = self._est
        for i in range(3):
            if ref.axis_modes[i] == "off":
                continue
            if fresh[i] or self._q_prev is None:
                est[i] = d_hat[i] / m  # start from the law's estimate
            else:
                # backward Euler of the filter; dv over the step = the velocity difference
                k = dt_s * self._inv_t[i]
                dv = (v[i] - self._v_prev[i]) / dt_s
                est[i] = (est[i] + k * (dv - u_act[i])) / (1.0 + k)
            d_hat[i] = m * est[i]
        f_raw = (-m * u[0], -m * u[1], m * (g - u[2]))  # F_xi = m (g - u_xi)
        f, tilt_lim, thrust_lim = limit_force(
            f_raw, self.params.thrust_min_n, self.params.thrust_max_n, self._tan_tilt)
        # Conditional integration; a held batch axis steps by a 0/1 factor (x 1.0, + 0.0
        # exact), one mask per axis.
        hold_xy = thrust_lim | tilt_lim
        for i in range(3):
            if self.enabled[i]:
                hold = hold_xy if i < 2 else thrust_lim
                if hold is not True:
                    step = w[i] * dt_s
                    integral[i] += step if hold is False else step * (hold ^ True)
        self.u_prev = u
        self._q_prev, self._v_prev = q, v
        f2 = f[0] * f[0] + f[1] * f[1] + f[2] * f[2]
        self._thrust_prev = math.sqrt(f2) if f2.__class__ is float else sqrt(f2)
        self.pos_err, self.vel_err = pos_err, vel_err
        self.d_xi_hat = (d_hat[0], d_hat[1], d_hat[2])
        self.d_xi_law = (d_law[0], d_law[1], d_law[2])
        self.f_xi_raw, self.f_xi = f_raw, f
        self.tilt_limited, self.thrust_limited = tilt_lim, thrust_lim
        return f

    def _initial_integral(self, i: int, w: float, ve: float, acc_ref: float) -> float:
        policy = self.params.init
        if policy == "zero_state":
            return 0.0
        if policy == "bumpless":
            # u_xi = dv_r + w + (I + v_e)/T  ==  previous u  ->  solve for I.
            return self.params.t_xi_s[i] * (self.u_prev[i] - acc_ref - w) - ve
        return -ve  # zero_estimate: d_xi_hat = 0
