"""The comparison controller of the paper's Case III (Section V.C.3): the hybrid
quaternion controller of its reference [1] (nested-saturation position law, hysteretic
quaternion attitude law in the style of Mayhew, Sanfelice and Teel).

As printed in the paper (component-wise products "." and divisions "/"; l1, l2 = lambda1,2):

    F_xi = m g - m a_r + l2 . sigma(k2 / l2 . (v_e + l1 . sigma(k1 / l1 . xi_e)))
    tau  = J dw_r - S(J w_r) w_r - h kp . q_ev - kp . kd . w~*,   w~* = w - R(q_e) w_r
    h: flow  if h q_e0 >= -delta  or  q_ev' J^U q_ev + w~*' J^U w~* >= 2 kd delta
       jump  if h q_e0 <= -delta  and q_ev' J^U q_ev + w~*' J^U w~* <= 2 kd delta,  h+ = sgn(q_e0)

with k1 = [70 70 10], k2 = [0.01 0.01 0.3], lambda1 = lambda2 = [10 10 10], delta = 0.15,
J^U = diag(0.01, 0.01, 0.02), kp = [0.03 0.03 0.01], kd = [0.06 0.06 0.02]. The printed form
leaves signs, frames, the scalar threshold and sigma open. The choices made here:

1. Position sign. With xi_e = xi_r - xi, v_e = v_r - v (eq 5) and the project's convention
   dv/dt = -F_xi/m + g (eq 6; hover F_xi = (0, 0, +m g)), the printed "+" gives
   d(v_e)/dt = +(k2/m)(v_e + k1 xi_e) near zero: positive feedback (the printed form fits
   errors taken as actual - reference). With this file's errors the feedback enters with "-":
       F_xi = m (g - a_r) - l2 . sigma(k2 / l2 . (v_e + l1 . sigma(k1 / l1 . xi_e)))
   so that, unsaturated, d(v_e)/dt = -(k2/m) v_e - (k2 k1/m) xi_e (a test checks the sign).
2. sigma is "defined in [1]" but not printed: taken as the linear (Teel-type) saturation of
   nested-saturation designs, sigma(x) = clip(x, -1, 1) per component. So lambda1 is the
   saturation level of the position term in m/s and lambda2 that of the feedback force in N;
   unsaturated the law is PD with velocity gain k2 [N s/m] and position gain k1 k2 [N/m].
3. Axis modes (Reference.axis_modes) as for the UDE: "vel" drops the inner (position)
   term, "off" drops the feedback (F_xi = m (g - a_r) on that axis).
4. Attitude error and frames. q_e = q_d* (x) q (same order as eq 15), so R(q_e) = R_d' R maps
   body FRD to the desired body frame. The desired rate w_r (= w_d, desired body frame)
   expressed in the actual body frame is therefore R(q_e)' w_r = rotate_inverse(q_e, w_r);
   the paper's "R(q_e) w_r" is the same thing when R(q) denotes the inertial-to-body matrix.
   With this choice dq_e/dt = 1/2 q_e (x) [0, w~*] exactly (a test checks it).
5. Feed-forward. The printed J dw_r - S(J w_r) w_r (S(a) b = a x b) is the torque that
   produces w_r when the body already has the desired attitude. Away from q_e = +/-1 the
   desired motion has to be expressed in the body frame; this file uses Mayhew et al.'s
   exact form with w_bar = R(q_e)' w_r:
       tau_ff = J (R(q_e)' dw_r - w~* x w_bar) + w_bar x J w_bar
   which equals the printed term at q_e = +/-1, w~* = 0, and makes the closed loop
   J dw~*/dt = -h kp . q_ev - kp . kd . w~* - w x J w + w_bar x J w_bar (the last two cancel
   at w~* = 0).
6. Jump set. The printed flow and jump sets are used as printed (they overlap only on
   their boundaries and cover the whole state space). "2 kd delta" needs a scalar while kd
   is a vector: the threshold is its own parameter `jump_energy_max`, default 0.018 = 2 x
   0.06 x 0.15 (the printed roll/pitch kd and delta), so retuning kd does not move the jump
   set. A jump needs a strict h q_e0 < -delta (so h q_e0 = -delta flows) and energy <=
   jump_energy_max; then h = sgn(q_e0).
   The energy gate delays a switch while the body turns fast (the current h then keeps
   driving the error toward the equilibrium it is already headed to; both are the same
   attitude); `energy_gate = false` gives Mayhew's plain hysteresis h q_e0 < -delta.
   J^U is a weighting of the paper's values, not the vehicle's inertia (the Mambo's J is
   about 100 times smaller): with it the gate closes above about 1 rad/s of roll/pitch rate
   error, and for a yaw-dominated attitude error (J^U_33 = 0.02 > the threshold) it stays
   closed until |q_e0| > 0.32, a wider band than delta on that axis.
   h starts (reset) undefined and is set to sgn(q_e0) (+1 at 0) at the first update, so a
   start far from the reference never unwinds.
7. Units for the Mambo (m = 0.063 kg, J = diag(5.8e-5, 7.2e-5, 1.0e-4) kg m^2, torque
   limits 0.026/0.026/0.003 N m). Attitude: kp is in N m per unit q_ev and kp kd in N m s/rad;
   the printed values give roll/pitch natural frequencies sqrt(kp/(2 J)) of 16/14.5 rad/s with
   damping ratios 0.97/0.87, and yaw 7.1 rad/s with 0.14: sensible for this vehicle except
   yaw, which is nearly undamped (10.9 deg phase margin with the motor lag).
   Position: the printed k2 = 0.01 N s/m is a velocity gain of k2/m = 0.16 1/s against
   k1 k2/m = 11 1/s^2 of stiffness, a horizontal damping ratio of 0.024 before the attitude
   lag: no usable loop (the linearized loop has poles at +0.73 +/- 2.9j), and lambda2 = 10 N
   is 8x the Mambo's total thrust, so the outer saturation never acts.
   The `paper` preset of configs/mambo.toml holds the printed values; its `default` preset is
   tuned as the paper says it tuned [1] ("to achieve the best possible
   performance"), to the UDE default's target of >= 40 deg phase margin on every axis
   (ude_offboard.control.analysis, 10 ms motor lag and the 200 Hz hold):
   - position, per unit mass: PD of 2 zeta omega_n = 8 1/s and omega_n^2 = 25 1/s^2
     horizontally (omega_n = 5 rad/s, zeta = 0.8), 12 1/s and 36 1/s^2 vertically (omega_n 6,
     zeta 1): k1 = 3.125/3.125/3 1/s, k2 = 0.504/0.504/0.756 N s/m;
   - lambda1 = 0.5 m/s (the speed the position term may ask for) and lambda2 = 0.4/0.4/0.5 N
     (a 33 deg tilt horizontally; inside the 0.58 N vertical margin), so lambda2 > k2 lambda1
     keeps velocity damping while the position term saturates;
   - kp as printed, kd 0.07/0.08/0.1 (yaw damping ratio 0.7);
   - margins x 45, y 44.5 deg (torque cut), 49 deg (tilt cut), z 67.5, yaw 57.6 deg.
   The law has no integral action, so it leaves a steady error under a constant disturbance:
   that is the point of the comparison.
8. Batches (docs/design.md §14): for arrays of vehicles sigma, the saturation flags and the
   hysteresis act per element (h and the jump count are then arrays; `saturated` names an
   axis when any vehicle saturates it).
"""

from __future__ import annotations

from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.elementwise import ndarray
from ude_offboard.control.params import HybridParams, VehicleParams
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.types import Measurement, Reference
from ude_offboard.control.vec import ZERO3, Vec3, cross

__all__ = ["HybridAttitude", "HybridParams", "HybridPosition", "saturate"]


def saturate(x: float) -> float:
    """sigma: the linear saturation clip(x, -1, 1)."""
    if x.__class__ is ndarray:
        return ew.clip(x, -1.0, 1.0)
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


class HybridPosition:
    """Nested-saturation position law; returns the paper's F_xi (NED, N; hover (0, 0, m g))."""

    def __init__(self, params: HybridParams, vehicle: VehicleParams) -> None:
        self.params = params
        self.vehicle = vehicle
        self.reset()

    def reset(self) -> None:
        self.xi_e: Vec3 = ZERO3
        self.v_e: Vec3 = ZERO3
        self.feedback_n: Vec3 = ZERO3
        self.saturated: tuple[str, ...] = ()

    def update(self, dt_s: float, meas: Measurement, ref: Reference) -> Vec3:
        """F_xi for this step (dt_s is unused: the law is static)."""
        p = self.params
        m = self.vehicle.mass_kg
        g = self.vehicle.gravity_m_s2
        xi, v = meas.pos_ned_m, meas.vel_ned_m_s
        out = [0.0, 0.0, 0.0]
        xi_e = [0.0, 0.0, 0.0]
        v_e = [0.0, 0.0, 0.0]
        fb = [0.0, 0.0, 0.0]
        sat: list[str] = []
        for i in range(3):
            mode = ref.axis_modes[i]
            ff = m * ((g if i == 2 else 0.0) - ref.acc_ned_m_s2[i])
            if mode == "off":
                out[i] = ff
                continue
            v_e[i] = ref.vel_ned_m_s[i] - v[i]
            inner = 0.0
            if mode == "pos":
                xi_e[i] = ref.pos_ned_m[i] - xi[i]
                l1 = p.lambda1[i]
                s1 = p.k1[i] / l1 * xi_e[i]
                big = abs(s1) > 1.0
                if big is not False and ew.any_(big):
                    sat.append(f"hybrid.inner[{i}]")
                inner = l1 * saturate(s1)
            l2 = p.lambda2[i]
            s2 = p.k2[i] / l2 * (v_e[i] + inner)
            big = abs(s2) > 1.0
            if big is not False and ew.any_(big):
                sat.append(f"hybrid.outer[{i}]")
            fb[i] = l2 * saturate(s2)
            out[i] = ff - fb[i]
        self.xi_e = (xi_e[0], xi_e[1], xi_e[2])
        self.v_e = (v_e[0], v_e[1], v_e[2])
        self.feedback_n = (fb[0], fb[1], fb[2])
        self.saturated = tuple(sat)
        return (out[0], out[1], out[2])


class HybridAttitude:
    """Hysteretic quaternion attitude law; `h` is the hysteresis variable (+/-1)."""

    def __init__(self, params: HybridParams, vehicle: VehicleParams) -> None:
        self.params = params
        self.vehicle = vehicle
        self._threshold = params.jump_energy_max
        self._kpkd = (params.kp[0] * params.kd[0], params.kp[1] * params.kd[1],
                      params.kp[2] * params.kd[2])
        self.reset()

    def reset(self) -> None:
        self._h: int | None = None
        self.jumps = 0
        self.q_e: Quat = qm.IDENTITY
        self.omega_tilde: Vec3 = ZERO3
        self.energy = 0.0

    @property
    def h(self) -> int:
        """The hysteresis variable; +1 before the first update."""
        return 1 if self._h is None else self._h

    def update(self, dt_s: float, q: Quat, omega: Vec3, q_d: Quat, omega_d: Vec3,
               domega_d: Vec3) -> Vec3:
        """Torque (FRD, N m) driving q to q_d; omega_d, domega_d in the desired body frame."""
        p = self.params
        jx, jy, jz = self.vehicle.inertia_kg_m2
        d0, d1, d2, d3 = q_d
        q0, q1, q2, q3 = q
        q_e = qm.normalize(qm.product(d0, -d1, -d2, -d3, q0, q1, q2, q3))  # q_d* (x) q
        qe0, e1, e2, e3 = q_e
        # w_bar = R(q_e)' w_r: the desired rate in the actual body frame (item 4).
        wb = qm.rotate_inverse(q_e, omega_d)
        dwb = qm.rotate_inverse(q_e, domega_d)
        wt = (omega[0] - wb[0], omega[1] - wb[1], omega[2] - wb[2])
        # Hysteresis (item 6).
        ju = p.j_u
        energy = (ju[0] * (e1 * e1 + wt[0] * wt[0]) + ju[1] * (e2 * e2 + wt[1] * wt[1])
                  + ju[2] * (e3 * e3 + wt[2] * wt[2]))
        if self._h is None:
            self._h = ew.where(qe0 >= 0.0, 1, -1)
        else:
            jump = self._h * qe0 < -p.delta
            if p.energy_gate:
                jump = jump & (energy <= self._threshold)
            if jump.__class__ is ndarray:  # per vehicle
                self._h = ew.where(jump, ew.where(qe0 > 0.0, 1, -1), self._h)
                self.jumps = self.jumps + jump
            elif jump:
                self._h = ew.where(qe0 > 0.0, 1, -1)
                self.jumps += 1
        h = self._h
        # Feed-forward (item 5): J (R' dw_r - w~ x w_bar) + w_bar x J w_bar.
        c = cross(wt, wb)
        jwb = (jx * wb[0], jy * wb[1], jz * wb[2])
        gyro = cross(wb, jwb)
        kp, kpkd = p.kp, self._kpkd
        tau = (
            jx * (dwb[0] - c[0]) + gyro[0] - h * kp[0] * e1 - kpkd[0] * wt[0],
            jy * (dwb[1] - c[1]) + gyro[1] - h * kp[1] * e2 - kpkd[1] * wt[1],
            jz * (dwb[2] - c[2]) + gyro[2] - h * kp[2] * e3 - kpkd[2] * wt[2],
        )
        self.q_e = q_e
        self.omega_tilde = wt
        self.energy = energy
        return tau
