"""The flight plan: take-off to the mission's first point, then a smooth mission start."""

from __future__ import annotations

import numpy as np
import pytest

from ude_offboard.control import Measurement
from ude_offboard.control.missions import Lissajous
from ude_offboard.control.sequence import FlightPlan, min_jerk, warp_time


def test_warp_derivatives_match_finite_differences() -> None:
    ramp = 4.0
    t = np.linspace(-1.0, 7.0, 8001)
    h = t[1] - t[0]
    tau, rate, drate = (np.array(x) for x in zip(*(warp_time(v, ramp) for v in t), strict=True))
    assert np.max(np.abs(np.gradient(tau, h) - rate)) < 1e-6
    assert np.max(np.abs(np.gradient(rate, h) - drate)) < 1e-5
    assert warp_time(ramp, ramp) == (ramp / 2, 1.0, 0.0)
    assert min_jerk(0.5)[0] == pytest.approx(0.5)


def test_plan_reference_is_continuous_from_ground_to_lissajous() -> None:
    plan = FlightPlan(Lissajous())
    meas = Measurement(pos_ned_m=(0.2, -0.1, 0.0))
    dt = 0.005
    ts = np.arange(0.0, plan.mission_start_s + 12.0, dt)
    refs = [plan.reference(float(t), meas) for t in ts]
    pos = np.array([r.pos_ned_m for r in refs])
    vel = np.array([r.vel_ned_m_s for r in refs])
    acc = np.array([r.acc_ned_m_s2 for r in refs])
    assert pos[0] == pytest.approx((0.2, -0.1, 0.0))
    # Velocity and acceleration are the derivatives of the position everywhere...
    assert np.max(np.abs(np.gradient(pos, dt, axis=0) - vel)) < 2e-3
    assert np.max(np.abs(np.gradient(vel, dt, axis=0) - acc)) < 2e-2
    # ...and nothing jumps at the stage boundaries.
    assert np.max(np.abs(np.diff(vel, axis=0))) < 0.01
    # After the ramp the reference is the paper's Lissajous, delayed by ramp/2.
    t_end = float(ts[-1])
    tau = t_end - plan.mission_start_s - plan.ramp_s / 2
    assert refs[-1].pos_ned_m == pytest.approx((np.sin(0.5 * tau), np.sin(0.25 * tau), -1.0))
    assert plan.stage_name == "lissajous"
