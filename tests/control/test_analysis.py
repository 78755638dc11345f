"""Linearized analysis: Table I is unstable horizontally; the default preset has margins."""

import math
from pathlib import Path

import numpy as np
import pytest

from ude_offboard.control import ControllerParams, load_params
from ude_offboard.control.analysis import analyze, format_analysis

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "mambo.toml"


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
    r = analyze(ControllerParams())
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
