"""Global attitude recovery in attitude-only mode, with per-rotor limits (X mixer) and the
10 ms motor lag: 1000 seeded attitudes uniform on SO(3) with body rates up to 10 rad/s reach
tilt < 10 deg within 3 s; starts at rest never unwind (q_e0 keeps its sign)."""

import math
import random

import pytest
from harness import ClosedLoop

from ude_offboard.config import bundled_params
from ude_offboard.control import Reference
from ude_offboard.control import quaternion as qm

LEVEL = Reference(attitude_wxyz=qm.IDENTITY)  # Section V.C.1: q_r = [1 0 0 0], F = m g
TEN_DEG = math.radians(10.0)


def uniform_so3(rng):
    # Shoemake's method: uniform on S^3, hence on SO(3)
    u1, u2, u3 = rng.random(), rng.random(), rng.random()
    a, b = math.sqrt(1.0 - u1), math.sqrt(u1)
    return (b * math.cos(2 * math.pi * u3), a * math.sin(2 * math.pi * u2),
            a * math.cos(2 * math.pi * u2), b * math.sin(2 * math.pi * u3))


def random_rate(rng, max_rad_s=10.0):
    d = [rng.gauss(0.0, 1.0) for _ in range(3)]
    n = math.sqrt(sum(x * x for x in d))
    r = max_rad_s * rng.random() ** (1.0 / 3.0)  # uniform in the ball
    return tuple(r * x / n for x in d)


def level_at_heading(q):
    """Level with the heading of q: what the recovery needs (tilt); Section V.C.1's
    q_r = [1 0 0 0] also asks for up to 180 deg of yaw, the weakest axis (0.003 N m)."""
    return Reference(attitude_wxyz=qm.from_euler_zyx(0.0, 0.0, qm.to_euler_zyx(q)[2]))


def recover(q0, w0, duration_s=3.0, watch=None, ref=None):
    sim = ClosedLoop(bundled_params(), q0=q0, omega0=w0, rotor_limits=True, motor_lag_s=0.01)
    ref = ref or level_at_heading(q0)
    t_hit = None
    for _ in range(round(duration_s / sim.dt_ctrl)):
        t = sim.t
        meas, _, cmd = sim.step(lambda t, m: ref)
        assert cmd.valid
        if watch is not None:
            watch(meas, sim.ctrl.state)
        if qm.tilt_rad(meas.q_wxyz) < TEN_DEG:
            t_hit = t
            if watch is None:
                break
    return t_hit


@pytest.mark.slow
def test_1000_random_attitudes_recover_within_3_s():
    rng = random.Random(2024)
    worst = 0.0
    failures = []
    for k in range(1000):
        q0, w0 = uniform_so3(rng), random_rate(rng)
        t_hit = recover(q0, w0)
        if t_hit is None:
            failures.append((k, q0, w0))
        else:
            worst = max(worst, t_hit)
    assert not failures, failures[:5]
    assert worst < 3.0


def test_starts_at_rest_never_unwind():
    rng = random.Random(7)
    for _ in range(40):
        q0 = uniform_so3(rng)
        sign0 = math.copysign(1.0, q0[0])  # scalar part of q_r* (x) q with q_r = identity
        seen = {"flip": False, "qe0_min": 1.0}

        def watch(meas, state, sign0=sign0, seen=seen):
            if math.copysign(1.0, meas.q_wxyz[0]) != sign0 and abs(meas.q_wxyz[0]) > 1e-9:
                seen["flip"] = True
            seen["qe0_min"] = min(seen["qe0_min"], state.q_e_wxyz[0])

        t_hit = recover(q0, (0.0, 0.0, 0.0), duration_s=2.5, watch=watch, ref=LEVEL)
        assert t_hit is not None and t_hit < 3.0
        assert not seen["flip"], q0  # rotated the short way: no unwinding
        assert seen["qe0_min"] > 0.0  # q_e = q_m* (x) q stays on the q_e0 > 0 side
