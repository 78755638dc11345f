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

q_e and -q_e give the same torque: z1 and q_e0 flip together, so alpha, z2 and w_q do not
change (the virtual control (20) is what removes the unwinding).

J is the nominal inertia (Assumption 1, diagonal as in the [vehicle] table). Torques are
saturated per axis to vehicle.torque_max_nm; the integral of a saturated axis stops
(conditional integration). One vehicle (floats) or a batch (arrays, docs/design.md §14):
saturation and the stopped integrals are then per element.
"""

from __future__ import annotations

from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import AttitudeUdeParams, VehicleParams
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import ZERO3, Vec3


class AttitudeUde:
    def __init__(self, params: AttitudeUdeParams, vehicle: VehicleParams) -> None:
        self.params = params
        self.vehicle = vehicle
        self._j = vehicle.inertia_kg_m2
        self._inv_t = tuple(1.0 / t for t in params.t_q_s)
        self._tau_max = vehicle.torque_max_nm
        self.reset()

    def reset(self) -> None:
        self.integral: list[float] = [0.0, 0.0, 0.0]  # integral(w_q), rad/s
        self._est: list[float] = [0.0, 0.0, 0.0]  # d_q_hat per axis (filter of (30))
        self._omega_prev: Vec3 | None = None
        self.q_e: Quat = qm.IDENTITY
        self.d_q_hat: Vec3 = ZERO3
        self.u_d_hat: Vec3 = ZERO3  # the lumped estimate (30) the law acts on, rad/s^2
        self.torque_raw: Vec3 = ZERO3
        self.torque: Vec3 = ZERO3
        self.saturated: tuple[bool, bool, bool] = (False, False, False)

    def update(self, dt_s: float, q: Quat, omega: Vec3, q_m: Quat, omega_m: Vec3,
               domega_m: Vec3) -> Vec3:
        """Torque (N m, FRD) for attitude q, body rate omega and reference (q_m, omega_m,
        d omega_m)."""
        c1, c2 = self.params.c1, self.params.c2
        j, inv_t, tau_max = self._j, self._inv_t, self._tau_max
        q_e = qm.multiply(qm.conjugate(q_m), q)  # (15)
        qe0 = q_e[0]
        # omega x J omega (diagonal J)
        jw = (j[0] * omega[0], j[1] * omega[1], j[2] * omega[2])
        gyro = (omega[1] * jw[2] - omega[2] * jw[1],
                omega[2] * jw[0] - omega[0] * jw[2],
                omega[0] * jw[1] - omega[1] * jw[0])
        integral = self.integral
        tau_raw = [0.0, 0.0, 0.0]
        tau = [0.0, 0.0, 0.0]
        d_hat = [0.0, 0.0, 0.0]
        sat = [False, False, False]
        est, w0 = self._est, self._omega_prev
        if w0 is not None:
            # torque balance of (4) over the last step, gyroscopic term at the mid rate
            wm = (0.5 * (w0[0] + omega[0]), 0.5 * (w0[1] + omega[1]), 0.5 * (w0[2] + omega[2]))
            jm = (j[0] * wm[0], j[1] * wm[1], j[2] * wm[2])
            gm = (wm[1] * jm[2] - wm[2] * jm[1], wm[2] * jm[0] - wm[0] * jm[2],
                  wm[0] * jm[1] - wm[1] * jm[0])
            tp = self.torque
            for i in range(3):
                k = dt_s * inv_t[i]
                bal = j[i] * (omega[i] - w0[i]) / dt_s + gm[i] - tp[i]
                est[i] = (est[i] + k * bal) / (1.0 + k)
        for i in range(3):
            z1 = q_e[i + 1]
            alpha = 2.0 * c1[i] * qe0 * z1  # (20)
            z2 = omega[i] - omega_m[i] + alpha  # (19)
            wq = c2[i] * z2 + 0.5 * qe0 * z1
            s = inv_t[i] * (integral[i] + z2)
            t = gyro[i] + j[i] * (domega_m[i] - wq - s)  # (31)
            tau_raw[i] = t
            d_hat[i] = s
            tm = tau_max[i]
            sat[i] = s_i = (t > tm) | (t < -tm)
            step = wq * dt_s
            if s_i is not False:  # saturated: the integral stops (a 0/1 factor per vehicle)
                t = ew.clip(t, -tm, tm)
                step = 0.0 if s_i is True else step * (s_i ^ True)
            tau[i] = t
            integral[i] += step
        self.q_e = q_e
        self._omega_prev = omega
        self.d_q_hat = (est[0], est[1], est[2])
        self.u_d_hat = (d_hat[0], d_hat[1], d_hat[2])
        self.torque_raw = (tau_raw[0], tau_raw[1], tau_raw[2])
        self.torque = (tau[0], tau[1], tau[2])
        self.saturated = (sat[0], sat[1], sat[2])
        return self.torque
