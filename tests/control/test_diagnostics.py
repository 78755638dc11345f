"""The UDE laws' diagnostic estimates (eqs (11), (30)) are run when read
(control/diagnostics.py): the values the log gets, reading the state after every step, are
those of the filters run in every step; the commands do not depend on them; sparse reads
give the same values, however late the read."""

import hashlib
import math

import numpy as np
import pytest
from harness import ClosedLoop, hover_at

from ude_offboard.config import bundled_params
from ude_offboard.control import Cascade, Measurement, Reference
from ude_offboard.control import quaternion as qm
from ude_offboard.control.diagnostics import HISTORY

# sha256 of the commands and of the logged estimates (float.hex, state read after every
# step) of `scenario()`, as computed before the estimates were moved out of the step, when
# each law updated its filter in `update`.
LOGGED_SHA256 = {
    "default": "49b08038842facf7e97cf84cc9f31a58a835d8c4113180e243b08ed0eb3d30a7",
    "paper": "da637db8e5cadc81caa6a08eec9e2b2f6b9537e21eaf48b61f5f5a6e4b296104",
}
N_STEPS = 700


def scenario(k: int) -> tuple[float, object, Reference]:
    """Step k of an open-loop sequence that goes through every branch of the estimates'
    inputs: tracking with a moving attitude and rate, axes switched to "vel" and "off" and
    back on, attitude-only flight, steps of another length and a clamped gap, an invalid
    measurement and a wrong type, saturated torques, the tilt and thrust limits."""
    t = 0.005 * k
    dt = 0.004 if 400 <= k < 420 else 0.2 if k == 450 else 0.005
    q = qm.from_euler_zyx(0.1 * math.sin(3.0 * t), -0.08 * math.cos(2.0 * t), 0.3 * t)
    w = (0.3 * math.cos(3.0 * t), 0.16 * math.sin(2.0 * t), 0.3)
    if 600 <= k < 610:
        w = (40.0 * math.sin(t), -30.0, 25.0)  # far from the reference: saturated torques
    meas = Measurement(pos_ned_m=(math.sin(0.5 * t) + 0.02, math.sin(0.25 * t) - 0.01,
                                  -1.0 + 0.01 * math.sin(t)),
                       vel_ned_m_s=(0.5 * math.cos(0.5 * t) + 0.01 * math.sin(7 * t),
                                    0.25 * math.cos(0.25 * t), 0.01 * math.cos(t)),
                       q_wxyz=q, omega_frd_rad_s=w)
    if 620 <= k < 630:  # far from the reference: the tilt and thrust limits
        meas = Measurement(pos_ned_m=(30.0, -25.0, 3.0), vel_ned_m_s=(1.0, 0.0, 2.0), q_wxyz=q,
                           omega_frd_rad_s=w)
    if k == 470:
        meas = Measurement(pos_ned_m=(math.nan, 0.0, 0.0))
    modes = (("vel", "vel", "pos") if 150 <= k < 200 else ("off", "off", "pos")
             if 200 <= k < 230 else ("pos", "off", "vel") if 250 <= k < 260 else ("pos",) * 3)
    ref = Reference(pos_ned_m=(math.sin(0.5 * t), math.sin(0.25 * t), -1.0),
                    vel_ned_m_s=(0.5 * math.cos(0.5 * t), 0.25 * math.cos(0.25 * t), 0.0),
                    acc_ned_m_s2=(-0.25 * math.sin(0.5 * t), -0.0625 * math.sin(0.25 * t), 0.0),
                    yaw_rad=0.3 * t, axis_modes=modes)
    if 300 <= k < 340:
        ref = Reference(attitude_wxyz=qm.from_euler_zyx(0.2, 0.0, 0.0), thrust_n=0.6)
    return dt, ("not a measurement" if k == 480 else meas), ref


def fly(preset: str, read_every: int | None = 1, steps: int = N_STEPS
        ) -> tuple[list[tuple], dict[int, tuple]]:
    """The commands of every step and the estimates read after every `read_every` steps
    (never with None), by step."""
    c = Cascade(bundled_params(preset=preset))
    commands, estimates = [], {}
    for k in range(steps):
        dt, meas, ref = scenario(k)
        cmd = c.update(dt, meas, ref)  # type: ignore[arg-type]
        commands.append((cmd.thrust_n, *cmd.torque_frd_nm, *cmd.q_m_wxyz,
                         *cmd.omega_m_frd_rad_s, cmd.valid, cmd.saturated))
        if read_every is not None and (k + 1) % read_every == 0:
            s = c.state
            estimates[k] = (*s.d_xi_hat_ned_n, *s.d_q_hat_frd_nm)
    return commands, estimates


def digest(commands: list[tuple], estimates: dict[int, tuple]) -> str:
    h = hashlib.sha256()
    for row in commands:
        h.update(repr([v.hex() if isinstance(v, float) else v for v in row]).encode())
    for k in sorted(estimates):
        h.update(repr([k, *(v.hex() for v in estimates[k])]).encode())
    return h.hexdigest()


@pytest.mark.parametrize("preset", ["default", "paper"])
def test_logged_estimates_and_commands_are_those_of_the_filters_run_in_the_step(preset):
    commands, estimates = fly(preset)
    assert sum(1 for row in commands if not row[11]) >= 2  # the invalid steps were flown
    for limit in ("torque_x", "tilt", "thrust", "dt_clamped"):
        assert any(limit in row[12] for row in commands), limit
    assert digest(commands, estimates) == LOGGED_SHA256[preset]


@pytest.mark.parametrize("every", [2, 7, HISTORY, HISTORY + 1, 3 * HISTORY + 5])
def test_reading_every_few_steps_gives_the_values_of_reading_every_step(every):
    commands, estimates = fly("default")
    sparse_commands, sparse = fly("default", every)
    assert sparse_commands == commands  # no command depends on the estimates
    assert sparse and all(sparse[k] == estimates[k] for k in sparse)


def test_a_cascade_never_read_flies_the_same_and_keeps_a_bounded_history():
    commands, _ = fly("default")
    c = Cascade(bundled_params())
    unread = []
    for k in range(N_STEPS):
        cmd = c.update(*scenario(k))  # type: ignore[arg-type]
        unread.append((cmd.thrust_n, *cmd.torque_frd_nm, *cmd.q_m_wxyz,
                       *cmd.omega_m_frd_rad_s, cmd.valid, cmd.saturated))
        assert len(c.position_ude._kept) < HISTORY
        assert len(c.attitude_ude._kept) < HISTORY
    assert unread == commands


def test_a_read_long_after_the_steps_gives_the_estimates_of_reading_every_step():
    """Flying against a constant force and torque, a read after 5 s (1000 steps unread) and
    the reads after every step are the same numbers, and the estimates find the injected
    disturbances."""
    params = bundled_params()
    d_xi, d_q = (0.03, -0.02, 0.01), (2e-4, -1e-4, 5e-5)
    every, late = (ClosedLoop(params, force_ned_n=d_xi, torque_frd_nm=d_q) for _ in range(2))
    for _ in range(1000):
        every.step(hover_at((0.0, 0.0, -1.0)))
        s = every.ctrl.state
        late.step(hover_at((0.0, 0.0, -1.0)))
    ls = late.ctrl.state
    assert ls.d_xi_hat_ned_n == s.d_xi_hat_ned_n
    assert ls.d_q_hat_frd_nm == s.d_q_hat_frd_nm
    assert s.d_xi_hat_ned_n == pytest.approx(d_xi, rel=0.02)
    assert s.d_q_hat_frd_nm == pytest.approx(d_q, rel=0.02)


def test_a_batch_read_after_each_step_gives_each_vehicle_its_own_estimates():
    """Three steps of a batch, the state read after each, against the same vehicles one at a
    time: the estimates are the floats' per element."""
    rng = np.random.default_rng(4)
    n, params = 8, bundled_params()
    steps = []
    for _ in range(3):
        q = rng.standard_normal((4, n)) * np.array([[1.0], [0.05], [0.05], [0.05]])
        q[0] = np.abs(q[0]) + 1.0
        steps.append(dict(pos=rng.normal(0, 0.3, (3, n)), vel=rng.normal(0, 0.5, (3, n)),
                          q=q, w=rng.normal(0, 0.5, (3, n))))
    batch = Cascade(params)
    got = []
    for s in steps:
        batch.update(0.005, Measurement(tuple(s["pos"]), tuple(s["vel"]), tuple(s["q"]),
                                        tuple(s["w"])), Reference(pos_ned_m=(0.0, 0.0, -1.0)))
        st = batch.state
        got.append((st.d_xi_hat_ned_n, st.d_q_hat_frd_nm))
    for i in range(n):
        one = Cascade(params)
        for s, (d_xi, d_q) in zip(steps, got, strict=True):
            one.update(0.005, Measurement(tuple(s["pos"][:, i]), tuple(s["vel"][:, i]),
                                          tuple(s["q"][:, i]), tuple(s["w"][:, i])),
                       Reference(pos_ned_m=(0.0, 0.0, -1.0)))
            st = one.state
            assert st.d_xi_hat_ned_n == tuple(float(np.broadcast_to(x, n)[i]) for x in d_xi)
            assert st.d_q_hat_frd_nm == tuple(float(np.broadcast_to(x, n)[i]) for x in d_q)
