"""Every step size a link can produce: the cascade stays bounded for any dt in (0, 100 ms].

The reference model (14) is stiff (a_m1 = 2025 1/s^2): one explicit step of 20 ms or more
diverged (1e11 rad/s within a second at 50 ms). It is sub-stepped now (reference_model.py),
so the commands stay inside the vehicle's limits at every step size and with random jitter,
and the closed loop converges wherever the sampled loop allows it (up to 50 ms for the Mambo;
at 100 ms the sampled attitude loop itself is unstable, and the controller must still only
ask for what the vehicle can do).
"""

from __future__ import annotations

import math
import random

import pytest
from harness import ClosedLoop, Log, hover_at, lissajous

from ude_offboard.config import bundled_params
from ude_offboard.control.reference_model import ReferenceModel

PARAMS = bundled_params()
V = PARAMS.vehicle
START = (0.2, -0.1, -0.7)  # 36 cm from the hover point
HOVER = (0.0, 0.0, -1.0)


class JitteredLoop(ClosedLoop):
    """ClosedLoop whose control period is drawn anew every step (physics at 1 ms)."""

    def __init__(self, params, rng: random.Random, dt_max_s: float, **kw) -> None:
        super().__init__(params, **kw)
        self.rng, self.dt_max_s = rng, dt_max_s

    def step(self, ref_fn):
        self.n_sub = self.rng.randint(1, round(self.dt_max_s * 1000.0))
        self.dt_phys = 0.001
        self.dt_ctrl = self.n_sub * self.dt_phys
        return super().step(ref_fn)


def assert_commands_within_limits(log) -> None:
    for cmd in log.cmd:
        assert all(math.isfinite(x) for x in (cmd.thrust_n, *cmd.torque_frd_nm,
                                              *cmd.omega_m_frd_rad_s, *cmd.q_m_wxyz))
        assert 0.0 <= cmd.thrust_n <= V.thrust_max_n
        assert all(abs(cmd.torque_frd_nm[i]) <= V.torque_max_nm[i] for i in range(3))
        assert all(abs(cmd.omega_m_frd_rad_s[i]) <= V.rate_max_rad_s[i] for i in range(3))
        assert abs(sum(x * x for x in cmd.q_m_wxyz) - 1.0) < 1e-9


def run_for(sim: ClosedLoop, seconds: float, ref_fn):
    """Like ClosedLoop.run, but for a wall of simulated seconds whatever the step size."""
    log = Log()
    while sim.t < seconds:
        t = sim.t
        log.add(t, *sim.step(ref_fn))
    return log


@pytest.mark.parametrize("dt_ms", [1, 5, 10, 20, 33, 50, 100])
def test_hover_with_an_offset_at_every_step_size(dt_ms: int) -> None:
    sim = ClosedLoop(PARAMS, pos0=START, control_hz=1000.0 / dt_ms, physics_hz=1000.0,
                     rotor_limits=True, motor_lag_s=0.01)
    log = run_for(sim, 10.0, hover_at(HOVER))
    assert_commands_within_limits(log)
    assert all(c.valid for c in log.cmd)
    if dt_ms <= 50:
        err = max(abs(a - b) for a, b in zip(log.pos[-1], HOVER, strict=True))
        assert err < 1e-3


@pytest.mark.parametrize("dt_ms", [1, 5, 10, 20, 33, 50, 100])
def test_lissajous_at_every_step_size(dt_ms: int) -> None:
    sim = ClosedLoop(PARAMS, pos0=(0.0, 0.0, -1.0), vel0=(0.5, 0.25, 0.0),
                     control_hz=1000.0 / dt_ms, physics_hz=1000.0, rotor_limits=True,
                     motor_lag_s=0.01)
    log = run_for(sim, 20.0, lissajous)
    assert_commands_within_limits(log)
    if dt_ms <= 20:
        assert max(log.rmse_pos(t_from=10.0)) < 0.02


@pytest.mark.parametrize(("seed", "dt_max_s"), [(1, 0.02), (2, 0.05), (3, 0.1)])
def test_random_jitter(seed: int, dt_max_s: float) -> None:
    sim = JitteredLoop(PARAMS, random.Random(seed), dt_max_s, pos0=START, rotor_limits=True,
                       motor_lag_s=0.01)
    log = run_for(sim, 10.0, hover_at(HOVER))
    assert_commands_within_limits(log)
    if dt_max_s <= 0.05:
        err = max(abs(a - b) for a, b in zip(log.pos[-1], HOVER, strict=True))
        assert err < 0.01


@pytest.mark.parametrize("dt_s", [0.005, 0.02, 0.025, 0.05, 0.1])
def test_reference_model_follows_a_small_step_at_any_step_size(dt_s: float) -> None:
    """The linear second-order response a_m1 / (s^2 + a_m2 s + a_m1) of a 5 cm-rad roll
    step, whatever the step: bounded rates, and the step reached (eq 14)."""
    from ude_offboard.control import quaternion as qm

    rm = ReferenceModel(PARAMS.reference_model)
    rm.update(dt_s, qm.IDENTITY, qm.IDENTITY, (0.0, 0.0, 0.0))
    q_r = qm.from_euler_zyx(0.05, 0.0, 0.0)
    peak = 0.0
    for _ in range(round(1.0 / dt_s)):
        q_m, w, _ = rm.update(dt_s, q_r)
        peak = max(peak, max(abs(x) for x in w))
    assert peak < 2.0  # the continuous response peaks at 0.05 * 45 / e = 0.83 rad/s
    assert qm.to_euler_zyx(q_m)[0] == pytest.approx(0.05, abs=1e-6)


def test_a_command_beyond_the_rate_limit_is_invalid() -> None:
    """A reference-model rate above vehicle.rate_max_rad_s never leaves the core as valid."""
    from ude_offboard.control import Cascade, Measurement, Reference

    c = Cascade(PARAMS)
    spin = (0.0, 0.0, 1.5 * V.rate_max_rad_s[2])  # measured spin: omega_m starts there
    cmd = c.update(0.005, Measurement(pos_ned_m=HOVER, omega_frd_rad_s=spin),
                   Reference(pos_ned_m=HOVER))
    assert not cmd.valid and "rate_max" in c.state.reason
