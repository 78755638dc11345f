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
paper's derivation) and "actuated" (the vehicle's motor lag and the hold of the control
rate: the `[flight_stack]` telemetry rate plus its round trip, else 200 Hz).

With controller = "hybrid" the comparison law of [1] (ude_offboard/control/hybrid.py) is
linearized instead, unsaturated and with h = 1: u = (k2/m)(e_v + k1 e) and
tau = J theta_m'' - (kp/2)(theta - theta_m) - kp kd (theta' - theta_m') (no integrators).

The above is `--output actuator` (the companion runs the whole cascade). `--output attitude`
(`analyze_attitude_output`) is a different loop: the companion runs only the position law
(12), thrust vectoring (13) and the reference model (14) and sends q_m; the flight stack's
own attitude loop (the config's `[flight_stack]`) replaces the attitude UDE and the torque
path (nothing of the companion reads the measured attitude on this output):
    horizontal: theta_r = u / g -> (14) -> delay -> wn^2 / (s^2 + 2 zeta wn s + wn^2) -> theta,
        x'' = g theta - drag x'; the delay is the identified attitude delay (it holds the link's
        round trip: the position comes back the way the attitude did) plus half a telemetry
        period (the hold of answering each tick); Pade approximant of order 4.
    vertical: dF = -m u -> delay (hold + the round trip, telemetry_latency_s) -> motor lag
        -> z'' = -dF / m - drag z'. (The airframe's drag is modelled on this output only.)
    yaw: psi_r -> (14) -> delay -> the flight stack's yaw loop: no loop of the companion's,
        so poles but no margins.
Per axis it is a single loop: the margins, reported at the tilt or thrust command, are the
same wherever it is cut.
Against the simulated PX4 vehicle's loop, measured (docs/design.md §3.8), this model is a few
degrees conservative and hides no phase; `hand`, at its boundary, has about 11 deg there and
tracks well by its high low-frequency gain k1 / T_xi (what control/tuning.py now maximizes).

Gain margins (both outputs): the loops have three integrators at low frequency (phase -270
deg), so they are conditionally stable; the closed loop changes stability only where a gain
factor k makes k L(jw) = -1, i.e. at the phase crossovers. `gm_up_db` is how much the loop
gain may grow (crossovers with |L| < 1), `gm_down_db` how much it may shrink (|L| > 1).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ude_offboard.control.params import ControllerParams, FlightStackParams
from ude_offboard.errors import ConfigError

AXES = ("x", "y", "z", "yaw")
OUTPUTS = ("actuator", "attitude")  # what the companion sends: the model analyzed
FREQS_RAD_S = np.logspace(-3, 4.5, 6000)
ATTITUDE_PADE_ORDER = 4  # the flight stack's delays reach 0.15 s: w T ~ 2 at 12 rad/s


@dataclass(frozen=True)
class AxisAnalysis:
    axis: str
    poles: tuple[complex, ...]
    stable: bool
    # Phase margins (smallest over the gain crossovers); meaningless when not `stable`.
    pm_actuator_deg: float  # loop broken at the torque / thrust command
    pm_command_deg: float  # x, y: broken at the tilt command theta_r; z, yaw: = pm_actuator
    crossover_rad_s: float  # the crossover that sets pm_actuator_deg
    # Gain margins (dB, the smallest over both cuts): how much the loop gain may grow / shrink
    # before the closed loop goes unstable; inf when no phase crossover limits it.
    gm_up_db: float = math.inf
    gm_down_db: float = math.inf
    phase_crossover_rad_s: float = math.nan  # the crossover that sets the smaller of the two
    loop_closed: bool = True  # False: no feedback through the companion (yaw, output attitude)
    delay_s: float = math.nan  # output attitude: the loop's lumped pure delay

    @property
    def pm_deg(self) -> float:
        return min(self.pm_actuator_deg, self.pm_command_deg)

    @property
    def gm_db(self) -> float:
        return min(self.gm_up_db, self.gm_down_db)

    @property
    def max_real_pole(self) -> float:
        return max(p.real for p in self.poles)


@dataclass(frozen=True)
class ModelAnalysis:
    name: str  # "ideal" | "actuated" | "attitude" (output attitude)
    lag_s: float
    delay_s: float  # the zero-order hold's half period
    axes: tuple[AxisAnalysis, ...]
    latency_s: float = 0.0  # telemetry latency ([flight_stack]), in the loop beside the hold

    @property
    def stable(self) -> bool:
        return all(a.stable for a in self.axes)

    @property
    def min_pm_deg(self) -> float:
        return min(a.pm_deg for a in self.axes)

    @property
    def min_gm_db(self) -> float:
        return min(a.gm_db for a in self.axes)

    def axis(self, name: str) -> AxisAnalysis:
        return next(a for a in self.axes if a.axis == name)


@dataclass(frozen=True)
class AnalysisResult:
    preset: str
    models: tuple[ModelAnalysis, ...]
    controller: str = "ude"
    output: str = "actuator"  # one of OUTPUTS
    motor_lag_s: float = 0.0  # output attitude: the thrust path's lag

    @property
    def stable(self) -> bool:
        return all(m.stable for m in self.models)

    def model(self, name: str) -> ModelAnalysis:
        return next(m for m in self.models if m.name == name)

    def meets(self, pm_min_deg: float = 40.0, gm_min_db: float | None = None) -> bool:
        """Stable, and every axis of every model has this phase margin (and, when asked,
        gain margin). `--output actuator` checks the phase margin only (docs/design.md
        §3.8); `--output attitude` both."""
        return self.stable and all(
            m.min_pm_deg >= pm_min_deg and (gm_min_db is None or m.min_gm_db >= gm_min_db)
            for m in self.models)

    def shortfalls(self, pm_min_deg: float, gm_min_db: float | None = None) -> list[str]:
        """Why `meets` fails, one entry per model and axis ([] when it holds)."""
        out = []
        for m in self.models:
            for a in m.axes:
                tag = f"{a.axis}" if len(self.models) == 1 else f"{m.name} {a.axis}"
                if not a.stable:
                    out.append(f"{tag}: unstable (pole {fmt_pole(a.poles[0])})")
                    continue
                if a.pm_deg < pm_min_deg:
                    out.append(f"{tag}: phase margin {a.pm_deg:.1f} < {pm_min_deg:g} deg")
                if gm_min_db is not None and a.gm_db < gm_min_db:
                    out.append(f"{tag}: gain margin {a.gm_db:.1f} < {gm_min_db:g} dB")
        return out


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
    # x <- pitch, y <- roll; "roll", "pitch" (like "yaw"): the attitude loop alone (tuning)
    has_position = axis in ("x", "y", "z")
    j_axis = {"x": 1, "y": 0, "roll": 0, "pitch": 1, "yaw": 2}.get(axis)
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
        if has_position:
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
        if has_position:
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


def _loop_response(a0: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """L(jw) = -C (jw I - A0)^-1 B on FREQS_RAD_S (closing it gives A0 + B C)."""
    n = a0.shape[0]
    s = 1j * FREQS_RAD_S[:, None, None] * np.eye(n)[None, :, :] - a0[None, :, :]
    x = np.linalg.solve(s, np.broadcast_to(b, (len(FREQS_RAD_S), n, 1)))
    return -(c[None, :, :] @ x)[:, 0, 0]


def _gain_margins(h: np.ndarray) -> tuple[float, float, float]:
    """(up dB, down dB, phase crossover of the smaller, rad/s) of L(jw) = h on FREQS_RAD_S.

    At a phase crossover (L real and negative) a gain factor 1/|L| puts L on -1: the closed
    loop changes stability there and nowhere else. Crossovers with |L| < 1 bound how much the
    gain may grow, those with |L| > 1 (below the gain crossover, where the integrators' -270
    deg is still being recovered) how much it may shrink."""
    up = down = math.inf
    w_up = w_down = math.nan
    im = h.imag
    for k in np.nonzero(np.signbit(im[1:]) != np.signbit(im[:-1]))[0]:
        f = im[k] / (im[k] - im[k + 1])
        hk = h[k] + f * (h[k + 1] - h[k])
        if hk.real >= 0.0 or abs(hk) == 0.0:
            continue
        db = 20.0 * math.log10(abs(hk))
        w = float(FREQS_RAD_S[k] * (FREQS_RAD_S[k + 1] / FREQS_RAD_S[k]) ** f)
        if db < 0.0 and -db < up:
            up, w_up = -db, w
        elif db >= 0.0 and db < down:
            down, w_down = db, w
    return up, down, (w_up if up <= down else w_down)


def _margins(a0: np.ndarray, b: np.ndarray,
             c: np.ndarray) -> tuple[float, float, float, float, float]:
    """(phase margin deg, its crossover, gain margins up, down dB, their crossover) of
    L = -C (sI - A0)^-1 B."""
    h = _loop_response(a0, b, c)
    return (*_phase_margin(h), *_gain_margins(h))


def _phase_margin(h: np.ndarray) -> tuple[float, float]:
    """Smallest phase margin (deg) over the gain crossovers of L(jw) = h on FREQS_RAD_S."""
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


def analyze_axis(params: ControllerParams, axis: str, lag_s: float,
                 delay_s: float) -> AxisAnalysis:
    """One axis of the `--output actuator` model: AXES, or "roll" / "pitch" for the attitude
    loop alone (what tuning designs first)."""
    loop = _axis_loop(params, axis, lag_s, delay_s)
    poles = np.linalg.eigvals(loop.closed())
    pm_act, wc, *gm = _margins(*loop.cut_actuator())
    pm_cmd = pm_act
    if axis in ("x", "y"):
        pm_cmd, _, *gc = _margins(*loop.cut_command())
        w = gc[2] if min(gc[:2]) < min(gm[:2]) else gm[2]
        gm = (min(gm[0], gc[0]), min(gm[1], gc[1]), w)
    return AxisAnalysis(axis, _ordered(poles), bool(np.all(poles.real < 0.0)),
                        pm_act, pm_cmd, wc, *gm)


def analyze_model(params: ControllerParams, name: str, lag_s: float,
                  delay_s: float, latency_s: float = 0.0) -> ModelAnalysis:
    axes = tuple(analyze_axis(params, axis, lag_s, delay_s + latency_s) for axis in AXES)
    return ModelAnalysis(name, lag_s, delay_s, axes, latency_s)


def actuator_models(params: ControllerParams) -> tuple[tuple[str, float, float], ...]:
    """(name, motor lag, total delay) of the two `--output actuator` models `analyze` reports
    (what tuning judges a design on)."""
    hold, latency = _hold_and_latency(params)
    return (("ideal", 0.0, 0.0),
            ("actuated", params.vehicle.motor_time_constant_s, hold + latency))


def _hold_and_latency(params: ControllerParams,
                      control_rate_hz: float | None = None) -> tuple[float, float]:
    """Half a control period and the link's round trip: the control rate is the
    `[flight_stack]` telemetry rate (each tick answered once), else 200 Hz."""
    fs = params.flight_stack
    rate = control_rate_hz if control_rate_hz is not None else \
        (fs.telemetry_rate_hz if fs is not None else 200.0)
    return 0.5 / rate, (fs.telemetry_latency_s if fs is not None else 0.0)


def _ordered(poles: np.ndarray) -> tuple[complex, ...]:
    return tuple(sorted((complex(p) for p in poles), key=lambda p: (-p.real, -p.imag)))


def analyze(params: ControllerParams, control_rate_hz: float | None = None,
            lag_s: float | None = None) -> AnalysisResult:
    """`--output actuator`: poles and margins per axis, for the ideal model and with the
    vehicle's motor lag (`lag_s`, default vehicle.motor_time_constant_s) and the zero-order
    hold of the control rate (a delay of half a period). The control rate defaults to the
    `[flight_stack]` telemetry rate (each tick is answered once), else 200 Hz; that table's
    telemetry latency adds to the hold."""
    hold, latency = _hold_and_latency(params, control_rate_hz)
    lag = params.vehicle.motor_time_constant_s if lag_s is None else lag_s
    return AnalysisResult(params.preset, (
        analyze_model(params, "ideal", 0.0, 0.0),
        analyze_model(params, "actuated", lag, hold, latency),
    ), params.controller)


# --- output attitude: the flight stack's attitude loop in place of the attitude UDE ----------

_Block = tuple[np.ndarray, np.ndarray, np.ndarray, float]  # SISO (A, B, C, D)


def _second_order(wn: float, zeta: float) -> _Block:
    """wn^2 / (s^2 + 2 zeta wn s + wn^2): the reference model (14) linearized (wn^2 = a_m1,
    2 zeta wn = a_m2) and the flight stack's identified attitude response."""
    a = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    return a, np.array([[0.0], [wn * wn]]), np.array([[1.0, 0.0]]), 0.0


def _series(*blocks: _Block) -> _Block:
    """u -> blocks[0] -> blocks[1] -> ... as one state space."""
    a, b, c, d = blocks[0]
    for a2, b2, c2, d2 in blocks[1:]:
        n1, n2 = a.shape[0], a2.shape[0]
        a = np.block([[a, np.zeros((n1, n2))], [b2 @ c, a2]])
        b = np.vstack([b, b2 * d])
        c = np.hstack([d2 * c, c2])
        d = d2 * d
    return a, b, c, d


def _delay_block(delay_s: float) -> list[_Block]:
    return [_pade(delay_s, ATTITUDE_PADE_ORDER)] if delay_s > 0.0 else []


def position_law_row(params: ControllerParams, i: int) -> tuple[float, float, float, float]:
    """(du/dp, du/dv, du/dI, dI'/dp, dI'/dv) of the linearized position law along axis i.

    UDE (12) with e = -p, e_v = -v: w = -k1 p - k2 v, u = w + (I - v) / T_xi, I' = w.
    Hybrid [1], unsaturated: u = (k2/m)(e_v + k1 e), no integrator."""
    if params.controller == "hybrid":
        hp = params.hybrid
        kk = hp.k2[i] / params.vehicle.mass_kg  # type: ignore[union-attr]
        return -kk * hp.k1[i], -kk, 0.0, 0.0, 0.0  # type: ignore[return-value,union-attr]
    pos = params.position
    k1, k2, t = pos.k1[i], pos.k2[i], pos.t_xi_s[i]
    return -k1, -k2 - 1.0 / t, 1.0 / t, -k1, -k2  # type: ignore[return-value]


def _outer_loop(params: ControllerParams, i: int, chain: _Block, accel_gain: float,
                command_gain: float, drag_1_s: float) -> _Loop:
    """The position law around `chain` (command -> what accelerates the vehicle):
    states [chain..., p, v, I], v' = accel_gain * chain output - drag v,
    command = command_gain * u."""
    ac, bc, cc, dc = chain
    n = ac.shape[0]
    sp, sv, si = n, n + 1, n + 2
    a = np.zeros((n + 3, n + 3))
    a[:n, :n] = ac
    a[sp, sv] = 1.0
    a[sv, sv] = -drag_1_s
    a[sv, :n] = accel_gain * cc[0]
    du_dp, du_dv, du_di, di_dp, di_dv = position_law_row(params, i)
    a[si, sp], a[si, sv] = di_dp, di_dv
    b1 = np.zeros((n + 3, 1))
    b1[:n] = bc
    b1[sv, 0] += accel_gain * dc
    c1 = np.zeros((1, n + 3))
    c1[0, sp], c1[0, sv], c1[0, si] = (command_gain * du_dp, command_gain * du_dv,
                                       command_gain * du_di)
    z = np.zeros((n + 3, 1))
    return _Loop(a, b1, z, c1, z.T, 0.0)


def require_flight_stack(params: ControllerParams) -> FlightStackParams:
    """The config's `[flight_stack]`, or a ConfigError saying that `--output attitude` needs
    one (the flight stack's attitude response is part of that loop)."""
    if params.flight_stack is None:
        raise ConfigError("flight_stack", "a [flight_stack] table (the flight stack's attitude "
                          "response, telemetry and estimator noise) for --output attitude",
                          "missing")
    return params.flight_stack


def attitude_output_loop(params: ControllerParams, axis: str) -> tuple[_Loop, float]:
    """The linearized `--output attitude` loop of one axis and its lumped pure delay (s).

    x, y: theta_r = u / g (13) -> reference model (14) -> delay -> flight stack -> theta,
    x'' = g theta - drag x' (x with pitch, y with roll); the delay is the identified one
    (it holds the link's round trip) plus the hold. z: dF = -m u -> delay (hold + the
    round trip) -> motor lag, z'' = -dF / m - drag z'. yaw: (14) -> delay -> flight stack, no
    feedback (b1 = c1 = 0)."""
    fs = require_flight_stack(params)
    v, rm = params.vehicle, params.reference_model
    hold = 0.5 / fs.telemetry_rate_hz  # each tick answered once: a zero-order hold
    drag = fs.velocity_drag_1_s
    if axis == "z":
        delay = hold + fs.telemetry_latency_s
        blocks = _delay_block(delay)
        if v.motor_time_constant_s > 0.0:
            t = v.motor_time_constant_s
            blocks.append((np.array([[-1.0 / t]]), np.array([[1.0 / t]]), np.eye(1), 0.0))
        chain = _series(*blocks) if blocks else \
            (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), 1.0)
        return _outer_loop(params, 2, chain, -1.0 / v.mass_kg, -v.mass_kg, drag), delay
    j = {"x": 1, "y": 0, "yaw": 2}[axis]  # body axis: x <- pitch, y <- roll
    wn_m, zeta_m = math.sqrt(rm.a_m1[j]), rm.a_m2[j] / (2.0 * math.sqrt(rm.a_m1[j]))
    delay = fs.attitude_delay_s[j] + hold
    chain = _series(_second_order(wn_m, zeta_m), *_delay_block(delay),
                    _second_order(fs.attitude_wn_rad_s[j], fs.attitude_zeta[j]))
    if axis == "yaw":
        a, _, _, _ = chain
        z = np.zeros((a.shape[0], 1))
        return _Loop(a, z, z, z.T, z.T, 0.0), delay
    g = v.gravity_m_s2
    return _outer_loop(params, {"x": 0, "y": 1}[axis], chain, g, 1.0 / g, drag), delay


def analyze_attitude_axis(params: ControllerParams, axis: str) -> AxisAnalysis:
    """One axis of the `--output attitude` model (ConfigError without `[flight_stack]`)."""
    loop, delay = attitude_output_loop(params, axis)
    poles = np.linalg.eigvals(loop.closed())
    stable = bool(np.all(poles.real < 0.0))
    if axis == "yaw":
        return AxisAnalysis(axis, _ordered(poles), stable, math.inf, math.inf, math.nan,
                            loop_closed=False, delay_s=delay)
    # a single loop: any cut gives the same margins
    pm, wc, up, down, wpc = _margins(*loop.cut_command())
    return AxisAnalysis(axis, _ordered(poles), stable, pm, pm, wc, up, down, wpc,
                        delay_s=delay)


def analyze_attitude_output(params: ControllerParams) -> AnalysisResult:
    """`--output attitude`: poles, phase and gain margins per axis of the position law (12),
    (13) and (14) around the `[flight_stack]` attitude model (ConfigError without one)."""
    fs = require_flight_stack(params)
    axes = tuple(analyze_attitude_axis(params, axis) for axis in AXES)
    model = ModelAnalysis("attitude", params.vehicle.motor_time_constant_s,
                          0.5 / fs.telemetry_rate_hz, axes, fs.telemetry_latency_s)
    return AnalysisResult(params.preset, (model,), params.controller, "attitude",
                          params.vehicle.motor_time_constant_s)


def analyze_output(params: ControllerParams, output: str = "actuator") -> AnalysisResult:
    """The analysis of the loop `--output` closes: "actuator" (`analyze`) or "attitude"."""
    if output == "actuator":
        return analyze(params)
    if output == "attitude":
        return analyze_attitude_output(params)
    raise ConfigError("output", "one of " + ", ".join(OUTPUTS), output)


def fmt_pole(p: complex) -> str:
    if abs(p.imag) < 1e-9:
        return f"{p.real:.3g}"
    return f"{p.real:.3g}{'+' if p.imag >= 0 else '-'}{abs(p.imag):.3g}j"


def format_analysis(result: AnalysisResult, pm_min_deg: float = 40.0) -> str:
    """A text table: per model and axis, stability, phase margins and the dominant poles."""
    lines = [f"preset {result.preset!r} ({result.controller}): linearized closed loop about hover"]
    for m in result.models:
        extra = "" if m.name == "ideal" else f" (motor lag {m.lag_s * 1e3:g} ms, hold delay " \
                                              f"{m.delay_s * 1e3:g} ms)"
        if m.latency_s > 0.0:
            extra = extra[:-1] + f" + telemetry latency {m.latency_s * 1e3:g} ms)"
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
                         f"{wc:>8}  " + ", ".join(fmt_pole(p) for p in shown))
    verdict = "meets" if result.meets(pm_min_deg) else "does NOT meet"
    lines.append(f"\n{verdict} stability with >= {pm_min_deg:g} deg phase margin on every axis")
    return "\n".join(lines)
