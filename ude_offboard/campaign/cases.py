"""The cases of a campaign: each drawn from its own seed, so a case does not depend on which
shard, worker or backend flies it (docs/design.md §14).

Case k uses three generators, SeedSequence(seed, spawn_key=(k, s)): s = 0 draws its
parameters (a fixed number of uniforms and normals, always all of them, in a fixed order:
what a distribution of the file does not use is drawn anyway, so enabling one leaves the
others' values alone), s = 1 its gusts, s = 2 its sensor noise and s = 3 its estimator's
errors (9 normals for the biases' start, then 18 per period), in blocks of
NOISE_BLOCK_STEPS control periods.

Distributions (spec.py names the keys):
- attitude uniform on SO(3): Shoemake's method, q = (sqrt(u1) cos(2 pi u3), sqrt(1 - u1)
  sin(2 pi u2), sqrt(1 - u1) cos(2 pi u2), sqrt(u1) sin(2 pi u3)) (uniform on S^3);
- body rate, CoM offset, constant force and torque, torque step: uniform in the ball of the
  given radius (direction from three normals, radius r_max u^(1/3));
- mass and each inertia axis: nominal x (1 + rel (2u - 1)); motor time constant, thrust
  scale: uniform in [lo, hi];
- mean wind: horizontal, direction uniform, speed uniform in [0, max].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ude_offboard.campaign.spec import CampaignSpec
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.vec import Vec3

NOISE_BLOCK_STEPS = 200
NOISE_WIDTH = {"gust": 3, "sensor": 12,  # position, velocity, gyro, attitude (3 each)
               "estimator": 18}  # bias and white per axis of position, velocity, attitude
_UNIFORMS = 16
_NORMALS = 15


def _rng(seed: int, k: int, stream: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(k,
                                                                                       stream))))


@dataclass(frozen=True)
class Cases:
    """Cases first..first+n-1 as arrays of shape (n,) (or floats with `scalar`)."""

    first: int
    n: int
    q_wxyz: tuple
    omega_frd_rad_s: tuple
    mass_kg: object
    inertia_kg_m2: tuple
    com_offset_frd_m: tuple
    motor_time_constant_s: object
    thrust_scale: object
    wind_mean_ned_m_s: tuple
    force_ned_n: tuple
    torque_frd_nm: tuple
    step_torque_frd_nm: tuple

    def varied(self) -> dict[str, np.ndarray]:
        """The per-case values a result row carries (and the figures plot against)."""
        w = self.wind_mean_ned_m_s
        out = {
            "tilt0_deg": np.degrees(np.arccos(np.clip(
                1.0 - 2.0 * (self.q_wxyz[1] ** 2 + self.q_wxyz[2] ** 2), -1.0, 1.0))),
            "rate0_rad_s": np.sqrt(sum(x * x for x in self.omega_frd_rad_s)),
            "mass_kg": self.mass_kg, "inertia_x_kg_m2": self.inertia_kg_m2[0],
            "inertia_y_kg_m2": self.inertia_kg_m2[1], "inertia_z_kg_m2": self.inertia_kg_m2[2],
            "com_offset_m": np.sqrt(sum(x * x for x in self.com_offset_frd_m)),
            "motor_time_constant_s": self.motor_time_constant_s,
            "thrust_scale": self.thrust_scale,
            "wind_m_s": np.sqrt(w[0] ** 2 + w[1] ** 2),
            "torque_nm": np.sqrt(sum(x * x for x in self.torque_frd_nm)),
        }
        return {k: np.broadcast_to(np.asarray(v, dtype=float), (self.n,)) for k, v in
                out.items()}

    def scalar(self, i: int) -> Cases:
        """Case first + i alone, every array entry as a float (a single flight)."""
        def f(x: object) -> object:
            if isinstance(x, tuple):
                return tuple(f(v) for v in x)
            return float(np.asarray(x).reshape(-1)[i]) if np.ndim(x) else float(x)  # type: ignore[arg-type]
        return Cases(self.first + i, 1, *(f(getattr(self, n)) for n in (
            "q_wxyz", "omega_frd_rad_s", "mass_kg", "inertia_kg_m2", "com_offset_frd_m",
            "motor_time_constant_s", "thrust_scale", "wind_mean_ned_m_s", "force_ned_n",
            "torque_frd_nm", "step_torque_frd_nm")))


def _ball(z: np.ndarray, u: np.ndarray, r_max: float) -> tuple:
    n = np.sqrt((z * z).sum(axis=1))
    n = np.where(n > 0.0, n, 1.0)
    r = r_max * np.cbrt(u)
    return tuple(r * z[:, i] / n for i in range(3))


def draw_cases(spec: CampaignSpec, vehicle: VehicleParams, first: int, n: int) -> Cases:
    """Cases first..first+n-1 of the campaign, for the nominal `vehicle`."""
    u = np.empty((n, _UNIFORMS))
    z = np.empty((n, _NORMALS))
    for i in range(n):
        rng = _rng(spec.seed, first + i, 0)
        u[i] = rng.random(_UNIFORMS)
        z[i] = rng.standard_normal(_NORMALS)
    ini, unc, dis = spec.initial, spec.uncertainty, spec.disturbance
    if ini.attitude == "uniform":
        a, b = np.sqrt(1.0 - u[:, 0]), np.sqrt(u[:, 0])
        t2, t3 = 2.0 * math.pi * u[:, 1], 2.0 * math.pi * u[:, 2]
        q = (b * np.cos(t3), a * np.sin(t2), a * np.cos(t2), b * np.sin(t3))
    else:
        q = (np.ones(n), np.zeros(n), np.zeros(n), np.zeros(n))
    omega = _ball(z[:, 0:3], u[:, 3], ini.body_rate_max_rad_s)
    m0, j0 = vehicle.mass_kg, vehicle.inertia_kg_m2
    mass = m0 * (1.0 + unc.mass_rel * (2.0 * u[:, 4] - 1.0))
    inertia = tuple(j0[i] * (1.0 + unc.inertia_rel * (2.0 * u[:, 5 + i] - 1.0))
                    for i in range(3))
    com = _ball(z[:, 3:6], u[:, 8], unc.com_offset_max_m)
    com = (com[0], com[1], com[2])
    tau_lo, tau_hi = unc.motor_time_constant_s or (vehicle.motor_time_constant_s,) * 2
    tau_m = tau_lo + (tau_hi - tau_lo) * u[:, 9]
    ts_lo, ts_hi = unc.thrust_scale
    scale = ts_lo + (ts_hi - ts_lo) * u[:, 10]
    speed = spec.wind.mean_max_m_s * u[:, 11]
    heading = 2.0 * math.pi * u[:, 12]
    wind = (speed * np.cos(heading), speed * np.sin(heading), np.zeros(n))
    force = _ball(z[:, 6:9], u[:, 13], dis.force_max_n)
    torque = _ball(z[:, 9:12], u[:, 14], dis.torque_max_nm)
    step = _ball(z[:, 12:15], u[:, 15], dis.step_torque_max_nm)
    return Cases(first, n, q, omega, mass, inertia, com, tau_m, scale, wind, force, torque,
                 step)


class NoiseStreams:
    """The gust, sensor and estimator normals of cases first..first+n-1, block by block."""

    def __init__(self, spec: CampaignSpec, first: int, n: int, gusts: bool, sensors: bool,
                 estimator: bool = False) -> None:
        self.n = n
        self._gen = {name: [_rng(spec.seed, first + i, s) for i in range(n)]
                     for name, s, on in (("gust", 1, gusts), ("sensor", 2, sensors),
                                         ("estimator", 3, estimator)) if on}
        self._block: dict[str, np.ndarray] = {}
        self._start = -1

    def at(self, step: int, name: str) -> np.ndarray | None:
        """The normals for control step `step`: shape (width, n), or None when off."""
        if name not in self._gen:
            return None
        start = step - step % NOISE_BLOCK_STEPS
        if start != self._start:
            self._start = start
            for key, gens in self._gen.items():
                width = NOISE_WIDTH[key]
                # (n, block, width) -> (block, width, n)
                self._block[key] = np.stack([g.standard_normal((NOISE_BLOCK_STEPS, width))
                                             for g in gens], axis=2)
        return self._block[name][step - start]

    def _first(self, name: str, width: int) -> np.ndarray | None:
        gens = self._gen.get(name)
        if gens is None:
            return None
        return np.stack([g.standard_normal(width) for g in gens], axis=1)

    def start_gusts(self) -> Vec3 | None:
        """The stationary start of the gusts: one more normal triple per case, drawn first."""
        z = self._first("gust", 3)
        return None if z is None else (z[0], z[1], z[2])

    def start_estimator(self) -> np.ndarray | None:
        """The biases' stationary start, (9, n) normals drawn first from their stream."""
        return self._first("estimator", 9)
