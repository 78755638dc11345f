"""Gain design (control/tuning.py): what tune designs, analyze accepts at the margin asked;
the PX4 attitude design flies in the time domain where the Mambo's gains limit-cycle."""

import collections
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ude_offboard.control import load_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.analysis import analyze_output
from ude_offboard.control.cascade import Cascade
from ude_offboard.control.tuning import format_tune, highest, noise_response, tune
from ude_offboard.control.types import Measurement, Reference
from ude_offboard.errors import ConfigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
MAMBO, PX4 = CONFIGS / "mambo.toml", CONFIGS / "px4_sih_quadx.toml"


@pytest.fixture(scope="module")
def px4_attitude():
    return tune(load_params(PX4, preset="hand"), "attitude", 45.0)


@pytest.fixture(scope="module")
def px4_actuator():
    return tune(load_params(PX4, preset="hand"), "actuator", 45.0)


@pytest.fixture(scope="module")
def mambo_actuator():
    return tune(load_params(MAMBO, preset="default"), "actuator", 45.0)


@pytest.mark.parametrize("name", ["px4_attitude", "px4_actuator", "mambo_actuator"])
def test_tuned_presets_are_accepted_by_analyze_at_the_margin(name, request):
    r = request.getfixturevalue(name)
    assert r.ok, format_tune(r)
    again = analyze_output(r.params, r.output)  # what `analyze --output` would say
    assert again.meets(45.0, 6.0) and not again.shortfalls(45.0, 6.0)
    for m in again.models:
        for a in m.axes:
            assert all(p.real < 0.0 for p in a.poles), (m.name, a.axis)
    for d in r.position:  # each loop stops at a real limit, not at the end of the grid
        assert d.limited_by not in ("grid top", "-"), d
        assert not d.noise > d.noise_limit
    # just above the design, a margin or a limit is broken: the design is the highest
    x = r.position[0]
    assert x.limited_by and x.margins.pm_deg >= 45.0


def test_attitude_design_for_px4_is_slower_than_hand_and_the_mambo(px4_attitude,
                                                                     mambo_actuator):
    x = px4_attitude.position[0]
    k1, k2, t_xi = x.gains
    # all three poles of (12)'s nominal loop at -w
    assert k1 == pytest.approx(x.bandwidth ** 2, rel=1e-3)
    assert k2 == pytest.approx(2 * x.bandwidth, rel=1e-3)
    assert t_xi == pytest.approx(1 / x.bandwidth, rel=1e-3)
    hand = load_params(PX4, preset="hand").position
    assert k2 + 1 / t_xi < hand.k2[0] + 1 / hand.t_xi_s[0]  # hand's velocity gain: 6.3 1/s
    assert x.bandwidth < mambo_actuator.position[0].bandwidth
    # the reference model: critically damped at twice PX4's roll/pitch wn (11.4 rad/s)
    rm = px4_attitude.params.reference_model
    assert math.sqrt(rm.a_m1[0]) == pytest.approx(22.8, rel=1e-3)
    assert rm.a_m2[0] == pytest.approx(2 * math.sqrt(rm.a_m1[0]), rel=1e-3)


def test_a_stricter_margin_gives_a_lower_bandwidth():
    base = load_params(PX4, preset="hand")
    loose, strict = tune(base, "attitude", 40.0), tune(base, "attitude", 55.0)
    assert strict.ok and loose.ok
    assert strict.position[0].bandwidth < loose.position[0].bandwidth
    assert strict.position[0].margins.pm_deg >= 55.0


def test_tune_is_deterministic(px4_attitude):
    again = tune(load_params(PX4, preset="hand"), "attitude", 45.0)
    assert again.params == px4_attitude.params and format_tune(again) == format_tune(
        px4_attitude)


def test_noise_limits_the_design_when_the_estimate_is_noisy():
    base = load_params(PX4, preset="hand")
    noisy = dataclasses.replace(base, flight_stack=dataclasses.replace(
        base.flight_stack, velocity_noise_m_s=(1.5, 1.5, 1.5)))
    r = tune(noisy, "attitude", 45.0)
    x = r.position[0]
    assert "noise" in x.limited_by and x.noise <= x.noise_limit
    assert x.noise == pytest.approx(x.noise_limit, rel=0.01)  # at the limit, not below it
    assert noise_response(r.params).tilt_rms_deg[0] == pytest.approx(x.noise)
    assert x.bandwidth < tune(base, "attitude", 45.0).position[0].bandwidth


def test_attitude_tune_needs_a_flight_stack():
    base = dataclasses.replace(load_params(PX4, preset="hand"), flight_stack=None)
    with pytest.raises(ConfigError) as e:
        tune(base, "attitude")
    assert e.value.key == "flight_stack"
    assert tune(load_params(MAMBO, preset="default"), "actuator").ok  # actuator: not needed


def test_highest_finds_the_top_of_the_first_feasible_run():
    w, above = highest(lambda w: w <= 3.7, 0.05, 50.0)
    assert w == pytest.approx(3.7, rel=1e-3) and w <= 3.7 < above
    # infeasible at the bottom, feasible from 0.2, and an island above 20 that is ignored
    w, _ = highest(lambda w: 0.2 <= w <= 1.5 or w > 20.0, 0.05, 50.0)
    assert w == pytest.approx(1.5, rel=1e-3)
    assert highest(lambda w: False, 0.05, 50.0)[0] is None


# --- time domain: the real Cascade against the [flight_stack] model -----------------------

def _fly_attitude_output(p, t_end_s=14.0, x0_m=0.3):
    """The Cascade on --output attitude at the telemetry rate (zero-order hold), its q_m
    followed per axis by the flight stack's second order after its pure delay, thrust
    through the motor lag, translation with the drag: the model analyze linearizes, here
    nonlinear (limits, thrust vectoring, quaternions). Returns (t, x, pitch deg) per tick."""
    fs, v = p.flight_stack, p.vehicle
    g, m, h = v.gravity_m_s2, v.mass_kg, 1e-3
    dt_c = 1.0 / fs.telemetry_rate_hz
    wn, zeta = fs.attitude_wn_rad_s[0], fs.attitude_zeta[0]
    cas = Cascade(p)
    pos, vel = np.array([x0_m, 0.0, -1.0]), np.zeros(3)
    ang, rate = np.zeros(2), np.zeros(2)  # roll, pitch
    thrust = m * g
    queue: collections.deque = collections.deque()
    cmd, thrust_cmd = (0.0, 0.0), m * g
    ref = Reference(pos_ned_m=(0.0, 0.0, -1.0))
    out, t, next_tick = [], 0.0, 0.0
    while t < t_end_s:
        q = qm.normalize(_q_rp(ang[0], ang[1]))
        if t >= next_tick - 1e-9:
            c = cas.update(dt_c, Measurement(pos_ned_m=tuple(pos), vel_ned_m_s=tuple(vel),
                                             q_wxyz=q, omega_frd_rad_s=(rate[0], rate[1], 0.0)),
                           ref)
            assert c.valid
            queue.append((t + fs.attitude_delay_s[0], _rp(c.q_m_wxyz), c.thrust_n,
                          t + fs.telemetry_latency_s))
            next_tick += dt_c
            out.append((t, pos[0], math.degrees(ang[1])))
        while queue and queue[0][0] <= t:
            _, cmd, _, _ = queue.popleft()
        for _, _, f, at in queue:
            if at <= t:
                thrust_cmd = f
        acc = wn * wn * (np.array(cmd) - ang) - 2.0 * zeta * wn * rate
        rate += h * acc
        ang += h * rate
        thrust += h * (thrust_cmd - thrust) / v.motor_time_constant_s
        a = np.array([0.0, 0.0, g]) - thrust / m * np.array(qm.rotate(q, (0.0, 0.0, 1.0)))
        vel += h * (a - fs.velocity_drag_1_s * vel)
        pos += h * vel
        t += h
    return np.array(out)


def _q_rp(roll, pitch):
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), \
        math.sin(pitch / 2)
    return (cr * cp, sr * cp, cr * sp, -sr * sp)


def _rp(q):
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))


def test_tuned_attitude_preset_settles_where_the_mambo_gains_limit_cycle():
    # 0.3 m off the hold point, no disturbance, ideal sensors
    tuned = _fly_attitude_output(load_params(PX4, preset="tuned_attitude"))
    late = tuned[tuned[:, 0] > 10.0]
    assert np.abs(late[:, 1]).max() < 0.01  # 0.3 m offset gone, to < 1 cm
    assert np.abs(tuned[:, 2]).max() < 10.0  # never near the 35 deg limit
    p = load_params(PX4, preset="mambo_default")
    # thrust_max_n just below the vehicle's: at the limit |F_xi| can come out an ulp above
    # vehicle.thrust_max_n, which the cascade calls invalid (a separate issue)
    p = dataclasses.replace(p, position=dataclasses.replace(p.position, thrust_max_n=19.9))
    mambo = _fly_attitude_output(p)
    late = mambo[mambo[:, 0] > 6.0]
    assert np.abs(late[:, 2]).max() > 45.0  # as flown: a large-angle limit cycle
    # its period: zero crossings of x, about 1 Hz as PX4 showed
    x = late[:, 1]
    crossings = np.nonzero(np.signbit(x[1:]) != np.signbit(x[:-1]))[0]
    period = 2 * np.mean(np.diff(late[crossings, 0]))
    assert 0.6 < 1 / period < 1.5
    # `hand`, which flew, at the linear model's stability boundary: here it does not grow
    hand = _fly_attitude_output(load_params(PX4, preset="hand"), t_end_s=20.0)
    early, late = hand[(hand[:, 0] > 2.0) & (hand[:, 0] < 5.0)], hand[hand[:, 0] > 15.0]
    assert np.abs(late[:, 1]).max() < 0.5 * np.abs(early[:, 1]).max()
    assert np.abs(late[:, 2]).max() < 5.0
