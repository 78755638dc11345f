"""UDE quaternion attitude law, paper eqs (15)-(31), with filters G_fq = 1/(T_q s + 1).

    q_e   = q_m* (x) q                          (15)
    z1    = q_ev,   alpha = 2 C1 q_e0 q_ev      (19), (20)
    z2    = -omega_e + alpha = omega - omega_m + alpha,   omega_e = omega_m - omega   (16), (19)
    w_q   = C2 z2 + q_e0 z1 / 2                 (the desired dynamics (27))
With (I - G)^-1 = 1 + 1/(T s) and (I - G)^-1 G s = 1/T, eq (31) per body axis is
    tau = omega x J omega + J d(omega_m) - J w_q - (J / T_q) integral(w_q) - (J / T_q) z2.
Comparing with (28), the UDE's estimate (30) of the lumped term u_d = J^-1 d_q + d(alpha) is
    u_d_hat = (integral(w_q) + z2) / T_q.
The reported torque-disturbance estimate is (30) literally, without its d(alpha) part:
u_d - d(alpha) = J^-1 d_q = d(omega) + J^-1 (omega x J omega) - J^-1 tau by (4), so
    T_q d(d_q_hat)/dt + d_q_hat = J d(omega) + omega x J omega - tau,
with d(omega) the rate difference over the step and tau the torque applied during it. A
constant d_q is estimated with time constant T_q, also while the attitude error of its
transient still decays (diagnostic only: the control law is (31) as above; at 200 Hz with
T_q = 1/60 s the discrete closed form and the continuous filter differ by dt/T_q = 30 %).
No torque depends on it, so it is computed when read: `update` keeps each step's (dt, omega,
tau), the property `d_q_hat` runs the filter over them (control/diagnostics.py).

q_e and -q_e give the same torque: z1 and q_e0 flip together, so alpha, z2 and w_q do not
change (the virtual control (20) is what removes the unwinding).

J is the nominal inertia (Assumption 1, diagonal as in the [vehicle] table). Torques are
saturated per axis to vehicle.torque_max_nm; the integral of a saturated axis stops
(conditional integration). One vehicle (floats) or a batch (arrays, docs/design.md §14):
saturation and the stopped integrals are then per element.
"""

from __future__ import annotations

from ude_offboard.control import diagnostics
from ude_offboard.control import quaternion as qm
from ude_offboard.control.diagnostics import HISTORY
from ude_offboard.control.elementwise import BATCH, SCALAR, ndarray
from ude_offboard.control.params import AttitudeUdeParams, VehicleParams
from ude_offboard.control.quaternion import Quat, product
from ude_offboard.control.vec import COMPONENTS, ZERO3, Vec3

# `saturated` when no axis is: one shared tuple, which the cascade recognizes by identity.
UNSATURATED = (False, False, False)


class AttitudeUde:
    # Slots: the 200 Hz step stores most of these, and a slot store is cheaper.
    __slots__ = ("_d_q", "_dt", "_filter", "_gains", "_inv_t", "_kept", "_omega_prev",
                 "_torque_prev", "integral", "params", "q_e", "saturated", "torque",
                 "torque_raw", "u_d_hat", "vehicle")

    def __init__(self, params: AttitudeUdeParams, vehicle: VehicleParams) -> None:
        self.params = params
        self.vehicle = vehicle
        self._inv_t = tuple(1.0 / t for t in params.t_q_s)
        tau_max = vehicle.torque_max_nm
        # J, 1 / T_q, 2 C1 (20), C2 and the torque limits per axis, in the order `update`
        # unpacks them
        self._gains = (*vehicle.inertia_kg_m2, *self._inv_t, *(2.0 * c for c in params.c1),
                       *params.c2, *tau_max, *(-t for t in tau_max))
        self._dt = 0.0  # the step the filter constants below are for
        self._filter = (0.0, 0.0, 0.0, 1.0, 1.0, 1.0)  # dt / T_q, 1 + dt / T_q per axis
        # Per step (dt, omega, tau), what the filter of (30) takes, until `d_q_hat` is read
        # (control/diagnostics.py).
        self._kept = diagnostics.history()
        self.reset()

    def reset(self) -> None:
        self.integral: list[float] = [0.0, 0.0, 0.0]  # integral(w_q), rad/s
        self.q_e: Quat = qm.IDENTITY
        # The filter of (30) without d(alpha), N m, as of the last step it was run for, and
        # that step's rate and torque (no rate: the next step starts the filter).
        self._d_q: Vec3 = ZERO3
        self._omega_prev: Vec3 | None = None
        self._torque_prev: Vec3 = ZERO3
        self._kept.clear()
        self.u_d_hat: Vec3 = ZERO3  # the lumped estimate (30) the law acts on, rad/s^2
        self.torque_raw: Vec3 = ZERO3
        self.torque: Vec3 = ZERO3
        self.saturated: tuple[bool, bool, bool] = UNSATURATED

    def update(self, dt_s: float, q: Quat, omega: Vec3, q_m: Quat, omega_m: Vec3,
               domega_m: Vec3) -> Vec3:
        """Torque (N m, FRD) for attitude q, body rate omega and reference (q_m, omega_m,
        d omega_m)."""
        (j0, j1, j2, t0, t1, t2, ca0, ca1, ca2, c0, c1, c2,
         hi0, hi1, hi2, lo0, lo1, lo2) = self._gains
        m0, m1, m2, m3 = q_m
        q0, q1, q2, q3 = q
        q_e = product(m0, -m1, -m2, -m3, q0, q1, q2, q3)  # (15), q_m* (x) q
        qe0, e1, e2, e3 = q_e  # z1 = q_ev (19)
        o0, o1, o2 = omega
        # omega x J omega (diagonal J)
        jw0, jw1, jw2 = j0 * o0, j1 * o1, j2 * o2
        g0, g1, g2 = o1 * jw2 - o2 * jw1, o2 * jw0 - o0 * jw2, o0 * jw1 - o1 * jw0
        a0, a1, a2 = ca0 * qe0 * e1, ca1 * qe0 * e2, ca2 * qe0 * e3  # alpha (20)
        wm0, wm1, wm2 = omega_m
        z0, z1, z2 = o0 - wm0 + a0, o1 - wm1 + a1, o2 - wm2 + a2  # z2 (19)
        half_qe0 = 0.5 * qe0
        wq0, wq1, wq2 = c0 * z0 + half_qe0 * e1, c1 * z1 + half_qe0 * e2, c2 * z2 + half_qe0 * e3
        integral = self.integral
        i0, i1, i2 = integral
        u0, u1, u2 = t0 * (i0 + z0), t1 * (i1 + z1), t2 * (i2 + z2)
        dw0, dw1, dw2 = domega_m
        r0, r1, r2 = (g0 + j0 * (dw0 - wq0 - u0), g1 + j1 * (dw1 - wq1 - u1),
                      g2 + j2 * (dw2 - wq2 - u2))  # (31)
        raw = (r0, r1, r2)
        # Saturation per axis; the integral of a saturated axis stops (conditional
        # integration, a 0/1 factor per vehicle).
        s0, s1, s2 = (r0 > hi0) | (r0 < lo0), (r1 > hi1) | (r1 < lo1), (r2 > hi2) | (r2 < lo2)
        self.integral = new = [i0 + wq0 * dt_s, i1 + wq1 * dt_s, i2 + wq2 * dt_s]
        tau = raw
        if s0 is False and s1 is False and s2 is False:  # one vehicle within its limits
            sat = UNSATURATED
        else:
            sat = (s0, s1, s2)
            clip = (BATCH if r0.__class__ is ndarray else SCALAR).clip
            tau = (r0 if s0 is False else clip(r0, lo0, hi0),
                   r1 if s1 is False else clip(r1, lo1, hi1),
                   r2 if s2 is False else clip(r2, lo2, hi2))
            wq = (wq0, wq1, wq2)
            for i in COMPONENTS:
                s_i = sat[i]
                if s_i is not False:
                    # Stopped: for one vehicle the integral stays, per vehicle it steps by a
                    # 0/1 factor (+ 0.0 leaves it as it is: the integral is never -0.0).
                    new[i] = (integral[i] if s_i is True
                              else integral[i] + wq[i] * dt_s * (s_i ^ True))
        self.q_e = q_e
        kept = self._kept
        kept.append((dt_s, omega, tau))
        if len(kept) >= HISTORY:  # nobody reads: run the filter now (control/diagnostics.py)
            self._run_filter()
        self.u_d_hat = (u0, u1, u2)
        self.torque_raw, self.torque, self.saturated = raw, tau, sat
        return tau

    @property
    def d_q_hat(self) -> Vec3:
        """The torque-disturbance estimate (30) without d(alpha), N m per FRD axis, its
        filter first run over the steps kept (`_run_filter`)."""
        if self._kept:
            self._run_filter()
        return self._d_q

    def _run_filter(self) -> None:
        """(30)'s filter over the steps kept, in order: the torque balance of (4) over each
        step, with the torque applied during it and the gyroscopic term at the mid rate."""
        kept = self._kept
        j0, j1, j2 = self._gains[:3]
        w_prev, tau_prev, (d0, d1, d2) = self._omega_prev, self._torque_prev, self._d_q
        for dt_s, omega, tau in kept:
            if w_prev is not None:
                o0, o1, o2 = omega
                p0, p1, p2 = w_prev
                h0, h1, h2 = 0.5 * (p0 + o0), 0.5 * (p1 + o1), 0.5 * (p2 + o2)
                jh0, jh1, jh2 = j0 * h0, j1 * h1, j2 * h2
                tp0, tp1, tp2 = tau_prev
                if dt_s != self._dt:
                    self._set_step(dt_s)
                k0, k1, k2, n0, n1, n2 = self._filter
                d0, d1, d2 = (
                    (d0 + k0 * (j0 * (o0 - p0) / dt_s + (h1 * jh2 - h2 * jh1) - tp0)) / n0,
                    (d1 + k1 * (j1 * (o1 - p1) / dt_s + (h2 * jh0 - h0 * jh2) - tp1)) / n1,
                    (d2 + k2 * (j2 * (o2 - p2) / dt_s + (h0 * jh1 - h1 * jh0) - tp2)) / n2)
            w_prev, tau_prev = omega, tau
        kept.clear()
        self._omega_prev, self._torque_prev = w_prev, tau_prev
        self._d_q = (d0, d1, d2)

    def _set_step(self, dt_s: float) -> None:
        inv_t = self._inv_t
        k0, k1, k2 = dt_s * inv_t[0], dt_s * inv_t[1], dt_s * inv_t[2]
        self._dt, self._filter = dt_s, (k0, k1, k2, 1.0 + k0, 1.0 + k1, 1.0 + k2)
