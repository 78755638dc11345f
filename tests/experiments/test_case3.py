"""Case III over MAVLink: the UDE against the hybrid controller of [1], same parameters.

The paper's claims: with the coin and the step, the UDE tracks markedly better (here: its
position and roll/pitch RMSE after the step at least 2x smaller than the hybrid's); in the
nominal scenario the two are similar. Our simulation supports the first. For the second it
finds both at the millimetre level but the hybrid 1.5-2.5x worse in x and y (not within
10 %), so the nominal test asserts what we find: the same direction (UDE better) and a
separation far smaller than with the coin and step.
"""

from __future__ import annotations

import pytest

from ude_offboard.analysis.experiments import LISSAJOUS_CLOCK_OFFSET_S, format_result

pytestmark = pytest.mark.slow


def test_all_four_flights_complete(case3) -> None:
    assert case3.ok
    assert set(case3.metrics["per_flight"]) == {
        "ude_case3_nominal", "hybrid_case3_nominal", "ude_case3_coin_step",
        "hybrid_case3_coin_step"}


def test_the_step_lands_20_s_into_the_lissajous(case3) -> None:
    per = case3.metrics["per_flight"]["ude_case3_coin_step"]
    assert per["step_t_mission_s"] - LISSAJOUS_CLOCK_OFFSET_S == pytest.approx(20.0, abs=0.01)
    assert per["before"]["samples"] > 15 * 200 and per["after"]["samples"] > 15 * 200


def test_ude_at_least_2x_better_after_the_step(case3) -> None:
    r = case3.metrics["ratios"]["case3_coin_step"]["after"]
    for axis, ratio in zip("xyz", r["rmse_pos_m"], strict=True):
        assert ratio >= 2.0, f"position {axis}: hybrid / UDE = {ratio:.2f}"
    for axis, ratio in zip(("roll", "pitch"), r["rmse_rp_vs_qm_deg"], strict=True):
        assert ratio >= 2.0, f"{axis}: hybrid / UDE = {ratio:.2f}"


def test_coin_alone_already_separates_the_controllers_in_y_and_roll(case3) -> None:
    # Paper: "due to added model uncertainties, the quadrotor slightly deviates from the
    # references for the roll and y directions" (the hybrid law has no integral action).
    per = case3.metrics["per_flight"]
    h, u = per["hybrid_case3_coin_step"]["before"], per["ude_case3_coin_step"]["before"]
    assert h["rmse_pos_m"][1] > 5.0 * u["rmse_pos_m"][1]
    assert h["rmse_rp_vs_qm_deg"][0] > 5.0 * u["rmse_rp_vs_qm_deg"][0]


def test_nominal_both_track_at_the_millimetre_level(case3) -> None:
    per = case3.metrics["per_flight"]
    for c in ("ude", "hybrid"):
        for period in ("before", "after"):
            x, y, z = per[f"{c}_case3_nominal"][period]["rmse_pos_m"]
            assert x < 0.005 and y < 0.005 and z < 0.002, (c, period)
    nominal = case3.metrics["ratios"]["case3_nominal"]["after"]["rmse_pos_m"]
    stepped = case3.metrics["ratios"]["case3_coin_step"]["after"]["rmse_pos_m"]
    # What we find (not the paper's "similar"): the hybrid is somewhat worse nominally ...
    assert nominal[0] > 1.1 and nominal[1] > 1.1
    # ... but nowhere near the separation with the coin and the step.
    assert nominal[0] < stepped[0] / 2.0 and nominal[1] < stepped[1] / 2.0


def test_table_text(case3) -> None:
    text = format_result(case3)
    for s in ("ratio hybrid / UDE", "before", "after", "peak", "coin_step", "nominal"):
        assert s in text
