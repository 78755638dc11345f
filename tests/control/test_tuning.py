"""Gain design (control/tuning.py): what tune designs, analyze accepts at the margin asked;
the PX4 attitude design flies in the time domain where the Mambo's gains limit-cycle."""

import collections
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ude_offboard.control import load_params, tuning
from ude_offboard.control import quaternion as qm
from ude_offboard.control.analysis import analyze_output
from ude_offboard.control.cascade import Cascade
from ude_offboard.control.reference_model import ReferenceModel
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


def _low_frequency_gain(d) -> float:
    """k1 / T_xi: below the crossover the loop is (k1 / T_xi) / s^3."""
    return d.gains[0] / d.gains[2]


def test_attitude_design_for_px4_places_the_shape_kept_and_beats_all_poles_at_w(
        px4_attitude, monkeypatch):
    x = px4_attitude.position[0]
    k1, k2, t_xi = x.gains
    zeta, rho = x.shape
    assert x.shape in tuning.POSITION_SHAPES
    # (12)'s nominal loop (s + 1/T_xi)(s^2 + k2 s + k1) has its poles where the shape says
    w = x.bandwidth
    poles = sorted(np.roots([1.0, k2 + 1 / t_xi, k1 + k2 / t_xi, k1 / t_xi]), key=abs)
    want = sorted([-rho * w, w * complex(-zeta, math.sqrt(1 - zeta ** 2)),
                   w * complex(-zeta, -math.sqrt(1 - zeta ** 2))], key=abs)
    assert np.allclose(sorted(poles, key=lambda p: (abs(p), p.imag)),
                       sorted(want, key=lambda p: (abs(p), p.imag)), rtol=2e-3, atol=2e-3)
    hand = load_params(PX4, preset="hand").position
    assert k2 + 1 / t_xi < hand.k2[0] + 1 / hand.t_xi_s[0]  # hand's velocity gain: 6.3 1/s
    # the family's point: more low-frequency gain than all poles at -w, at the same margins
    base = load_params(PX4, preset="hand")
    monkeypatch.setattr(tuning, "POSITION_SHAPES", ((1.0, 1.0),))
    single = tune.__wrapped__(base, "attitude", 45.0)  # past the cache: another family
    assert single.ok
    assert _low_frequency_gain(x) > 1.5 * _low_frequency_gain(single.position[0])


def test_attitude_reference_model_is_fast_and_within_the_rate_limit(px4_attitude):
    """On --output attitude (14) is only lag in the loop: as fast as the command can carry,
    and a full tilt reversal keeps omega_m within rate_max (the cascade refuses beyond)."""
    p = px4_attitude.params
    rm, v = p.reference_model, p.vehicle
    w_m = math.sqrt(rm.a_m1[0])
    assert rm.a_m2[0] == pytest.approx(2 * w_m, rel=1e-3)  # critically damped
    assert w_m <= 0.25 * math.pi * p.flight_stack.telemetry_rate_hz * (1 + 1e-3)
    assert w_m > 4.0 * p.flight_stack.attitude_wn_rad_s[0]
    tilt = math.radians(p.position.tilt_max_deg)
    model = ReferenceModel(rm)
    dt = 1.0 / p.flight_stack.telemetry_rate_hz
    model.update(dt, qm.from_euler_zyx(-tilt, 0.0, 0.0), qm.from_euler_zyx(-tilt, 0.0, 0.0))
    peak = 0.0
    for _ in range(200):
        _, omega_m, _ = model.update(dt, qm.from_euler_zyx(tilt, 0.0, 0.0))
        peak = max(peak, abs(omega_m[0]))
    assert 0.8 * v.rate_max_rad_s[0] < peak <= v.rate_max_rad_s[0]


def test_a_stricter_margin_gives_a_lower_gain():
    base = load_params(PX4, preset="hand")
    loose, strict = tune(base, "attitude", 40.0), tune(base, "attitude", 55.0)
    assert strict.ok and loose.ok
    assert _low_frequency_gain(strict.position[0]) < _low_frequency_gain(loose.position[0])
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
    assert _low_frequency_gain(x) < _low_frequency_gain(
        tune(base, "attitude", 45.0).position[0])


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
