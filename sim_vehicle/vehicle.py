"""Rotors, mixer and motor lag of an X quadrotor: what turns (F, tau) of eqs (2) and (4) into
four rotor thrusts and back.

Rotor numbering and layout (PX4 quad X, FRD body frame, arm length L, a = L sin 45 deg):

    rotor  position (x, y)   spin (seen from above)   yaw reaction on the body
    1      (+a, +a)  front-right   CCW                +k T1  (nose right)
    2      (-a, -a)  back-left     CCW                +k T2
    3      (+a, -a)  front-left    CW                 -k T3
    4      (-a, +a)  back-right    CW                 -k T4

A rotor thrust T_i acts along -b3 at r_i, so its torque is r_i x (0, 0, -T_i) = (-y_i T_i,
x_i T_i, 0); k = `rotor_torque_per_thrust_m` is the drag-torque / thrust ratio. Hence the
allocation matrix B, [F, tau1, tau2, tau3] = B [T1, T2, T3, T4]:

    F    =   T1 + T2 + T3 + T4
    tau1 = a(-T1 + T2 + T3 - T4)
    tau2 = a( T1 - T2 + T3 - T4)
    tau3 = k( T1 + T2 - T3 - T4)

whose rows are orthogonal, so B^-1 = B^T diag(1/4, 1/(4a^2), 1/(4a^2), 1/(4k^2)).

Saturation priority (like PX4's mixer with airmode for roll and pitch): roll and pitch torque
first, then collective thrust, then yaw.
1. The roll/pitch part alone must fit in the rotor range: if it does not, it is scaled down
   (direction kept) until it does -> `roll_pitch` saturated.
2. The collective thrust is shifted (down or, as airmode does, up) just enough for every
   rotor to fit -> `thrust` saturated.
3. Yaw gets what headroom is left, clipped (sign kept) -> `yaw` saturated.
Commands that fit are passed through unchanged, so `mix` and `unmix` round-trip exactly;
only a command that cannot be realised goes through steps 1-3.

Motors: a first-order lag per rotor, dT/dt = (T_cmd - T) / tau_m (tau_m =
`motor_time_constant_s`), integrated exactly for a command held over a step.

Batches: `Mixer.mix` and `motor_lag_factor` take numpy arrays of shape (N,) in place of
floats (N vehicles, docs/design.md §14); the priority steps then act per element, and the
Saturation's flags are masks.

Any vehicle: every number here comes from the `[vehicle]` table of a config file (the same
file the companion flies with: `vehicle_from_config`), e.g. the Mambo of configs/mambo.toml
or PX4's SIH quadrotor of configs/px4_sih_quadx.toml.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ude_offboard.config import bundled_config, read_toml
from ude_offboard.control import elementwise as ew
from ude_offboard.control.params import VehicleParams, record_from_table
from ude_offboard.control.vec import Vec3

Rotors = tuple[float, float, float, float]

# Rotor order 1..4 (PX4 quad X): (x sign, y sign, yaw sign).
ROTOR_LAYOUT: tuple[tuple[int, int, int], ...] = ((1, 1, 1), (-1, -1, 1), (1, -1, -1),
                                                  (-1, 1, -1))


@dataclass(frozen=True, slots=True)
class Saturation:
    """Which limit a mix hit (all False: the command was realised exactly)."""

    roll_pitch: bool = False
    thrust: bool = False
    yaw: bool = False
    rotor: bool = False  # a directly commanded rotor thrust was clipped (step_rotors)

    @property
    def any(self) -> bool:
        return self.roll_pitch or self.thrust or self.yaw or self.rotor

    def as_dict(self) -> dict[str, bool]:
        return {"roll_pitch": self.roll_pitch, "thrust": self.thrust, "yaw": self.yaw,
                "rotor": self.rotor}


NO_SATURATION = Saturation()


def vehicle_from_config(config: str | Path) -> VehicleParams:
    """The `[vehicle]` table of a config file: a path, or a bundled config's name
    ("mambo", "px4_sih_quadx"); only that table is read (no gain preset is needed to fly
    the simulated vehicle). ConfigError naming the key on anything wrong."""
    p = Path(config)
    path = p if p.suffix == ".toml" or p.exists() else bundled_config(str(config))
    doc = read_toml(path)
    return record_from_table(VehicleParams, "vehicle", doc.get("vehicle"))  # type: ignore[return-value]


class Mixer:
    """(thrust, torque) <-> rotor thrusts for the X layout above, with the rotor limits."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.a = vehicle.arm_length_m * math.sqrt(0.5)
        self.k = vehicle.rotor_torque_per_thrust_m
        self.t_min = vehicle.rotor_thrust_min_n
        self.t_max = vehicle.rotor_thrust_max_n

    @property
    def matrix(self) -> tuple[Rotors, Rotors, Rotors, Rotors]:
        """The allocation matrix B: [F, tau1, tau2, tau3] = B [T1, T2, T3, T4]."""
        a, k = self.a, self.k
        return ((1.0, 1.0, 1.0, 1.0), (-a, a, a, -a), (a, -a, a, -a), (k, k, -k, -k))

    @property
    def inverse_matrix(self) -> tuple[Rotors, Rotors, Rotors, Rotors]:
        """B^-1 = B^T diag(1/4, 1/(4 a^2), 1/(4 a^2), 1/(4 k^2))."""
        b = self.matrix
        d = (0.25, 0.25 / (self.a * self.a), 0.25 / (self.a * self.a), 0.25 / (self.k * self.k))
        return tuple(tuple(b[j][i] * d[j] for j in range(4)) for i in range(4))  # type: ignore[return-value]

    def unmix(self, rotors: Rotors) -> tuple[float, Vec3]:
        """B [T1..T4] -> (thrust F, torque tau FRD)."""
        t1, t2, t3, t4 = rotors
        a, k = self.a, self.k
        return (t1 + t2 + t3 + t4,
                (a * (-t1 + t2 + t3 - t4), a * (t1 - t2 + t3 - t4), k * (t1 + t2 - t3 - t4)))

    def mix_unlimited(self, thrust_n: float, torque_frd_nm: Vec3) -> Rotors:
        """B^-1 [F, tau]: the exact rotor thrusts, ignoring limits."""
        c = 0.25 * thrust_n
        r = 0.25 * torque_frd_nm[0] / self.a
        p = 0.25 * torque_frd_nm[1] / self.a
        y = 0.25 * torque_frd_nm[2] / self.k
        d1 = p - r
        d2 = p + r
        return (c + d1 + y, c - d1 + y, c + d2 - y, c - d2 - y)

    def mix(self, thrust_n: float, torque_frd_nm: Vec3) -> tuple[Rotors, Saturation]:
        """Rotor thrusts within [min, max] with the priority of the module docstring."""
        lo, hi = self.t_min, self.t_max
        span = hi - lo
        r = 0.25 * torque_frd_nm[0] / self.a
        p = 0.25 * torque_frd_nm[1] / self.a
        y = 0.25 * torque_frd_nm[2] / self.k
        c = 0.25 * thrust_n
        if c.__class__ is np.ndarray:
            return self._mix_batch(c, r, p, y)
        if not (math.isfinite(c) and math.isfinite(r) and math.isfinite(p) and math.isfinite(y)):
            return (lo, lo, lo, lo), Saturation(True, True, True)
        # Roll/pitch parts per rotor: (-r + p, r - p, r + p, -r - p).
        d1 = p - r
        d2 = p + r
        out = (c + d1 + y, c - d1 + y, c + d2 - y, c - d2 - y)
        if min(out) >= lo and max(out) <= hi:
            return out, NO_SATURATION  # realisable: exact
        half = max(abs(d1), abs(d2))  # the roll/pitch spread is 2 * half
        sat_rp = 2.0 * half > span
        if sat_rp:
            s = 0.5 * span / half
            d1 *= s
            d2 *= s
            half = 0.5 * span
        sat_t = False
        c_lo, c_hi = lo + half, hi - half
        if c < c_lo:
            c, sat_t = c_lo, True
        elif c > c_hi:
            c, sat_t = c_hi, True
        out, sat_y = self._yaw_into_headroom(c, d1, d2, y)
        if sat_rp or sat_t or sat_y:
            return out, Saturation(sat_rp, sat_t, sat_y)  # type: ignore[return-value]
        return out, NO_SATURATION  # type: ignore[return-value]

    def _yaw_into_headroom(self, c: float, d1: float, d2: float, y: float
                           ) -> tuple[Rotors, bool]:
        """Step 3 of the priority (module docstring): floats or arrays."""
        lo, hi = self.t_min, self.t_max
        b1, b2, b3, b4 = c + d1, c - d1, c + d2, c - d2
        # Yaw headroom: rotors 1, 2 take +y, rotors 3, 4 take -y.
        mn, mx = ew.minimum, ew.maximum
        y_hi = mn(mn(hi - b1, hi - b2), mn(b3 - lo, b4 - lo))
        y_lo = mx(mx(lo - b1, lo - b2), mx(b3 - hi, b4 - hi))
        above, below = y > y_hi, y < y_lo
        y = ew.where(above, mx(y_hi, 0.0), ew.where(below, mn(y_lo, 0.0), y))
        out = (b1 + y, b2 + y, b3 - y, b4 - y)
        out = tuple(ew.clip(v, lo, hi) for v in out)  # rounding only
        return out, above | below  # type: ignore[return-value]

    def _mix_batch(self, c: np.ndarray, r: np.ndarray, p: np.ndarray, y: np.ndarray
                   ) -> tuple[Rotors, Saturation]:
        """`mix` for N vehicles: each branch of the priority as a per-element selection."""
        lo, hi = self.t_min, self.t_max
        span = hi - lo
        d1 = p - r
        d2 = p + r
        exact = (c + d1 + y, c - d1 + y, c + d2 - y, c - d2 - y)
        fits = ((np.minimum(np.minimum(exact[0], exact[1]), np.minimum(exact[2], exact[3])) >= lo)
                & (np.maximum(np.maximum(exact[0], exact[1]),
                              np.maximum(exact[2], exact[3])) <= hi))
        if fits.all():
            return exact, Saturation(fits ^ True, fits ^ True, fits ^ True)
        half = np.maximum(abs(d1), abs(d2))
        sat_rp = 2.0 * half > span
        s = np.where(sat_rp, 0.5 * span / np.where(sat_rp, half, 1.0), 1.0)
        d1, d2 = d1 * s, d2 * s
        half = np.where(sat_rp, 0.5 * span, half)
        c_lo, c_hi = lo + half, hi - half
        sat_t = (c < c_lo) | (c > c_hi)
        c = np.minimum(np.maximum(c, c_lo), c_hi)
        out, sat_y = self._yaw_into_headroom(c, d1, d2, y)
        bad = ~np.isfinite(c + r + p + y)  # as `mix`: every rotor at its minimum
        rotors = tuple(np.where(bad, lo, np.where(fits, e, v)) for e, v in zip(exact, out,
                                                                           strict=True))
        keep = fits ^ True
        return rotors, Saturation((sat_rp & keep) | bad, (sat_t & keep) | bad,  # type: ignore[return-value]
                                  (sat_y & keep) | bad)

    def clip(self, rotors: Rotors) -> tuple[Rotors, Saturation]:
        """Directly commanded rotor thrusts clipped to [min, max] (NaN -> min)."""
        lo, hi = self.t_min, self.t_max
        out = tuple(hi if v > hi else v if v >= lo else lo for v in rotors)
        if out != tuple(rotors):
            return out, Saturation(rotor=True)  # type: ignore[return-value]
        return out, NO_SATURATION  # type: ignore[return-value]


def motor_lag_factor(h: float, tau_s: float) -> float:
    """1 - exp(-h / tau_m): the fraction of the way to its command a rotor covers in h
    (1 for no lag, tau_m <= 0); tau_m a float or an array."""
    if tau_s.__class__ is np.ndarray:
        lagged = tau_s > 0.0
        return np.where(lagged, 1.0 - np.exp(-h / np.where(lagged, tau_s, 1.0)), 1.0)
    return 1.0 if tau_s <= 0.0 else 1.0 - math.exp(-h / tau_s)


def motor_lag_step(thrusts: Rotors, cmd: Rotors, a: float) -> Rotors:
    """The exact first-order step of every rotor toward its held command."""
    t1, t2, t3, t4 = thrusts
    c1, c2, c3, c4 = cmd
    return (t1 + a * (c1 - t1), t2 + a * (c2 - t2), t3 + a * (c3 - t3), t4 + a * (c4 - t4))


class Motors:
    """Four first-order motor lags (exact discretization for a held command)."""

    def __init__(self, vehicle: VehicleParams, initial: Rotors = (0.0, 0.0, 0.0, 0.0)) -> None:
        self.tau_s = vehicle.motor_time_constant_s
        self.thrusts_n: Rotors = tuple(float(v) for v in initial)  # type: ignore[assignment]
        self._h = -1.0
        self._alpha = 1.0

    def alpha(self, h: float) -> float:
        """Fraction of the remaining step a rotor covers in h: 1 - exp(-h / tau_m)."""
        if h != self._h:
            self._h = h
            self._alpha = motor_lag_factor(h, self.tau_s)
        return self._alpha

    def update(self, h: float, cmd: Rotors) -> Rotors:
        self.thrusts_n = motor_lag_step(self.thrusts_n, cmd, self.alpha(h))
        return self.thrusts_n
