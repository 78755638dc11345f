"""Linearized analysis: Table I is unstable horizontally; the default preset has margins;
on PX4's attitude loop ([flight_stack]) the Mambo's gains are unstable, the tuned ones not."""

import copy
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ude_offboard.config import bundled_params
from ude_offboard.control import load_params, params_from_dict, params_to_dict
from ude_offboard.control.analysis import (
    _margins,
    analyze,
    analyze_attitude_output,
    analyze_output,
    attitude_output_loop,
    format_analysis,
)
from ude_offboard.errors import ConfigError

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "mambo.toml"
PX4 = CONFIG.parent / "px4_sih_quadx.toml"
PX4_DOC = tomllib.loads(PX4.read_text())


def test_paper_preset_horizontal_poles_near_2_5_plus_13j():
    r = analyze(load_params(CONFIG, preset="paper"))
    assert not r.stable
    for model in r.models:
        for axis in ("x", "y"):
            a = model.axis(axis)
            assert not a.stable
            p = a.poles[0]  # largest real part first
            assert p.real == pytest.approx(2.5, abs=0.3) and abs(p.imag) == pytest.approx(13, abs=1)
        assert model.axis("z").stable and model.axis("yaw").stable
    assert "does NOT meet" in format_analysis(r)


def test_default_preset_meets_40_deg_on_every_axis():
    r = analyze(bundled_params())
    assert r.stable and r.meets(40.0)
    for model in r.models:
        for a in model.axes:
            assert a.pm_actuator_deg >= 40.0 and a.pm_command_deg >= 40.0, (model.name, a)
    text = format_analysis(r)
    assert "meets" in text and "yaw" in text


def test_ideal_vertical_loop_is_the_nominal_ude_closed_loop():
    # DESIGN 3: (s + 1/T)(s^2 + K2 s + K1); Table I z: T = 1/20, K1 = 1, K2 = 2
    z = analyze(load_params(CONFIG, preset="paper")).model("ideal").axis("z")
    assert sorted(p.real for p in z.poles) == pytest.approx([-20.0, -1.0, -1.0], abs=1e-3)


def test_horizontal_model_matches_the_direct_transfer_function():
    # Ideal model: the feed-forward makes theta = theta_m, so x'' = A(s) u with
    # A = a1 / (s^2 + a2 s + a1) and u = C(s) e, C = (k1 + k2 s)(1 + 1/(t s)) + s/t; times s:
    # s^3 (s^2 + a2 s + a1) + a1 (s C(s)) = 0, s C(s) = (k2 + 1/t) s^2 + (k1 + k2/t) s + k1/t.
    p = load_params(CONFIG, preset="paper")
    k1, k2, t = 1.0, 2.0, 1 / 40
    a1, a2 = 100.0, 20.0
    poly = np.polyadd(np.polymul([1, 0, 0, 0], [1, a2, a1]),
                      a1 * np.array([0, 0, 0, k2 + 1 / t, k1 + k2 / t, k1 / t]))
    expect = max(np.roots(poly), key=lambda z: z.real)
    got = analyze(p).model("ideal").axis("x").poles[0]
    assert got.real == pytest.approx(expect.real, abs=0.05)
    assert abs(got.imag) == pytest.approx(abs(expect.imag), abs=0.05)
    assert math.isfinite(analyze(p).model("ideal").axis("z").pm_actuator_deg)


def test_hybrid_controller_is_analyzed_too():
    r = analyze(load_params(CONFIG, preset="default", controller="hybrid"))
    assert r.controller == "hybrid" and r.stable
    paper = analyze(load_params(CONFIG, preset="paper", controller="hybrid"))
    assert not paper.model("ideal").axis("x").stable  # printed k2 = 0.01: no usable loop
    assert "(hybrid)" in format_analysis(r)


# --- `--output attitude`: the flight stack's attitude loop ([flight_stack]) ------------------


def test_actuator_output_of_the_mambo_is_what_the_readme_quotes():
    # The Mambo's [flight_stack] (200 Hz, no latency) must leave --output actuator as it was:
    # README "default, with lag and hold": 43.8 / 44.3 / 69.8 / 67.2 deg; ideal 45.6 / 85.2.
    r = analyze(bundled_params())
    act, ideal = r.model("actuated"), r.model("ideal")
    assert act.delay_s == pytest.approx(0.0025) and act.latency_s == 0.0
    got = [round(act.axis(a).pm_deg, 1) for a in ("x", "y", "z", "yaw")]
    assert got == [43.8, 44.3, 69.8, 67.2]
    assert round(ideal.axis("x").pm_deg, 1) == 45.6 and round(ideal.axis("z").pm_deg, 1) == 85.2
    assert r.meets(40.0) and not r.meets(45.0)


def test_flight_stack_table_round_trips_and_every_key_is_required():
    p = load_params(PX4, preset="hand")
    fs = p.flight_stack
    assert fs.attitude_wn_rad_s == (11.4, 11.4, 3.0) and fs.attitude_zeta == (0.6, 0.6, 0.38)
    assert fs.attitude_delay_s == (0.049, 0.049, 0.148) and fs.telemetry_rate_hz == 125.0
    assert params_from_dict(json.loads(json.dumps(params_to_dict(p)))) == p
    for key in ("attitude_zeta", "telemetry_rate_hz", "velocity_noise_m_s"):
        doc = copy.deepcopy(PX4_DOC)
        del doc["flight_stack"][key]
        with pytest.raises(ConfigError) as e:
            params_from_dict(doc, preset="hand")
        assert e.value.key == f"flight_stack.{key}" and e.value.found == "missing"
    doc = copy.deepcopy(PX4_DOC)
    doc["flight_stack"]["attitude_delay_s"] = [0.05, -0.01, 0.1]
    with pytest.raises(ConfigError) as e:
        params_from_dict(doc, preset="hand")
    assert e.value.key == "flight_stack.attitude_delay_s[1]"
    doc = copy.deepcopy(PX4_DOC)
    del doc["flight_stack"]
    assert params_from_dict(doc, preset="hand").flight_stack is None


def test_attitude_output_without_flight_stack_is_a_config_error():
    doc = copy.deepcopy(PX4_DOC)
    del doc["flight_stack"]
    with pytest.raises(ConfigError) as e:
        analyze_output(params_from_dict(doc, preset="hand"), "attitude")
    assert e.value.key == "flight_stack" and "--output attitude" in e.value.expected


def test_mambo_default_gains_are_unstable_on_px4s_attitude_loop():
    # As flown: it oscillated at about 1 Hz and crashed. The linear model: a growing
    # horizontal oscillation between 0.8 and 1.6 Hz.
    r = analyze_attitude_output(load_params(PX4, preset="mambo_default"))
    assert not r.stable and not r.meets(40.0, 6.0)
    for axis in ("x", "y"):
        a = r.models[0].axis(axis)
        p = a.poles[0]
        assert not a.stable and p.real > 1.0
        assert 2 * math.pi * 0.8 < abs(p.imag) < 2 * math.pi * 1.6
    assert r.models[0].axis("z").stable and r.models[0].axis("yaw").stable


def test_hand_preset_sits_at_the_stability_boundary():
    # `hand` flew on PX4. The identified model puts it within a degree of neutral: a 1 Hz
    # pair within 0.1 1/s of the imaginary axis, far from mambo_default's +2.7 1/s.
    r = analyze_attitude_output(load_params(PX4, preset="hand"))
    x = r.models[0].axis("x")
    assert abs(x.poles[0].real) < 0.1 and abs(x.poles[0].imag) == pytest.approx(6.4, abs=0.3)
    assert r.models[0].axis("z").stable and r.models[0].axis("z").pm_deg > 45.0


def test_tuned_attitude_preset_meets_45_deg_and_6_db_with_all_poles_in_the_left_half():
    r = analyze_attitude_output(load_params(PX4, preset="tuned_attitude"))
    assert r.meets(45.0, 6.0)
    for a in r.models[0].axes:
        assert all(p.real < 0.0 for p in a.poles), a.axis
        if a.axis != "yaw":
            assert a.pm_deg >= 45.0 and a.gm_up_db >= 6.0 and a.gm_down_db >= 6.0
    assert not r.models[0].axis("yaw").loop_closed  # no yaw loop through the companion


def test_margins_of_a_known_loop():
    # L = K / (s + 1)^3: phase crossover at sqrt(3) where |L| = K / 8; gain crossover where
    # K = (1 + w^2)^1.5, PM = 180 - 3 atan(w).
    k = 2.0
    a0 = np.array([[-1.0, 1.0, 0.0], [0.0, -1.0, 1.0], [0.0, 0.0, -1.0]])
    b = np.array([[0.0], [0.0], [1.0]])
    c = np.array([[-k, 0.0, 0.0]])  # L = -C (sI - A0)^-1 B
    pm, wc, up, down, wpc = _margins(a0, b, c)
    w = math.sqrt(k ** (2 / 3) - 1)
    assert wc == pytest.approx(w, rel=1e-3)
    assert pm == pytest.approx(180 - 3 * math.degrees(math.atan(w)), abs=0.1)
    assert up == pytest.approx(20 * math.log10(8 / k), abs=0.05) and math.isinf(down)
    assert wpc == pytest.approx(math.sqrt(3), rel=1e-3)


@pytest.mark.parametrize("axis", ["x", "z"])
def test_gain_margin_is_the_gain_that_destabilizes_the_real_loop(axis):
    # Scaling the loop (the tilt or thrust command) by the reported gain margin puts a
    # closed-loop pole on the imaginary axis: a little less is stable, a little more is not.
    p = load_params(PX4, preset="tuned_attitude")
    loop, _ = attitude_output_loop(p, axis)
    a = analyze_attitude_output(p).models[0].axis(axis)
    assert a.stable and math.isfinite(a.gm_up_db)
    k = 10 ** (a.gm_up_db / 20)

    def max_real(scale):
        return max(np.linalg.eigvals(loop.a + scale * loop.b1 @ loop.c1).real)

    assert max_real(0.98 * k) < 0.0 < max_real(1.02 * k)
    if math.isfinite(a.gm_down_db):  # z: conditionally stable, shrinking the gain hurts too
        kd = 10 ** (-a.gm_down_db / 20)
        assert max_real(0.98 * kd) > 0.0 > max_real(1.02 * kd)
    else:
        assert axis == "x"  # x has no lower limit (the drag removes the -270 deg)


def _simulated_loop(preset: str, w: float, amp_m: float = 0.02) -> complex:
    """L(jw) of the simulated PX4 vehicle's x loop, cut at the position the companion reads:
    sim_vehicle's Autopilot (PX4 v1.16's loops) and the SIH Plant with SIH's drag, in the
    air, the real Cascade at 200 Hz with one tick of lag; a sine added to the measured x
    position (and its derivative to the velocity). x = -L y_measured, so L = -X / Y."""
    from sim_vehicle import autopilot as ap_mod
    from sim_vehicle.autopilot import Autopilot
    from sim_vehicle.disturbances import WindParams
    from sim_vehicle.flight_stack import flight_stack
    from sim_vehicle.plant import Plant
    from sim_vehicle.scenario import InitialState, Scenario
    from sim_vehicle.vehicle import vehicle_from_config
    from ude_offboard.control import quaternion as qm
    from ude_offboard.control.cascade import Cascade
    from ude_offboard.control.types import Measurement, Reference

    dt = 0.005
    veh = vehicle_from_config("px4_sih_quadx")
    plant = Plant(veh, Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -2.0),
                                                     motors_at_hover=True),
                                wind=WindParams(drag_linear_n_s_m=1.0,
                                                drag_quadratic_n_s2_m2=0.0),
                                angular_drag_n_m_s=0.025))
    ap = Autopilot(veh, {}, stack=flight_stack("px4"))
    ap.start_in_air()
    hover = veh.hover_thrust_n / veh.thrust_max_n
    k = 0
    for _ in range(300):  # level hold, then OFFBOARD
        ap.on_attitude_target(k * dt, 7, qm.IDENTITY, (0.0, 0.0, 0.0), hover)
        out = ap.update(k * dt, dt, plant.sensors(), plant.landed)
        plant.step(dt, out.thrust_n, out.torque_frd_nm)
        k += 1
        if k == 100:
            assert ap.set_mode(k * dt, ap_mod.MAIN_OFFBOARD, 0) == ap_mod.ACCEPTED
    cas = Cascade(load_params(PX4, preset=preset))
    x0 = plant.truth.pos_ned_m
    ref = Reference(pos_ned_m=x0)
    period = 2 * math.pi / w
    skip, n = round(2 * period / dt), round(max(4 * period, 6.0) / dt)
    prev, xs, ys = None, [], []
    for i in range(skip + n):
        tr = plant.truth
        d, dv = amp_m * math.sin(w * i * dt), amp_m * w * math.cos(w * i * dt)
        meas = Measurement((tr.pos_ned_m[0] + d, tr.pos_ned_m[1], tr.pos_ned_m[2]),
                           (tr.vel_ned_m_s[0] + dv, tr.vel_ned_m_s[1], tr.vel_ned_m_s[2]),
                           tr.q_wxyz, tr.omega_frd_rad_s)
        cmd = cas.update(dt, prev or meas, ref)
        prev = meas
        assert cmd.valid
        assert ap.on_attitude_target(k * dt, 7, cmd.q_m_wxyz, (0.0, 0.0, 0.0),
                                     cmd.thrust_n / veh.thrust_max_n).accepted
        out = ap.update(k * dt, dt, plant.sensors(), plant.landed)
        plant.step(dt, out.thrust_n, out.torque_frd_nm)
        k += 1
        xs.append(tr.pos_ned_m[0] - x0[0])
        ys.append(tr.pos_ned_m[0] - x0[0] + d)
    basis = np.exp(-1j * w * dt * np.arange(skip + n))[skip:]
    return complex(-(np.array(xs[skip:]) @ basis) / (np.array(ys[skip:]) @ basis))


@pytest.mark.slow
def test_the_attitude_output_model_matches_the_simulated_px4_loop():
    """The model's loop against the simulated PX4 vehicle's, measured, near the tuned
    preset's gain crossover and its phase crossover (docs/design.md §3.8): the same gain
    within 10 %, the model's phase at most 8 deg behind and never ahead by more than 2 (it
    may be conservative, not optimistic)."""
    p = load_params(PX4, preset="tuned_attitude")
    a = analyze_attitude_output(p).models[0].axis("x")
    loop, _ = attitude_output_loop(p, "x")
    a0, b, c = loop.cut_command()
    for w in (a.crossover_rad_s, a.phase_crossover_rad_s):
        s = 1j * w * np.eye(a0.shape[0]) - a0
        model = complex(-(c @ np.linalg.solve(s, b))[0, 0])
        sim = _simulated_loop("tuned_attitude", w)
        assert abs(model) == pytest.approx(abs(sim), rel=0.1), (w, model, sim)
        lag = math.degrees(np.angle(sim / model))  # > 0: the model lags the simulation
        assert -2.0 < lag < 8.0, (w, lag)
