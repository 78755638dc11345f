"""Closed loop against sim_vehicle.dynamics (RK4 at 1 kHz), controller at 200 Hz with a hold."""

import math

import pytest
from harness import ClosedLoop, hover_at, lissajous

from ude_offboard.config import bundled_params
from ude_offboard.control import load_params
from ude_offboard.control import quaternion as qm

DEFAULT = bundled_params()


def test_hover_holds():
    sim = ClosedLoop(DEFAULT, pos0=(0.05, -0.05, -0.9), q0=qm.from_euler_zyx(0.1, -0.1, 0.2))
    log = sim.run(12.0, hover_at((0.0, 0.0, -1.0), yaw_rad=0.3))
    err = [max(abs(p[i] - r[i]) for p, r in zip(log.pos[-200:], log.pos_ref[-200:], strict=True))
           for i in range(3)]
    assert max(err) < 2e-4
    assert qm.to_euler_zyx(log.q[-1])[2] == pytest.approx(0.3, abs=1e-3)
    assert log.cmd[-1].thrust_n == pytest.approx(0.063 * 9.81, rel=1e-4)


@pytest.mark.parametrize("lag_s", [0.0, 0.01])
def test_lissajous_rmse_below_1_mm(lag_s):
    sim = ClosedLoop(DEFAULT, pos0=(0.0, 0.0, -1.0), vel0=(0.5, 0.25, 0.0), motor_lag_s=lag_s)
    log = sim.run(30.0, lissajous)
    rmse = log.rmse_pos(t_from=5.0)
    assert math.sqrt(sum(x * x for x in rmse)) < 1e-3, rmse


def test_paper_preset_oscillates_horizontally_on_the_lissajous():
    paper = load_params(config_path(), preset="paper")
    sim = ClosedLoop(paper, pos0=(0.0, 0.0, -1.0), vel0=(0.5, 0.25, 0.0))
    log = sim.run(15.0, lissajous)
    rmse = log.rmse_pos(t_from=5.0)
    assert rmse[0] > 0.02 and rmse[1] > 0.005, rmse  # vs < 1 mm with the default preset
    # the oscillation grows from a 1 mm start to a limit cycle at the tilt limit
    early = max(abs(p[0] - r[0]) for p, r in zip(log.pos[:100], log.pos_ref[:100], strict=True))
    late = max(abs(p[0] - r[0]) for p, r in zip(log.pos[-400:], log.pos_ref[-400:], strict=True))
    assert late > 20 * early


ZERO = (0.0, 0.0, 0.0)


def config_path():
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "configs" / "mambo.toml"


def test_force_disturbance_is_estimated_and_rejected():
    d = (0.02, -0.015, 0.03)  # N (NED), ~5 % of the weight
    t_on = 1.0
    sim = ClosedLoop(DEFAULT, force_ned_n=lambda t: d if t >= t_on else (0.0, 0.0, 0.0))
    log = sim.run(12.0, hover_at((0.0, 0.0, -1.0)), keep_states=True)
    t5 = t_on + 5.0 * max(DEFAULT.position.t_xi_s)
    for t, s in zip(log.t, log.states, strict=True):
        if t >= t5 + 0.01:
            est = s["d_xi_hat_ned_n"]
            for i in range(3):
                assert est[i] == pytest.approx(d[i], rel=0.02), (t, est)
    final = log.states[-1]["pos_err_ned_m"]
    assert max(abs(x) for x in final) < 5e-5


def test_torque_disturbance_is_estimated_and_rejected():
    d = (0.002, -0.002, 0.0005)  # N m: the paper's Case III step, plus some yaw
    t_on = 1.0
    sim = ClosedLoop(DEFAULT, torque_frd_nm=lambda t: d if t >= t_on else (0.0, 0.0, 0.0))
    log = sim.run(20.0, hover_at((0.0, 0.0, -1.0)), keep_states=True)
    t5 = t_on + 5.0 * max(DEFAULT.attitude.t_q_s)
    for t, s in zip(log.t, log.states, strict=True):
        if t >= t5 + 0.01:
            est = s["d_q_hat_frd_nm"]
            for i in range(3):
                assert est[i] == pytest.approx(d[i], rel=0.02), (t, est)
    final = log.states[-1]
    assert max(abs(x) for x in final["pos_err_ned_m"]) < 5e-5
    assert qm.angle_between(tuple(log.q[-1]), qm.IDENTITY) < 1e-3


def test_paper_preset_instability_in_flight_matches_the_analysis():
    """A 0.001 rad pitch offset in hover: the pitch oscillation grows with the rate and at the
    frequency of the analysis' dominant pole pair (+2.47 +/- 13.1j)."""
    from ude_offboard.control.analysis import analyze

    paper = load_params(config_path(), preset="paper")
    pole = analyze(paper).model("ideal").axis("x").poles[0]
    sim = ClosedLoop(paper, q0=qm.from_euler_zyx(0.0, 0.001, 0.0))
    log = sim.run(2.0, hover_at((0.0, 0.0, -1.0)))
    pitch = [abs(qm.to_euler_zyx(q)[1]) for q in log.q]
    peaks = [(log.t[i], pitch[i]) for i in range(1, len(pitch) - 1)
             if pitch[i - 1] < pitch[i] >= pitch[i + 1]]
    (t0, a0), (t1, a1) = peaks[1], peaks[-1]
    growth = math.log(a1 / a0) / (t1 - t0)
    freq = math.pi * (len(peaks) - 2) / (t1 - t0)  # |pitch| peaks every half period
    assert growth == pytest.approx(pole.real, rel=0.15)
    assert freq == pytest.approx(abs(pole.imag), rel=0.05)
    # the default preset from the same start settles
    sim = ClosedLoop(DEFAULT, q0=qm.from_euler_zyx(0.0, 0.001, 0.0))
    log = sim.run(2.0, hover_at((0.0, 0.0, -1.0)))
    assert max(abs(qm.to_euler_zyx(q)[1]) for q in log.q[-100:]) < 1e-4


def test_the_laws_own_estimates_settle_on_the_injected_disturbances():
    """The estimates the laws act on (the closed forms of (12) and (31)) also carry the
    attitude lag, so they converge at the closed-loop rate, not in 5 filter constants; at
    steady state they equal the injected force and torque."""
    from ude_offboard.control import Cascade

    f = (0.02, -0.015, 0.03)
    tau = (0.002, -0.002, 0.0005)
    ctrl = Cascade(DEFAULT)
    sim = ClosedLoop(DEFAULT, controller=ctrl, force_ned_n=lambda t: f if t >= 1.0 else ZERO,
                     torque_frd_nm=lambda t: tau if t >= 1.0 else ZERO)
    sim.run(15.0, hover_at((0.0, 0.0, -1.0)))
    d_xi = ctrl.position_ude.d_xi_law
    j = DEFAULT.vehicle.inertia_kg_m2
    d_q = tuple(j[i] * ctrl.attitude_ude.u_d_hat[i] for i in range(3))
    for i in range(3):
        assert d_xi[i] == pytest.approx(f[i], rel=0.02), d_xi
        assert d_q[i] == pytest.approx(tau[i], rel=0.02), d_q
