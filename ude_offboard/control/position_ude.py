"""UDE position law, paper eqs (5)-(12), with first-order filters G_fxi = 1/(T_xi s + 1).

Errors (5): xi_e = xi_r - xi, v_e = v_r - v. With the filter of (11), (I - G)^-1 = 1 + 1/(T s)
and (I - G)^-1 G s = 1/T, so (12) per axis is
    w    = K1 xi_e + K2 v_e
    u_xi = dv_r + w + (1/T) integral(w) + (1/T) v_e
    F_xi = m (g - u_xi)                                          (from (7))
The UDE's estimate of eq (11) follows from comparing (12) with (10), u_xi = dv_r + w - d_hat/m:
    d_xi_hat = -(m / T) (integral(w) + v_e)
(it obeys T d(d_hat)/dt + d_hat = m (dv - u_xi), the filtered disturbance, so a constant d_xi is
estimated with time constant T). Nominal closed loop per axis: (s + 1/T)(s^2 + K2 s + K1).

Axis modes (Reference.axis_modes): "pos" as above; "vel" drops the position error (xi_e = 0);
"off" gives u_xi = dv_r (the reference feed-forward, i.e. F = m g in hover) and clears the axis.
When an axis goes from "off" (or from reset) to "pos"/"vel" its integral is initialized by
`PositionUdeParams.init` (see params.INIT_POLICIES); "vel" <-> "pos" keeps the state.

Anti-windup: the integrals of the horizontal axes stop while the tilt limit is active, and all
integrals stop while the thrust limit is active (conditional integration; the limits are those
of thrust_vectoring.limit_force, applied here before the command leaves).
"""

from __future__ import annotations

import math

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
        self.f_xi_raw: Vec3 = (0.0, 0.0, self._m * self._g)
        self.f_xi: Vec3 = self.f_xi_raw
        self.tilt_limited = False
        self.thrust_limited = False

    def disable(self, f_xi_applied: Vec3 | None = None) -> None:
        """All axes off (attitude-only flight): the next enable initializes afresh.

        `f_xi_applied` (the F_xi the attitude-only command amounts to) sets the acceleration a
        "bumpless" enable continues from."""
        self.enabled = [False, False, False]
        self.integral = [0.0, 0.0, 0.0]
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
        integral = self.integral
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
                self.enabled[i] = True
                integral[i] = self._initial_integral(i, wi, ve, ar[i])
            s = integral[i] + ve
            u[i] = ar[i] + wi + inv_t * s  # (12)
            w[i] = wi
            d_hat[i] = -m * inv_t * s
        f_raw = (-m * u[0], -m * u[1], m * (g - u[2]))  # F_xi = m (g - u_xi)
        f, tilt_lim, thrust_lim = limit_force(
            f_raw, self.params.thrust_min_n, self.params.thrust_max_n, self._tan_tilt)
        for i in range(3):
            if self.enabled[i] and not thrust_lim and not (tilt_lim and i < 2):
                integral[i] += w[i] * dt_s
        self.u_prev = u
        self.pos_err, self.vel_err = pos_err, vel_err
        self.d_xi_hat = (d_hat[0], d_hat[1], d_hat[2])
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
