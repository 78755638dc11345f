"""Disturbances of the plant: the d_xi of eq (2) and the d_q of eq (4), plus model errors.

Wind (paper Section V.C, Case II: a fan, 1.6 m/s mean at the hover point). The air velocity is
a mean vector plus gusts; each gust axis is a first-order Gauss-Markov (Dryden-like) process
with standard deviation sigma_i and correlation time T_g, sampled exactly at the physics step:
    g_{k+1} = e^{-h/T_g} g_k + sigma_i sqrt(1 - e^{-2h/T_g}) n_k,   n_k ~ N(0, 1), seeded.
The force on the body is drag on the air-relative velocity v_rel = v - w (NED, isotropic):
    d_xi = -c_lin v_rel - c_quad |v_rel| v_rel.
Defaults (Mambo, 63 g, about 18 cm across, frontal area ~0.01 m^2):
  c_quad = 0.006 N s^2/m^2  (1/2 rho C_d A with rho = 1.2, C_d ~ 1, A = 0.01 m^2), and
  c_lin  = 0.008 N s/m      (rotor drag / blade flapping, which grows with thrust; taken
                             constant at its hover value).
At 1.6 m/s that is 0.0128 + 0.0154 = 0.028 N, 4.6 % of the weight (0.618 N): a steady lean
of about 2.6 deg, and a free-fall terminal speed of about 9.5 m/s.

Payload (Case III: "a coin with the weight of 6 g ... added to the side", changing weight and
inertia, mostly about b1). A point mass m_p at body offset r_p from the geometric centre
(where the rotors' thrust and torques are referred). The dynamics (1)-(4) stay about the new
centre of mass r_c = m_p r_p / (m + m_p), with
  mass  m' = m + m_p,
  J'    = J + m |r_c|^2 I - m r_c r_c^T + m_p (|r_p - r_c|^2 I - (r_p - r_c)(r_p - r_c)^T)
          (parallel axis theorem: adds products of inertia for an offset with two components),
  and the thrust, acting at the geometric centre (-r_c from the CoM), adds the torque
  tau_c = (-r_c) x (0, 0, -F) = r_c x (0, 0, F)  (body frame, every step).
In hover (F = m' g) tau_c = m_p g (r_p,y, -r_p,x, 0): the gravity torque r_p x m_p g of the
coin about the geometric centre, as a vehicle trimmed about its geometric centre feels it.
The default coin sits on the right side: r_p = (0, 0.04, 0) m, giving 2.35e-3 N m of roll
torque in hover (9 % of the roll authority), Jxx and Jzz + m m_p / (m + m_p) r_p,y^2
= +8.8e-6 kg m^2 (+15 % and +9 %), Jyy unchanged.

Fan jet (optional, `jet_width_m` > 0): the paper's wind field is "time-varying and
location-dependent". The mean wind then blows along an axis through `jet_axis_point_ned_m`
(default the anemometer point (0, 0, -1) m) in the direction of `mean_ned_m_s`, with the
speed falling off across the axis as exp(-d^2 / (2 width^2)), d the distance from the axis;
gusts add on top everywhere.

Injections (Case III: "input step disturbances with the magnitude of 0.002 N m are added to
the roll and pitch directions at t = 20 s"): steps or ramps of force (NED, N, into d_xi) or
torque (FRD, N m, into d_q), active for start_s <= t < end_s, reaching `value` after ramp_s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ude_offboard.control import elementwise as ew
from ude_offboard.control.elementwise import Real
from ude_offboard.control.params import check_nonnegative, check_positive, check_vec3
from ude_offboard.control.vec import ZERO3, Vec3
from ude_offboard.errors import ConfigError

Mat3 = tuple[Vec3, Vec3, Vec3]

DEFAULT_DRAG_LINEAR_N_S_M = 0.008
DEFAULT_DRAG_QUADRATIC_N_S2_M2 = 0.006


def _finite_vec3(key: str, value: object) -> Vec3:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ConfigError(key, "a list of 3 numbers", value)
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{key}[{i}]", "a finite number", v)
        out.append(float(v))
    return (out[0], out[1], out[2])


@dataclass(frozen=True)
class WindParams:
    """The `[wind]` table. No wind by default (the drag still acts on the body's motion)."""

    mean_ned_m_s: Vec3 = ZERO3
    gust_std_m_s: Vec3 = ZERO3
    gust_time_constant_s: float = 1.0
    drag_linear_n_s_m: float = DEFAULT_DRAG_LINEAR_N_S_M
    drag_quadratic_n_s2_m2: float = DEFAULT_DRAG_QUADRATIC_N_S2_M2
    jet_width_m: float = 0.0  # 0: uniform field; > 0: a fan jet of this Gaussian half-width
    jet_axis_point_ned_m: Vec3 = (0.0, 0.0, -1.0)  # the jet axis passes here along the mean

    def __post_init__(self) -> None:
        p = "wind."
        object.__setattr__(self, "jet_width_m", check_nonnegative(p + "jet_width_m",
                                                                  self.jet_width_m))
        object.__setattr__(self, "jet_axis_point_ned_m",
                           _finite_vec3(p + "jet_axis_point_ned_m", self.jet_axis_point_ned_m))
        object.__setattr__(self, "mean_ned_m_s", _finite_vec3(p + "mean_ned_m_s",
                                                              self.mean_ned_m_s))
        object.__setattr__(self, "gust_std_m_s", check_vec3(p + "gust_std_m_s",
                                                            self.gust_std_m_s, positive=False))
        object.__setattr__(self, "gust_time_constant_s",
                           check_positive(p + "gust_time_constant_s", self.gust_time_constant_s))
        for key in ("drag_linear_n_s_m", "drag_quadratic_n_s2_m2"):
            object.__setattr__(self, key, check_nonnegative(p + key, getattr(self, key)))
        if self.jet_width_m > 0.0 and not any(self.mean_ned_m_s):
            raise ConfigError(p + "jet_width_m", "0 when mean_ned_m_s is zero (a jet needs a "
                              "direction)", self.jet_width_m)


def drag(c_lin: Real, c_quad: Real, rx: Real, ry: Real, rz: Real,
         sqrt: Callable[[Real], Real] = math.sqrt) -> Vec3:
    """d_xi = -c_lin v_rel - c_quad |v_rel| v_rel on the air-relative velocity v_rel =
    (rx, ry, rz) (module docstring): the one drag formula, on plain floats for the plant's
    physics sub-steps, or on arrays with `sqrt` = ew.sqrt (a batch of vehicles)."""
    k = c_lin + c_quad * sqrt(rx * rx + ry * ry + rz * rz)
    return (-k * rx, -k * ry, -k * rz)


def drag_force(w: WindParams, vel_ned_m_s: Vec3, wind_ned_m_s: Vec3) -> Vec3:
    """`drag` at body velocity v in wind w. `w` is anything with the two drag coefficients;
    floats or arrays (a batch of vehicles)."""
    return drag(w.drag_linear_n_s_m, w.drag_quadratic_n_s2_m2,
                vel_ned_m_s[0] - wind_ned_m_s[0], vel_ned_m_s[1] - wind_ned_m_s[1],
                vel_ned_m_s[2] - wind_ned_m_s[2], ew.sqrt)


def gust_coefficients(h: float, time_constant_s: float) -> tuple[float, float]:
    """(e^{-h/T_g}, sqrt(1 - e^{-2h/T_g})) of the exact Gauss-Markov step (module docstring);
    T_g a float or an array (a batch of vehicles)."""
    a = ew.exp(-h / time_constant_s)
    return a, ew.sqrt(ew.maximum(0.0, 1.0 - a * a))


def gust_step(gust: Vec3, std: Vec3, a: float, b: float, normals: Vec3) -> Vec3:
    """g_{k+1} = a g_k + b sigma n_k per axis, n_k standard normal draws."""
    g, s, n = gust, std, normals
    return (a * g[0] + b * s[0] * n[0], a * g[1] + b * s[1] * n[1], a * g[2] + b * s[2] * n[2])


class Wind:
    """Mean wind + seeded Gauss-Markov gusts, and the drag they cause."""

    _BATCH = 3 * 1024

    def __init__(self, params: WindParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self.drag_linear_n_s_m = params.drag_linear_n_s_m
        self.drag_quadratic_n_s2_m2 = params.drag_quadratic_n_s2_m2
        self._mean = params.mean_ned_m_s
        self._std = params.gust_std_m_s
        self.gusty = any(s > 0.0 for s in self._std)
        self._noise: list[float] = []
        self._i = 0
        self._h = -1.0
        self._a = 1.0
        self._b = 0.0
        self.jet = params.jet_width_m > 0.0
        if self.jet:
            m = self._mean
            speed = math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
            self._axis = (m[0] / speed, m[1] / speed, m[2] / speed)
            self._k_jet = -0.5 / (params.jet_width_m * params.jet_width_m)
            self._jet_point = params.jet_axis_point_ned_m
        if self.gusty:
            n0, n1, n2 = self._normals()
            self.gust = (self._std[0] * n0, self._std[1] * n1, self._std[2] * n2)
        else:
            self.gust = ZERO3
        self._set_velocity()

    def _normals(self) -> tuple[float, float, float]:
        i = self._i
        if i + 3 > len(self._noise):
            self._noise = self._rng.standard_normal(self._BATCH).tolist()
            i = 0
        self._i = i + 3
        z = self._noise
        return z[i], z[i + 1], z[i + 2]

    def _set_velocity(self) -> None:
        m, g = self._mean, self.gust
        self.velocity_ned_m_s: Vec3 = (m[0] + g[0], m[1] + g[1], m[2] + g[2])

    def mean_at(self, x: float, y: float, z: float) -> Vec3:
        """Mean wind at a point: uniform, or the jet's Gaussian profile across its axis."""
        m = self._mean
        if not self.jet:
            return m
        c, u = self._jet_point, self._axis
        dx, dy, dz = x - c[0], y - c[1], z - c[2]
        along = dx * u[0] + dy * u[1] + dz * u[2]
        d2 = dx * dx + dy * dy + dz * dz - along * along  # squared distance from the axis
        k = math.exp(self._k_jet * (d2 if d2 > 0.0 else 0.0))
        return (k * m[0], k * m[1], k * m[2])

    def at(self, x: float, y: float, z: float) -> Vec3:
        """Wind velocity (NED) at a point now: mean_at + gusts; also sets velocity_ned_m_s."""
        m, g = self.mean_at(x, y, z), self.gust
        self.velocity_ned_m_s = (m[0] + g[0], m[1] + g[1], m[2] + g[2])
        return self.velocity_ned_m_s

    def update(self, h: float) -> None:
        """Advance the gusts by h seconds."""
        if not self.gusty:
            return
        self.advance_gusts(h, 1)
        self._set_velocity()

    def advance_gusts(self, h: float, n: int) -> list[Vec3]:
        """Advance the gusts by n steps of h seconds; the gust after each step (what the
        plant's n physics sub-steps of a control period see, drawn in one call)."""
        if h != self._h:
            self._h = h
            self._a, self._b = gust_coefficients(h, self.params.gust_time_constant_s)
        a, b, std = self._a, self._b, self._std
        z, i, g = self._noise, self._i, self.gust
        out = []
        for _ in range(n):
            if i + 3 > len(z):
                z = self._noise = self._rng.standard_normal(self._BATCH).tolist()
                i = 0
            g = gust_step(g, std, a, b, (z[i], z[i + 1], z[i + 2]))
            i += 3
            out.append(g)
        self._i, self.gust = i, g
        return out

    def force(self, vx: float, vy: float, vz: float) -> Vec3:
        """Drag force (NED, N) at body velocity v in the current wind."""
        w = self.velocity_ned_m_s
        return drag(self.drag_linear_n_s_m, self.drag_quadratic_n_s2_m2, vx - w[0], vy - w[1],
                    vz - w[2])


@dataclass(frozen=True)
class PayloadParams:
    """The `[payload]` table: a point mass at a body offset (no payload by default)."""

    mass_kg: float = 0.0
    offset_frd_m: Vec3 = ZERO3

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass_kg", check_nonnegative("payload.mass_kg", self.mass_kg))
        object.__setattr__(self, "offset_frd_m",
                           _finite_vec3("payload.offset_frd_m", self.offset_frd_m))


COIN_6G = PayloadParams(mass_kg=0.006, offset_frd_m=(0.0, 0.04, 0.0))


@dataclass(frozen=True)
class MassProperties:
    """Body + payload: total mass, inertia about the combined CoM, CoM offset (FRD)."""

    mass_kg: float
    inertia_kg_m2: Mat3
    com_offset_frd_m: Vec3

    def thrust_torque(self, thrust_n: float) -> Vec3:
        """Torque about the CoM of the thrust acting at the geometric centre: r_c x (0,0,F)."""
        c = self.com_offset_frd_m
        return (c[1] * thrust_n, -c[0] * thrust_n, 0.0)


def _point_inertia(m: float, r: Vec3) -> Mat3:
    x, y, z = r
    return ((m * (y * y + z * z), -m * x * y, -m * x * z),
            (-m * x * y, m * (x * x + z * z), -m * y * z),
            (-m * x * z, -m * y * z, m * (x * x + y * y)))


def mass_properties(mass_kg: float, inertia_kg_m2: Vec3 | Mat3,
                    payload: PayloadParams | None = None) -> MassProperties:
    """Parallel-axis combination of the body (CoM at the geometric centre) and a point mass."""
    j = inertia_kg_m2
    if len(j) == 3 and all(isinstance(v, (int, float)) for v in j):
        j = ((float(j[0]), 0.0, 0.0), (0.0, float(j[1]), 0.0), (0.0, 0.0, float(j[2])))  # type: ignore[arg-type]
    if payload is None or payload.mass_kg == 0.0:
        return MassProperties(mass_kg, j, ZERO3)  # type: ignore[arg-type]
    mp, rp = payload.mass_kg, payload.offset_frd_m
    mt = mass_kg + mp
    rc = (mp * rp[0] / mt, mp * rp[1] / mt, mp * rp[2] / mt)
    jb = _point_inertia(mass_kg, rc)  # body CoM is at -r_c from the new CoM (sign irrelevant)
    jp = _point_inertia(mp, (rp[0] - rc[0], rp[1] - rc[1], rp[2] - rc[2]))
    out = tuple(tuple(j[a][b] + jb[a][b] + jp[a][b] for b in range(3)) for a in range(3))  # type: ignore[index]
    return MassProperties(mt, out, rc)  # type: ignore[arg-type]


INJECTION_KINDS = ("force", "torque")


@dataclass(frozen=True)
class Injection:
    """One `[[injection]]`: a step (ramp_s = 0) or ramp of force (NED) or torque (FRD)."""

    kind: str
    value: Vec3
    start_s: float = 0.0
    end_s: float = math.inf
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        p = "injection."
        if self.kind not in INJECTION_KINDS:
            raise ConfigError(p + "kind", f"one of {INJECTION_KINDS}", self.kind)
        object.__setattr__(self, "value", _finite_vec3(p + "value", self.value))
        object.__setattr__(self, "start_s", check_nonnegative(p + "start_s", self.start_s))
        e = self.end_s
        if isinstance(e, bool) or not isinstance(e, (int, float)) or math.isnan(e):
            raise ConfigError(p + "end_s", "a number (inf = never ends)", e)
        if not e > self.start_s:
            raise ConfigError(p + "end_s", f"> start_s = {self.start_s}", e)
        object.__setattr__(self, "end_s", float(e))
        object.__setattr__(self, "ramp_s", check_nonnegative(p + "ramp_s", self.ramp_s))

    def scale(self, t_s: float) -> float:
        """0 before start and from end on, 1 after the ramp, linear in between."""
        if t_s < self.start_s or t_s >= self.end_s:
            return 0.0
        if self.ramp_s > 0.0:
            return min(1.0, (t_s - self.start_s) / self.ramp_s)
        return 1.0


class Injections:
    """The scheduled force and torque injections, summed."""

    def __init__(self, items: tuple[Injection, ...] = ()) -> None:
        self.items = tuple(items)
        self._forces = tuple(i for i in self.items if i.kind == "force")
        self._torques = tuple(i for i in self.items if i.kind == "torque")

    @staticmethod
    def _sum(items: tuple[Injection, ...], t_s: float) -> Vec3:
        x = y = z = 0.0
        for i in items:
            s = i.scale(t_s)
            if s != 0.0:
                x += s * i.value[0]
                y += s * i.value[1]
                z += s * i.value[2]
        return (x, y, z)

    def force_ned_n(self, t_s: float) -> Vec3:
        return self._sum(self._forces, t_s) if self._forces else ZERO3

    def torque_frd_nm(self, t_s: float) -> Vec3:
        return self._sum(self._torques, t_s) if self._torques else ZERO3
