"""Nonlinear quaternion reference model, paper eq (14), integrated on S^3.

    q~         = q_r* (x) q_m
    d(omega_m) = -A_m1 2 q~0 q~v - A_m2 omega_m
    d(q_m)     = 1/2 q_m (x) [0, omega_m]

2 q~0 q~v = sin(angle) axis is the same for q~ and -q~ (no unwinding), and linearizes to the
small-angle error theta_m - theta_r, so each axis behaves as theta_m'' + a_m2 theta_m' +
a_m1 (theta_m - theta_r) = 0: a second-order filter a_m1 / (s^2 + a_m2 s + a_m1) of q_r.

Integration (semi-implicit Euler on S^3): omega_m += h * d(omega_m), then
q_m <- q_m (x) exp_map(omega_m, h) (renormalized), so q_m stays a unit quaternion. The
reported d(omega_m) is (14) evaluated at the new state, the feed-forward the attitude law of
(31) needs. The state starts at the measured attitude and rate (Section V.C.1).

Step size: a control step dt is split into n = ceil(dt / h_max) equal sub-steps h, with
h_max = min(0.5 / max(a_m2), 0.5 / sqrt(max(a_m1))). One explicit step of this stiff model
(a_m1 = 2025 1/s^2, a_m2 = 90 1/s) is stable and accurate only while a_m2 h and
sqrt(a_m1) h are well below 1: at 20 ms (a_m2 h = 1.8) it diverged, to 1e11 rad/s within a
second at 50 ms. With the bound each sub-step is inside the stable region with margin, for
any dt (a 100 ms gap is 18 sub-steps); at the bundled presets' 200 Hz a step is one sub-step,
the computation it always was. Fixed sub-steps rather than an exact solution because (14) is
nonlinear on S^3; q_r is held over the step, as the control law holds it.

Two gain sets (ReferenceModelParams): one while the position loop flies, one for attitude-only
flight (recovery from large angles, where the reference must stay within the torque limits).
"""

from __future__ import annotations

import math

from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import ReferenceModelParams
from ude_offboard.control.quaternion import IDENTITY, Quat, integrate, product
from ude_offboard.control.vec import ZERO3, Vec3


class ReferenceModel:
    # Slots: the 200 Hz step stores the state here, and a slot store is cheaper.
    __slots__ = ("_gains", "domega_m", "initialized", "omega_m", "params", "q_m")

    def __init__(self, params: ReferenceModelParams) -> None:
        self.params = params
        # Per flight mode (attitude_only): -A_m1 and A_m2 of (14) and the longest sub-step
        # they allow.
        self._gains = {
            False: (*(-a for a in params.a_m1), *params.a_m2,
                    _max_substep(params.a_m1, params.a_m2)),
            True: (*(-a for a in params.a_m1_attitude_only), *params.a_m2_attitude_only,
                   _max_substep(params.a_m1_attitude_only, params.a_m2_attitude_only))}
        self.reset()

    def reset(self) -> None:
        self.initialized = False
        self.q_m: Quat = IDENTITY
        self.omega_m: Vec3 = ZERO3
        self.domega_m: Vec3 = ZERO3

    def initialize(self, q: Quat, omega: Vec3) -> None:
        self.q_m = qm.normalize(q)
        self.omega_m = omega
        self.initialized = True

    def update(self, dt_s: float, q_r: Quat, q_meas: Quat | None = None,
               omega_meas: Vec3 | None = None,
               attitude_only: bool = False) -> tuple[Quat, Vec3, Vec3]:
        """Advance by dt toward q_r; returns (q_m, omega_m, d omega_m / dt).

        On the first call after reset (or `initialize`) the state is the measured attitude and
        rate (if given, else identity and zero) and is not advanced. `attitude_only` selects
        the `*_attitude_only` gains (the state carries over when the gains change)."""
        a0, a1, a2, b0, b1, b2, h_max = self._gains[attitude_only]  # -A_m1, A_m2
        r0, r1, r2, r3 = q_r
        c1, c2, c3 = -r1, -r2, -r3  # q_r* = (r0, c1, c2, c3); q_r is held over the step
        if not self.initialized:
            self.initialize(q_meas if q_meas is not None else IDENTITY,
                            omega_meas if omega_meas is not None else ZERO3)
            n = 0
        elif dt_s <= h_max:
            n, h = 1, dt_s
        else:
            n = math.ceil(dt_s / h_max - 1e-9)
            h = dt_s / n
        q_m, w = self.q_m, self.omega_m
        while True:  # (14) at the state, then n sub-steps of it
            m0, m1, m2, m3 = q_m
            t0, t1, t2, t3 = product(r0, c1, c2, c3, m0, m1, m2, m3)  # q~
            k = 2.0 * t0
            w0, w1, w2 = w
            d0, d1, d2 = a0 * k * t1 - b0 * w0, a1 * k * t2 - b1 * w1, a2 * k * t3 - b2 * w2
            if not n:
                break
            n -= 1
            w = (w0 + h * d0, w1 + h * d1, w2 + h * d2)
            q_m = integrate(q_m, w, h)
        dw = (d0, d1, d2)
        self.q_m, self.omega_m, self.domega_m = q_m, w, dw
        return q_m, w, dw


def _max_substep(a_m1: Vec3, a_m2: Vec3) -> float:
    """The longest explicit step of (14) kept (module docstring): a_m2 h, sqrt(a_m1) h <= 0.5."""
    return min(0.5 / max(a_m2), 0.5 / math.sqrt(max(a_m1)))
