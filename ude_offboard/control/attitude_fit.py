"""Fit the flight stack's closed attitude loop, one axis: wn^2 / (s^2 + 2 zeta wn s + wn^2)
with a pure delay, the model `[flight_stack]` holds (docs/design.md §13, control/analysis.py
uses it for `--output attitude`).

Input u: the commanded angle of that axis (from the attitude sent), output y: the measured
one (from the attitude received), both sampled at the telemetry ticks. Per doublet window
the angles are taken relative to their mean over the `lead_s` before it (the hover's trim),
resampled on a 1 ms grid (the command held between ticks, the response interpolated), and
the model is simulated from rest with its input delayed by tau (linear interpolation on
that grid, so tau is not bound to the tick period). scipy's least_squares fits (wn, zeta,
tau) from several starts; the 95 % intervals come from its Jacobian (samples treated as
independent, so they are a lower bound on the real uncertainty). The model's DC gain is 1:
an attitude loop with an integrator settles on its setpoint.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize, signal

WN_BOUNDS = (0.3, 150.0)       # rad/s
ZETA_BOUNDS = (0.05, 3.0)
DELAY_BOUNDS = (0.0, 0.5)      # s
FIT_GRID_S = 0.001             # the fit's time step, finer than any tick period
_STARTS_WN = (2.0, 6.0, 12.0, 30.0)


@dataclass(frozen=True)
class AxisFit:
    wn_rad_s: float
    zeta: float
    delay_s: float
    wn_ci95: float          # half-widths of the 95 % intervals
    zeta_ci95: float
    delay_ci95: float
    rms_rad: float          # residual
    explained: float        # 1 - var(residual) / var(response): 1 is a perfect fit
    samples: int

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def second_order_delay_response(t: np.ndarray, u: np.ndarray, wn: float, zeta: float,
                                delay_s: float) -> np.ndarray:
    """The model's response from rest to u(t) (uniform grid t)."""
    dt = float(t[1] - t[0])
    a = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    b = np.array([[0.0], [wn * wn]])
    m = np.zeros((3, 3))
    m[:2, :2], m[:2, 2:] = a * dt, b * dt
    e = linalg.expm(m)  # zero-order hold of the (delayed) input between samples
    num, den = signal.ss2tf(e[:2, :2], e[:2, 2:], np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    u_delayed = np.interp(t - delay_s, t, u, left=0.0)
    return signal.lfilter(num[0], den, u_delayed)


def _windows(t: np.ndarray, u: np.ndarray, y: np.ndarray, spans: Sequence[tuple[float, float]],
             lead_s: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    dt = min(float(np.median(np.diff(t))), FIT_GRID_S)
    out = []
    for t0, t1 in spans:
        pre = (t >= t0 - lead_s) & (t < t0)
        inside = (t >= t0 - lead_s) & (t <= t1)
        if pre.sum() < 3 or inside.sum() < 10:
            continue
        grid = np.arange(t0 - lead_s, t1, dt)
        ti, ui = t[inside], u[inside]
        # The command is held between ticks (zero-order hold); the response is smooth.
        held = ui[np.clip(np.searchsorted(ti, grid, side="right") - 1, 0, ti.size - 1)]
        uu = held - u[pre].mean()
        yy = np.interp(grid, ti, y[inside]) - y[pre].mean()
        out.append((grid - grid[0], uu, yy))
    return out


def fit_axis(t: Sequence[float], u: Sequence[float], y: Sequence[float],
             spans: Sequence[tuple[float, float]], lead_s: float = 0.3) -> AxisFit:
    """Fit the model to the doublet windows `spans` ((start, end) in the time base of t).

    ValueError when there is too little to fit."""
    ta, ua, ya = (np.asarray(v, dtype=float) for v in (t, u, y))
    if ta.size < 20 or not (ta.size == ua.size == ya.size) or not np.all(np.isfinite(
            np.concatenate([ta, ua, ya]))):
        raise ValueError(f"attitude fit: expected >= 20 finite samples of t, u, y of one length,"
                         f" found {ta.size}, {ua.size}, {ya.size}")
    wins = _windows(ta, ua, ya, spans, lead_s)
    if not wins:
        raise ValueError("attitude fit: no doublet window holds enough telemetry")
    response = np.concatenate([w[2] for w in wins])

    def residual(x: np.ndarray) -> np.ndarray:
        return np.concatenate([second_order_delay_response(g, uu, x[0], x[1], x[2]) - yy
                               for g, uu, yy in wins])

    lo = [WN_BOUNDS[0], ZETA_BOUNDS[0], DELAY_BOUNDS[0]]
    hi = [WN_BOUNDS[1], ZETA_BOUNDS[1], DELAY_BOUNDS[1]]
    best = None
    for wn0 in _STARTS_WN:
        r = optimize.least_squares(residual, [wn0, 0.7, 0.02], bounds=(lo, hi),
                                   x_scale=[wn0, 0.5, 0.05])
        if best is None or r.cost < best.cost:
            best = r
    assert best is not None
    n, p = response.size, 3
    res = best.fun
    sigma2 = float(res @ res) / max(n - p, 1)
    try:
        cov = np.linalg.inv(best.jac.T @ best.jac) * sigma2
        ci = 1.96 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        ci = np.full(3, math.inf)
    var_y = float(np.var(response))
    explained = 1.0 - float(np.var(res)) / var_y if var_y > 0 else 0.0
    wn, zeta, delay = (float(v) for v in best.x)
    return AxisFit(wn, zeta, delay, float(ci[0]), float(ci[1]), float(ci[2]),
                   math.sqrt(float(np.mean(res * res))), explained, int(n))
