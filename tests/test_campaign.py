"""Campaigns: a small campaign file through `ude-offboard campaign`, the same results from one
worker as from two and from Ray (local mode, 2 CPUs), `--replay-case` reproducing a case's
row as a single flight with its MCAP log, and a bad campaign file as a one-line error."""

import csv
import json
from pathlib import Path

import pytest

from ude_offboard.campaign.replay import replay_case
from ude_offboard.campaign.results import rows, summary
from ude_offboard.campaign.run import ray_available, run_campaign
from ude_offboard.campaign.spec import load_campaign, spec_from_dict
from ude_offboard.cli import main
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
