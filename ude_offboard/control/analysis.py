"""Linearized closed-loop analysis of the UDE cascade: poles and phase margins per axis.

Small-angle linearization about hover, one axis at a time (the laws are diagonal):

horizontal axis (x with pitch, y with roll; theta = tilt toward +axis, a = g theta):
    position UDE (12):  e = -x, e_v = -v;  w = k1 e + k2 e_v;  u = w + (I + e_v)/T_xi;  I' = w
    thrust vectoring (13): theta_r = u / g
    reference model (14): 2 q~0 q~v ~ theta_m - theta_r, so
        theta_m'' = -a_m1 (theta_m - theta_r) - a_m2 theta_m'       (a_m1 / (s^2 + a_m2 s + a_m1))
    attitude UDE (31): q_ev ~ (theta - theta_m)/2 =: e_q/2, alpha = c1 e_q, z2 = e_q' + c1 e_q,
        w_q = c2 z2 + e_q/4,  tau/J = theta_m'' - w_q - (I_q + z2)/T_q,  I_q' = w_q
    actuator: first-order lag tau_a' = (tau - tau_a)/T_m and a delay (the zero-order hold,
        half a control period; Pade approximant), then theta'' = tau_a / J, x'' = g theta.
vertical axis: the same position law with z'' = u through the thrust lag and delay.
yaw: reference model + attitude UDE + lag + delay + psi'' = tau / J_z (theta_r = 0).

The loop is broken at the actuator input (the torque or thrust command) and, for x, y, at the
tilt command theta_r (the position loop around the whole attitude chain); the phase margin is
the smallest over all gain crossovers of L = -C (sI - A0)^-1 B. Poles are the eigenvalues of the
closed loop A0 + B C. Two models are reported: "ideal" (no lag, no hold: the model of the
paper's derivation) and "actuated" (the vehicle's motor lag and the 200 Hz hold).

With controller = "hybrid" the comparison law of [1] (ude_offboard/control/hybrid.py) is
linearized instead, unsaturated and with h = 1: u = (k2/m)(e_v + k1 e) and
tau = J theta_m'' - (kp/2)(theta - theta_m) - kp kd (theta' - theta_m') (no integrators).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ude_offboard.control.params import ControllerParams

AXES = ("x", "y", "z", "yaw")
FREQS_RAD_S = np.logspace(-3, 4.5, 6000)


@dataclass(frozen=True)
class AxisAnalysis:
    axis: str
    poles: tuple[complex, ...]
    stable: bool
    # Phase margins (smallest over the gain crossovers); meaningless when not `stable`.
    pm_actuator_deg: float  # loop broken at the torque / thrust command
    pm_command_deg: float  # x, y: broken at the tilt command theta_r; z, yaw: = pm_actuator
    crossover_rad_s: float  # the crossover that sets pm_actuator_deg

    @property
    def pm_deg(self) -> float:
        return min(self.pm_actuator_deg, self.pm_command_deg)

    @property
    def max_real_pole(self) -> float:
        return max(p.real for p in self.poles)


@dataclass(frozen=True)
class ModelAnalysis:
    name: str  # "ideal" | "actuated"
    lag_s: float
    delay_s: float
    axes: tuple[AxisAnalysis, ...]

    @property
    def stable(self) -> bool:
        return all(a.stable for a in self.axes)

    @property
    def min_pm_deg(self) -> float:
        return min(a.pm_deg for a in self.axes)

    def axis(self, name: str) -> AxisAnalysis:
        return next(a for a in self.axes if a.axis == name)


@dataclass(frozen=True)
class AnalysisResult:
    preset: str
    models: tuple[ModelAnalysis, ...]
    controller: str = "ude"

    @property
    def stable(self) -> bool:
        return all(m.stable for m in self.models)

    def model(self, name: str) -> ModelAnalysis:
        return next(m for m in self.models if m.name == name)

    def meets(self, pm_min_deg: float = 40.0) -> bool:
        return self.stable and all(m.min_pm_deg >= pm_min_deg for m in self.models)


def _pade(delay_s: float, order: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """State space (A, B, C, D) of the Pade approximant of exp(-s delay)."""
    # exp(-sT) ~ P(-sT) / P(sT), P(x) = sum c_k x^k, c_k = (2n-k)! n! / ((2n)! k! (n-k)!)
    n = order
    f = math.factorial
    c = [f(2 * n - k) * f(n) / (f(2 * n) * f(k) * f(n - k)) for k in range(n + 1)]
    den = [c[k] * delay_s**k for k in range(n, -1, -1)]
    num = [c[k] * (-delay_s) ** k for k in range(n, -1, -1)]
    with warnings.catch_warnings():  # tf2ss warns about the small leading coefficients
        warnings.simplefilter("ignore", signal.BadCoefficients)
        a, b, cc, d = signal.tf2ss(num, den)
    return a, b, cc, float(d[0, 0])


@dataclass
class _Loop:
    """x' = A x + B1 s1 + B2 s2 with s1 = C1 x (tilt command theta_r) and
    s2 = C2 x + D21 s1 (actuator command): the two places the loop can be cut."""

    a: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    d21: float

    def closed(self) -> np.ndarray:
        return self.a + self.b1 @ self.c1 + self.b2 @ (self.c2 + self.d21 * self.c1)

    def cut_actuator(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.a + self.b1 @ self.c1, self.b2, self.c2 + self.d21 * self.c1

    def cut_command(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.a + self.b2 @ self.c2, self.b1 + self.d21 * self.b2, self.c1


def _axis_loop(params: ControllerParams, axis: str, lag_s: float, delay_s: float) -> _Loop:
    v = params.vehicle
    g = v.gravity_m_s2
    pos, rm, att = params.position, params.reference_model, params.attitude
    names: list[str] = []

    def state(name: str) -> int:
        names.append(name)
        return len(names) - 1

    hybrid = params.controller == "hybrid"
    hp = params.hybrid
    has_position = axis != "yaw"
    j_axis = {"x": 1, "y": 0, "yaw": 2}.get(axis)  # x <- pitch, y <- roll
    if has_position:
        sp, sv = state("p"), state("v")
        si = None if hybrid else state("I")
    if j_axis is not None:
        sth_m, sw_m, sth, sw = (state(n) for n in ("theta_m", "omega_m", "theta", "omega"))
        siq = None if hybrid else state("I_q")
    s_delay = [state(f"delay{k}") for k in range(2)] if delay_s > 0.0 else []
    s_lag = state("lag") if lag_s > 0.0 else None
    n = len(names)
    a = np.zeros((n, n))
    b1 = np.zeros((n, 1))
    b2 = np.zeros((n, 1))
    c1 = np.zeros((1, n))
    c2 = np.zeros((1, n))
    d21 = 0.0
    u = np.zeros(n)  # commanded acceleration u_xi of the position law, as a row
    if has_position:
        i = {"x": 0, "y": 1, "z": 2}[axis]
        a[sp, sv] = 1.0
        if hybrid:
            # [1], unsaturated: F_xi = m (g - a_r) - k2 (v_e + k1 xi_e)  ->  u = (k2/m)(e_v + k1 e)
            kk = hp.k2[i] / v.mass_kg
            u[sp], u[sv] = -kk * hp.k1[i], -kk
        else:
            k1, k2, t_xi = pos.k1[i], pos.k2[i], pos.t_xi_s[i]
            # e = -p, e_v = -v:  w = -k1 p - k2 v;  u = w + (I - v) / T_xi;  I' = w
            a[si, sp], a[si, sv] = -k1, -k2
            u[sp], u[sv], u[si] = -k1, -k2 - 1.0 / t_xi, 1.0 / t_xi
    if j_axis is not None:
        a1, a2 = rm.a_m1[j_axis], rm.a_m2[j_axis]
        jj = v.inertia_kg_m2[j_axis]
        if axis != "yaw":
            c1[0] = u / g  # theta_r = u / g (13), small angle
        # (14): theta_m' = omega_m, omega_m' = -a1 (theta_m - theta_r) - a2 omega_m
        dwm = np.zeros(n)
        dwm[sth_m], dwm[sw_m] = -a1, -a2
        a[sth_m, sw_m] = 1.0
        a[sw_m] += dwm
        b1[sw_m, 0] = a1
        if hybrid:
            # [1] with h = 1: tau = J domega_m - kp q_ev - kp kd (omega - omega_m), q_ev ~ e_q / 2
            kp, kd = hp.kp[j_axis], hp.kd[j_axis]
            fb = np.zeros(n)
            fb[sth], fb[sth_m] = 0.5 * kp, -0.5 * kp
            fb[sw], fb[sw_m] = kp * kd, -kp * kd
            c2[0] = jj * dwm - fb
        else:
            c_1, c_2, t_q = att.c1[j_axis], att.c2[j_axis], att.t_q_s[j_axis]
            # (31): z2 = omega - omega_m + c1 e_q, w_q = c2 z2 + e_q / 4, e_q = theta - theta_m
            z2 = np.zeros(n)
            z2[sw], z2[sw_m], z2[sth], z2[sth_m] = 1.0, -1.0, c_1, -c_1
            wq = c_2 * z2
            wq[sth] += 0.25
            wq[sth_m] -= 0.25
            a[siq] += wq
            # tau = J (domega_m - w_q - (I_q + z2) / T_q); domega_m carries a1 theta_r
            c2[0] = jj * (dwm - wq - z2 / t_q)
            c2[0, siq] -= jj / t_q
        d21 = jj * a1
        a[sth, sw] = 1.0
        plant_row, plant_gain = sw, 1.0 / jj
        if axis != "yaw":
            a[sv, sth] = g  # x'' = g theta
    else:  # vertical: the thrust command's perturbation dF = -m u; z'' = -dF / m
        c2[0] = -v.mass_kg * u
        plant_row, plant_gain = sv, -1.0 / v.mass_kg
    # actuator chain: s2 -> [hold delay] -> [motor lag] -> plant
    entry = np.zeros((n, 1))  # where the chain input enters
    out = np.zeros(n)  # chain output as a row of the state ...
    out_d = 1.0  # ... plus this times the chain input
    if s_delay:
        pa, pb, pc, pd = _pade(delay_s)
        for r_i, r in enumerate(s_delay):
            for c_i, c in enumerate(s_delay):
                a[r, c] = pa[r_i, c_i]
            entry[r, 0] = pb[r_i, 0]
            out[r] = pc[0, r_i]
        out_d = pd
    if s_lag is not None:
        a[s_lag, s_lag] = -1.0 / lag_s
        a[s_lag] += out / lag_s
        entry[s_lag, 0] += out_d / lag_s
        a[plant_row, s_lag] += plant_gain
    else:
        a[plant_row] += plant_gain * out
        entry[plant_row, 0] += plant_gain * out_d
    b2 += entry
    return _Loop(a, b1, b2, c1, c2, d21)


def _phase_margin(a0: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[float, float]:
    """Smallest phase margin (deg) over the gain crossovers of L = -C (sI - A0)^-1 B."""
    n = a0.shape[0]
    s = 1j * FREQS_RAD_S[:, None, None] * np.eye(n)[None, :, :] - a0[None, :, :]
    x = np.linalg.solve(s, np.broadcast_to(b, (len(FREQS_RAD_S), n, 1)))
    h = -(c[None, :, :] @ x)[:, 0, 0]
    mag = np.abs(h)
    pm, wc = math.inf, math.nan
    above = mag > 1.0
    for k in np.nonzero(above[1:] != above[:-1])[0]:
        # interpolate the crossing in log-magnitude
        f = math.log(mag[k]) / (math.log(mag[k]) - math.log(mag[k + 1]))
        hk = h[k] + f * (h[k + 1] - h[k])
        phase = math.degrees(math.atan2(hk.imag, hk.real))
        m = 180.0 + phase if phase <= 0.0 else phase - 180.0
        if m < pm:
            pm, wc = m, float(FREQS_RAD_S[k] * (FREQS_RAD_S[k + 1] / FREQS_RAD_S[k]) ** f)
    return pm, wc


def analyze_model(params: ControllerParams, name: str, lag_s: float,
                  delay_s: float) -> ModelAnalysis:
    axes = []
    for axis in AXES:
        loop = _axis_loop(params, axis, lag_s, delay_s)
        poles = np.linalg.eigvals(loop.closed())
        pm_act, wc = _phase_margin(*loop.cut_actuator())
        pm_cmd = _phase_margin(*loop.cut_command())[0] if axis in ("x", "y") else pm_act
        stable = bool(np.all(poles.real < 0.0))
        ordered = tuple(sorted((complex(p) for p in poles), key=lambda p: (-p.real, -p.imag)))
        axes.append(AxisAnalysis(axis, ordered, stable, pm_act, pm_cmd, wc))
    return ModelAnalysis(name, lag_s, delay_s, tuple(axes))


def analyze(params: ControllerParams, control_rate_hz: float = 200.0,
            lag_s: float | None = None) -> AnalysisResult:
    """Poles and phase margins per axis, for the ideal model and with the vehicle's motor lag
    (`lag_s`, default vehicle.motor_time_constant_s) and the zero-order hold of the control
    rate (a delay of half a period)."""
    lag = params.vehicle.motor_time_constant_s if lag_s is None else lag_s
    return AnalysisResult(params.preset, (
        analyze_model(params, "ideal", 0.0, 0.0),
        analyze_model(params, "actuated", lag, 0.5 / control_rate_hz),
    ), params.controller)


def _fmt_pole(p: complex) -> str:
    if abs(p.imag) < 1e-9:
        return f"{p.real:.3g}"
    return f"{p.real:.3g}{'+' if p.imag >= 0 else '-'}{abs(p.imag):.3g}j"


def format_analysis(result: AnalysisResult, pm_min_deg: float = 40.0) -> str:
    """A text table: per model and axis, stability, phase margins and the dominant poles."""
    lines = [f"preset {result.preset!r} ({result.controller}): linearized closed loop about hover"]
    for m in result.models:
        extra = "" if m.name == "ideal" else f" (motor lag {m.lag_s * 1e3:g} ms, hold delay " \
                                              f"{m.delay_s * 1e3:g} ms)"
        lines.append(f"\n[{m.name}]{extra}")
        lines.append(f"{'axis':<5} {'stable':<7} {'PM act':>8} {'PM cmd':>8} {'w_c':>8}  "
                     "poles with the largest real parts")
        for a in m.axes:
            # one of each conjugate pair, largest real part first
            shown = [p for p in a.poles if p.imag >= -1e-9][:4]
            # a phase margin means nothing for an unstable closed loop: not shown
            pm_a = "-" if math.isinf(a.pm_actuator_deg) or not a.stable \
                else f"{a.pm_actuator_deg:.1f}"
            pm_c = "-" if math.isinf(a.pm_command_deg) or not a.stable \
                else f"{a.pm_command_deg:.1f}"
            wc = "-" if math.isnan(a.crossover_rad_s) else f"{a.crossover_rad_s:.3g}"
            lines.append(f"{a.axis:<5} {'yes' if a.stable else 'NO':<7} {pm_a:>8} {pm_c:>8} "
                         f"{wc:>8}  " + ", ".join(_fmt_pole(p) for p in shown))
    verdict = "meets" if result.meets(pm_min_deg) else "does NOT meet"
    lines.append(f"\n{verdict} stability with >= {pm_min_deg:g} deg phase margin on every axis")
    return "\n".join(lines)
