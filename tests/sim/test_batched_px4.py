"""PX4's attitude and rate loops on arrays of N vehicles are the scalar loops, element by
element (docs/design.md §14): 16 random cases flown batched and one at a time agree to 1e-9,
through the branches (thrust axis reversed, yaw rate feed-forward, rate limits, the
allocator's saturation feedback to the integral)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_vehicle.autopilot_params import px4_loop_specs
from sim_vehicle.px4_attitude import Px4AttitudeStack
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm

N = 16
STEPS = 300
DT = 0.005


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(4, n))
    return q / np.linalg.norm(q, axis=0)


def _inputs(seed: int) -> dict[str, np.ndarray]:
    """Per step and case: attitude, setpoint, gyro, thrust and yaw rate."""
    rng = np.random.default_rng(seed)
    q = np.stack([_unit(rng, N) for _ in range(STEPS)], axis=1)  # (4, STEPS, N)
    qd = np.stack([_unit(rng, N) for _ in range(STEPS)], axis=1)
    # cases 0-3: the setpoint's thrust axis reversed (a half turn about body x)
    for k in range(4):
        for j in range(STEPS):
            qd[:, j, k] = qm.multiply(tuple(q[:, j, k]), (0.0, 1.0, 0.0, 0.0))
    omega = rng.normal(scale=3.0, size=(3, STEPS, N))
    thrust = rng.uniform(0.0, 20.0, size=(STEPS, N))  # up to the rotors' maximum
    yawspeed = rng.normal(scale=1.0, size=(STEPS, N))
    return {"q": q, "qd": qd, "omega": omega, "thrust": thrust, "yawspeed": yawspeed}


def _stack() -> Px4AttitudeStack:
    vehicle = bundled_params("hand", vehicle="px4_sih_quadx").vehicle
    params = {k: float(s.default) for k, s in px4_loop_specs(vehicle).items()}
    return Px4AttitudeStack(vehicle, params)


def _fly(x: dict[str, np.ndarray], case: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Torques (3, STEPS, n) and integrals: case None is the batch, else one case as floats."""
    stack = _stack()
    sl = slice(None) if case is None else case
    conv = (lambda a: a) if case is None else float
    tau, integral = [], []
    for j in range(STEPS):
        q = tuple(conv(x["q"][i, j, sl]) for i in range(4))
        qd = tuple(conv(x["qd"][i, j, sl]) for i in range(4))
        w = tuple(conv(x["omega"][i, j, sl]) for i in range(3))
        sp = stack.attitude_to_rates(q, qd, conv(x["yawspeed"][j, sl]))
        tau.append(stack.rates_to_torque(DT, w, sp, True, thrust_n=conv(x["thrust"][j, sl])))
        integral.append(stack.integral)
    return np.array(tau, dtype=float), np.array(integral, dtype=float)


@pytest.mark.parametrize("seed", [1, 2])
def test_batched_px4_loops_equal_one_at_a_time(seed: int) -> None:
    x = _inputs(seed)
    tau_b, int_b = _fly(x, None)
    assert tau_b.shape == (STEPS, 3, N)
    saturated = 0
    for k in range(N):
        tau_k, int_k = _fly(x, k)
        np.testing.assert_allclose(tau_b[:, :, k], tau_k, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(int_b[:, :, k], int_k, rtol=0.0, atol=1e-9)
        unit = _stack().rate.torque_unit_nm
        saturated += int(np.sum(np.isclose(np.abs(tau_k), unit, rtol=0, atol=1e-12)))
    # the inputs reach the torque limits, so the clamps and the saturation gating are used
    assert saturated > 0
    assert np.all(np.isfinite(tau_b))
