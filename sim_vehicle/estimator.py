"""What a flight stack's estimator gets wrong: the errors of the position, velocity and
attitude estimate the vehicle flies on and reports (`[sensors] estimator = "gps_ekf"` of a
scenario; docs/px4-compat.md §12.5).

The model is not a filter: it draws the estimate's error directly, seeded, as

    e(t) = b(t) + n(t),   b a first-order Gauss-Markov process per axis,
    b_{k+1} = exp(-dt/T) b_k + sigma_b sqrt(1 - exp(-2 dt/T)) w_k,   w_k ~ N(0, 1),
    n white, N(0, sigma_n^2) per sample,

sampled exactly at the control period, with b started from its stationary distribution
(so the error has its full size from the first sample; PX4's estimator also "settles",
which is not modelled). The estimate is truth + e for position and velocity, and the true
attitude turned by a small body rotation e_att (rad, about the body axes).

One vehicle or many (docs/design.md §14): `EstimateErrorProcesses` is the model's state and
equations on floats or on numpy arrays of shape (N,) per axis, fed standard normals by its
caller; `EstimateErrors` is one vehicle's, drawing them from its own generator (a scenario's),
and a campaign feeds a batch from each case's own stream (campaign/cases.py).

`GPS_EKF`, the figures: PX4 v1.16 SITL, SIH quadrotor, SIH's default GPS noise, EKF2's
estimate minus the SIH truth measured 70-260 mm RMS horizontally and 220-310 mm vertically,
hovering or flying (docs/px4-compat.md §9); the error wanders over tens of seconds (GPS
errors are slow), so the bias carries almost all of it: sigma_b 0.15 m per horizontal axis
(0.21 m RMS for the horizontal distance) and 0.25 m down, T = 15 s; a little white noise
(10 mm) on top. EKF2's velocity errors are of order 0.05 m/s and fast (the IMU carries the
velocity between GPS fixes): sigma_b 0.05 m/s, T = 1 s, white 5 mm/s (white velocity noise
at 200 Hz would be differentiated by PX4's velocity D term into jitter a real EKF does not
show). Attitude: a few tenths of a degree, slow (0.2 deg roll and pitch, 0.3 deg yaw,
T = 5 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import Vec3

ESTIMATORS = ("none", "gps_ekf")


@dataclass(frozen=True)
class ErrorModel:
    """One Gauss-Markov bias plus white noise, per axis (units of the estimated quantity)."""

    bias_std: Vec3
    bias_time_constant_s: float
    white_std: Vec3


@dataclass(frozen=True)
class EstimatorModel:
    position_m: ErrorModel
    velocity_m_s: ErrorModel
    attitude_rad: ErrorModel


GPS_EKF = EstimatorModel(
    position_m=ErrorModel((0.15, 0.15, 0.25), 15.0, (0.01, 0.01, 0.01)),
    velocity_m_s=ErrorModel((0.05, 0.05, 0.05), 1.0, (0.005, 0.005, 0.005)),
    attitude_rad=ErrorModel(tuple(math.radians(a) for a in (0.2, 0.2, 0.3)), 5.0,  # type: ignore[arg-type]
                            tuple(math.radians(a) for a in (0.02, 0.02, 0.02))),  # type: ignore[arg-type]
)
MODELS = {"gps_ekf": GPS_EKF}


class _Process:
    """The three axes of one ErrorModel."""

    def __init__(self, model: ErrorModel, first: list) -> None:
        self.m = model
        self.bias = [model.bias_std[i] * first[i] for i in range(3)]
        self._dt = -1.0
        self._phi = self._q = 0.0

    def step(self, dt_s: float, r: list) -> Vec3:
        """Advance the bias by dt_s with r[0:3] and add white noise r[3:6]."""
        m = self.m
        b = self.bias
        if dt_s > 0.0:
            if dt_s != self._dt:
                self._dt = dt_s
                self._phi = math.exp(-dt_s / m.bias_time_constant_s)
                self._q = math.sqrt(1.0 - self._phi * self._phi)
            phi, q, sd = self._phi, self._q, m.bias_std
            b[0] = phi * b[0] + sd[0] * q * r[0]
            b[1] = phi * b[1] + sd[1] * q * r[1]
            b[2] = phi * b[2] + sd[2] * q * r[2]
        w = m.white_std
        return (b[0] + w[0] * r[3], b[1] + w[1] * r[4], b[2] + w[2] * r[5])


class EstimateErrorProcesses:
    """The model's three processes; every number a float or an array of shape (N,)."""

    def __init__(self, model: EstimatorModel, first: list) -> None:
        """`first`: 9 standard normals (position, velocity, attitude), the biases' start."""
        self._pos = _Process(model.position_m, first[0:3])
        self._vel = _Process(model.velocity_m_s, first[3:6])
        self._att = _Process(model.attitude_rad, first[6:9])
        self.last: tuple[Vec3, Vec3, Vec3] | None = None  # (pos, vel, attitude) errors

    def apply(self, dt_s: float, r: list, pos: Vec3, vel: Vec3, q: Quat
              ) -> tuple[Vec3, Vec3, Quat]:
        """The estimate of the true (pos, vel, q) dt_s after the last, with 18 normals r."""
        ep = self._pos.step(dt_s, r[0:6])
        ev = self._vel.step(dt_s, r[6:12])
        ea = self._att.step(dt_s, r[12:18])
        self.last = (ep, ev, ea)
        # q (x) exp(e_att / 2): the estimated body axes turned by e_att from the true ones.
        q_est = qm.normalize(qm.multiply(q, _small_rotation(ea)))
        return ((pos[0] + ep[0], pos[1] + ep[1], pos[2] + ep[2]),
                (vel[0] + ev[0], vel[1] + ev[1], vel[2] + ev[2]), q_est)


class EstimateErrors:
    """Draws the estimate's errors once per sample (`apply`), from its own generator."""

    _BATCH = 18 * 256

    def __init__(self, model: EstimatorModel, rng: np.random.Generator) -> None:
        self._rng = rng
        self._proc = EstimateErrorProcesses(model, rng.standard_normal(9).tolist())
        self._buf: list[float] = []
        self._i = 0
        self._t: float | None = None

    @property
    def last(self) -> tuple[Vec3, Vec3, Vec3] | None:
        return self._proc.last

    def _normals(self) -> list[float]:
        if self._i + 18 > len(self._buf):
            self._buf = self._rng.standard_normal(self._BATCH).tolist()
            self._i = 0
        i = self._i
        self._i = i + 18
        return self._buf[i:i + 18]

    def apply(self, t_s: float, pos: Vec3, vel: Vec3, q: Quat) -> tuple[Vec3, Vec3, Quat]:
        """The estimate at `t_s` of the true (pos, vel, q)."""
        dt = 0.0 if self._t is None else t_s - self._t
        self._t = t_s
        return self._proc.apply(dt, self._normals(), pos, vel, q)


def _small_rotation(e: Vec3) -> Quat:
    """exp([0, e / 2]): the rotation by |e| about e / |e|."""
    a = ew.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    if not ew.is_batch(a):
        if a == 0.0:
            return qm.IDENTITY
        s = math.sin(0.5 * a) / a
    else:  # per element: sin(a/2)/a -> 1/2 at a = 0, the limit (and the identity)
        safe = ew.where(a == 0.0, 1.0, a)
        s = ew.where(a == 0.0, 0.5, ew.sin(0.5 * safe) / safe)
    return (ew.cos(0.5 * a), e[0] * s, e[1] * s, e[2] * s)
