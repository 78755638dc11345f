"""Simulated sensors: IMU (specific force, gyro), position, velocity and attitude.

The accelerometer measures the specific force in the body frame,
    a_B = q* (x) [0, dv/dt - g] (x) q,
with dv/dt the total acceleration of eq (2) as the integrator computed it
(`sim_vehicle.dynamics.acceleration_ned`), taken at the centre of mass (the lever arm of a
payload-shifted CoM, 3.5 mm for the 6 g coin, is ignored). So a hover at F = m g reads
exactly (0, 0, -g); free fall reads 0 (the toss recovery's launch detection, paper
Section V.C Case I, waits for |a| < 3 m/s^2); at rest on the ground or held in the hand
the ground's or hand's reaction is sensed: -g rotated into the body (|a| = g). The gyro
reads omega (FRD) of eq (4).

Optional, all off by default and seeded: white noise (per-axis standard deviation), a
constant bias on the accelerometer and gyro, and a one-sample delay (the sample returned is
the one taken one control period earlier, stamped with the current time: the data is late,
the stamp does not show it). The attitude is passed through exact (it stands for the
flight stack's estimate), unless `estimator` names an estimator's error model
(sim_vehicle/estimator.py): then position, velocity and attitude are the estimate, truth
plus that model's slowly wandering, seeded errors (drawn from their own generator, so
they do not change the other noise), and the white noise above comes on top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicle.estimator import ESTIMATORS, MODELS, EstimateErrors
from ude_offboard.control.params import check_nonnegative
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.types import Measurement
from ude_offboard.control.vec import ZERO3, Vec3
from ude_offboard.errors import ConfigError


@dataclass(frozen=True, slots=True)
class SensorSample:
    """One sample of what the vehicle senses, stamped with the vehicle time t_s (s).

    The fields after t_s are those of the control core's `Measurement`, with the same names,
    units and frames (NED position and velocity, body FRD rates and specific force, the
    body -> NED quaternion scalar first), so `to_measurement()` is the one conversion."""

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    q_wxyz: Quat
    omega_frd_rad_s: Vec3
    accel_frd_m_s2: Vec3

    def to_measurement(self) -> Measurement:
        """The sample as the cascade's input (`Cascade.update(dt_s, meas, ref)`)."""
        return Measurement(self.pos_ned_m, self.vel_ned_m_s, self.q_wxyz,
                           self.omega_frd_rad_s, self.accel_frd_m_s2)


def _vec3(key: str, value: object) -> Vec3:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ConfigError(key, "a list of 3 numbers", value)
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{key}[{i}]", "a finite number", v)
    return (float(value[0]), float(value[1]), float(value[2]))


@dataclass(frozen=True)
class SensorParams:
    """The `[sensors]` table."""

    accel_noise_std_m_s2: float = 0.0
    gyro_noise_std_rad_s: float = 0.0
    pos_noise_std_m: float = 0.0
    vel_noise_std_m_s: float = 0.0
    accel_bias_m_s2: Vec3 = ZERO3
    gyro_bias_rad_s: Vec3 = ZERO3
    delay_samples: int = 0
    estimator: str = "none"  # or "gps_ekf": sim_vehicle/estimator.py

    def __post_init__(self) -> None:
        p = "sensors."
        for key in ("accel_noise_std_m_s2", "gyro_noise_std_rad_s", "pos_noise_std_m",
                    "vel_noise_std_m_s"):
            object.__setattr__(self, key, check_nonnegative(p + key, getattr(self, key)))
        for key in ("accel_bias_m_s2", "gyro_bias_rad_s"):
            object.__setattr__(self, key, _vec3(p + key, getattr(self, key)))
        d = self.delay_samples
        if isinstance(d, bool) or not isinstance(d, int) or d not in (0, 1):
            raise ConfigError(p + "delay_samples", "0 or 1", d)
        if self.estimator not in ESTIMATORS:
            raise ConfigError(p + "estimator", " or ".join(map(repr, ESTIMATORS)), self.estimator)

    @property
    def noisy(self) -> bool:
        return (self.accel_noise_std_m_s2 > 0.0 or self.gyro_noise_std_rad_s > 0.0
                or self.pos_noise_std_m > 0.0 or self.vel_noise_std_m_s > 0.0)


def specific_force_frd(q: Quat, accel_ned: Vec3, gravity_m_s2: float) -> Vec3:
    """q* (x) [0, a - g] (x) q: what an accelerometer at the CoM reads."""
    q0, q1, q2, q3 = q
    x, y, z = accel_ned[0], accel_ned[1], accel_ned[2] - gravity_m_s2
    # R(q)^T v, written out.
    return (
        (1.0 - 2.0 * (q2 * q2 + q3 * q3)) * x + 2.0 * (q1 * q2 + q0 * q3) * y
        + 2.0 * (q1 * q3 - q0 * q2) * z,
        2.0 * (q1 * q2 - q0 * q3) * x + (1.0 - 2.0 * (q1 * q1 + q3 * q3)) * y
        + 2.0 * (q2 * q3 + q0 * q1) * z,
        2.0 * (q1 * q3 + q0 * q2) * x + 2.0 * (q2 * q3 - q0 * q1) * y
        + (1.0 - 2.0 * (q1 * q1 + q2 * q2)) * z,
    )


class Sensors:
    """Turns the true state into SensorSamples (noise, bias, delay per SensorParams)."""

    _BATCH = 12 * 256

    def __init__(self, params: SensorParams, rng: np.random.Generator,
                 gravity_m_s2: float = 9.81,
                 estimator_rng: np.random.Generator | None = None) -> None:
        self.params = params
        self._noisy = params.noisy
        self._rng = rng
        self._g = gravity_m_s2
        self._noise: list[float] = []
        self._i = 0
        self._last: SensorSample | None = None
        self.estimate: EstimateErrors | None = None
        if params.estimator != "none":
            if estimator_rng is None:
                estimator_rng = np.random.Generator(np.random.PCG64(rng.integers(1 << 62)))
            self.estimate = EstimateErrors(MODELS[params.estimator], estimator_rng)

    def _normals(self) -> list[float]:
        i = self._i
        if i + 12 > len(self._noise):
            self._noise = self._rng.standard_normal(self._BATCH).tolist()
            i = 0
        self._i = i + 12
        return self._noise[i:i + 12]

    def measure(self, t_s: float, pos: Vec3, vel: Vec3, q: Quat, omega: Vec3,
                accel_ned: Vec3) -> SensorSample:
        """Take a sample of the true state now; returns it, or the previous one if delayed."""
        p = self.params
        a = specific_force_frd(q, accel_ned, self._g)
        ab, gb = p.accel_bias_m_s2, p.gyro_bias_rad_s
        a = (a[0] + ab[0], a[1] + ab[1], a[2] + ab[2])
        w = (omega[0] + gb[0], omega[1] + gb[1], omega[2] + gb[2])
        if self._noisy:
            n = self._normals()
            sa, sg, sp, sv = (p.accel_noise_std_m_s2, p.gyro_noise_std_rad_s, p.pos_noise_std_m,
                              p.vel_noise_std_m_s)
            a = (a[0] + sa * n[0], a[1] + sa * n[1], a[2] + sa * n[2])
            w = (w[0] + sg * n[3], w[1] + sg * n[4], w[2] + sg * n[5])
            pos = (pos[0] + sp * n[6], pos[1] + sp * n[7], pos[2] + sp * n[8])
            vel = (vel[0] + sv * n[9], vel[1] + sv * n[10], vel[2] + sv * n[11])
        if self.estimate is not None:
            pos, vel, q = self.estimate.apply(t_s, pos, vel, q)
        sample = SensorSample(t_s, pos, vel, q, w, a)
        if p.delay_samples == 0:
            return sample
        old = self._last if self._last is not None else sample
        self._last = sample
        return SensorSample(t_s, old.pos_ned_m, old.vel_ned_m_s, old.q_wxyz,
                            old.omega_frd_rad_s, old.accel_frd_m_s2)
