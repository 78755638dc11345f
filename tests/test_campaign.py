"""Campaigns: a small campaign file through `ude-offboard campaign`, the same results from one
worker as from two and from Ray (local mode, 2 CPUs), `--replay-case` reproducing a case's
row as a single flight with its MCAP log, and a bad campaign file as a one-line error."""

import csv
import json
from pathlib import Path

import pytest

from ude_offboard.campaign.batch import fly_cases
from ude_offboard.campaign.cases import draw_cases
from ude_offboard.campaign.replay import replay_case
from ude_offboard.campaign.results import rows, summary
from ude_offboard.campaign.run import campaign_params, ray_available, run_campaign
from ude_offboard.campaign.spec import load_campaign, spec_from_dict
from ude_offboard.cli import main
from ude_offboard.errors import ConfigError
from ude_offboard.log.reader import read_log
from ude_offboard.log.topics import STATE_TOPIC

SMALL = """
[campaign]
name = "small"
cases = 24
seed = 5
duration_s = 1.0
mode = "recovery"
controllers = ["ude", "hybrid"]
physics_hz = 400.0
shard_cases = 8
worst_cases = 3

[initial]
attitude = "uniform"
body_rate_max_rad_s = 10.0

[uncertainty]
mass_rel = 0.1
motor_time_constant_s = [0.008, 0.012]
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    path = tmp_path_factory.mktemp("campaign") / "small.toml"
    path.write_text(SMALL, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def local_2(small):
    return run_campaign(load_campaign(str(small)), workers=2)


def test_cli_on_one_worker_writes_the_results_of_two(small, local_2, tmp_path):
    out = tmp_path / "out"
    code = main(["campaign", str(small), "--out", str(out), "--workers", "1",
                 "--allow-failures", "-q"])
    assert code == 0
    with open(out / "results.csv", encoding="utf-8") as f:
        table = list(csv.reader(f))
    header, body = rows(local_2)  # the same cases, to the bit, from 2 processes
    assert table[0] == header and len(table) == 1 + 2 * 24
    assert table[1:] == [["" if v is None else repr(v) if isinstance(v, float) else str(v)
                          for v in r] for r in body]
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert [g["controller"] for g in s["groups"]] == ["ude", "hybrid"]
    assert s["groups"][0]["cases"] == 24 and len(s["groups"][0]["worst"]) == 3
    assert (out / "figures" / "hist_t_level_s.png").stat().st_size > 0
    assert 0.0 < summary(local_2)["groups"][0]["success_rate"] <= 1.0


@pytest.mark.skipif(not ray_available(), reason="ray is not installed (the ray extra)")
def test_ray_gives_the_local_results(small, local_2):
    res = run_campaign(load_campaign(str(small)), backend="ray", workers=2)
    assert res.backend == "ray"
    assert rows(res) == rows(local_2)


def test_replay_case_reproduces_the_campaign_row(small, local_2, tmp_path):
    spec = load_campaign(str(small))
    k = 13
    for r in replay_case(spec, k, tmp_path):
        t = local_2.tables[(r.controller, r.preset)]
        i = list(t["case"]).index(k)
        for key, value in r.results.items():
            assert value == pytest.approx(t[key][i], rel=1e-9, abs=1e-9, nan_ok=True), key
        assert r.results["t_level_s"] == t["t_level_s"][i] or (
            r.results["t_level_s"] != r.results["t_level_s"])  # the same control step
        log = read_log(r.log_path)
        states = log.messages(STATE_TOPIC)
        assert len(states) == spec.steps
        assert log.metadata_json("case")["case"] == k


def test_a_bad_campaign_file_is_a_one_line_config_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL.replace("mass_rel = 0.1", "mass_rel = 2.0"), encoding="utf-8")
    assert main(["campaign", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "uncertainty.mass_rel" in err[0]
    with pytest.raises(Exception, match=r"campaign\.wrong"):
        spec_from_dict({"campaign": {"name": "x", "cases": 1, "seed": 0, "duration_s": 1.0,
                                     "mode": "recovery", "wrong": 1}})


def test_bundled_campaigns_load():
    for name in ("recovery_10k", "recovery_rest_10k", "robust_case2"):
        spec = load_campaign(name)
        assert spec.cases >= 1000 and Path(name).stem == spec.name


def test_bundled_px4_attitude_campaign_loads():
    from sim_vehicle.estimator import ESTIMATORS  # the names spec.py must mirror
    from ude_offboard.campaign.spec import ESTIMATORS as NAMES
    assert NAMES == ESTIMATORS
    spec = load_campaign("px4_sih_robust")
    assert spec.output == "attitude" and spec.presets == ("hand", "tuned_attitude")
    assert spec.cases >= 200 and spec.name == "px4_sih_robust"


def _px4_spec(duration_s: float) -> dict:
    doc = {"campaign": {"name": "px4", "cases": 6, "seed": 7, "duration_s": duration_s,
                        "mode": "lissajous", "config": "px4_sih_quadx", "presets": ["hand"],
                        "output": "attitude", "physics_hz": 400.0, "metrics_from_s": 1.0},
           "uncertainty": {"mass_rel": 0.2, "inertia_rel": 0.2, "com_offset_max_m": 0.01},
           "wind": {"mean_max_m_s": 2.0, "gust_std_m_s": [0.3, 0.3, 0.1],
                    "drag_linear_n_s_m": 1.0},
           "sensors": {"position_noise_m": 0.02, "velocity_noise_m_s": 0.05,
                       "gyro_noise_rad_s": 0.01, "attitude_noise_rad": 0.002}}
    return doc


def test_attitude_output_batched_equals_one_at_a_time_and_tracks():
    """`output = "attitude"`: the companion through PX4's attitude and rate loops at 125 Hz,
    six uncertain vehicles flown at once and one by one, agree to 1e-9; all track."""
    spec = spec_from_dict(_px4_spec(4.0))
    params = campaign_params(spec.config, "hand", "ude")
    cases = draw_cases(spec, params.vehicle, 0, spec.cases)
    batch = fly_cases(spec, params, cases)
    for k in range(spec.cases):
        one = fly_cases(spec, params, cases.scalar(k), scalar=True)
        for key, value in one.items():
            assert value[0] == pytest.approx(batch[key][k], rel=1e-9, abs=1e-9), (key, k)
    assert batch["valid"].all() and not batch["below_ground"].any()
    assert (batch["peak_error_m"] < 0.5).all()  # the Lissajous flown, not just survived


def test_attitude_output_needs_px4_loops_and_a_flight_stack():
    doc = _px4_spec(2.0)
    doc["campaign"]["config"] = "mambo"  # the Mambo flies its own loops
    doc["campaign"]["presets"] = ["default"]
    spec = spec_from_dict(doc)
    params = campaign_params(spec.config, "default", "ude")
    with pytest.raises(ConfigError, match=r"campaign\.output"):
        fly_cases(spec, params, draw_cases(spec, params.vehicle, 0, 2))


def _hover_spec(sensors: dict) -> dict:
    return {"campaign": {"name": "est", "cases": 4, "seed": 11, "duration_s": 3.0,
                         "mode": "hover", "physics_hz": 400.0, "metrics_from_s": 0.5},
            "uncertainty": {"mass_rel": 0.1}, "sensors": sensors}


def test_estimator_errors_and_delay_batched_equal_one_at_a_time():
    """The estimator's wandering bias and white noise (sim_vehicle/estimator.py on arrays)
    and a sensor delay: batched and one at a time agree; the bias moves the true vehicle."""
    spec = spec_from_dict(_hover_spec({"estimator": "gps_ekf", "delay_s": 0.02,
                                       "gyro_noise_rad_s": 0.005}))
    params = campaign_params(spec.config, "default", "ude")
    cases = draw_cases(spec, params.vehicle, 0, spec.cases)
    batch = fly_cases(spec, params, cases)
    for k in range(spec.cases):
        one = fly_cases(spec, params, cases.scalar(k), scalar=True)
        for key, value in one.items():
            assert value[0] == pytest.approx(batch[key][k], rel=1e-9, abs=1e-9), (key, k)
    clean = fly_cases(spec_from_dict(_hover_spec({})), params, cases)
    assert batch["valid"].all() and clean["valid"].all()
    # the controller holds its estimate, so the truth sits a bias (0.15-0.25 m sigma) away
    assert batch["rmse_m"].mean() > 3.0 * clean["rmse_m"].mean() + 0.02
