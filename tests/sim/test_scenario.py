"""Scenario TOML loading: the shipped files, the default, and every kind of error."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from sim_vehicle.scenario import Scenario, load_scenario, scenario_from_dict
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.errors import ConfigError

SCENARIOS = Path(__file__).resolve().parents[2] / "configs" / "scenarios"
SHIPPED = ["hover", "hover_air", "case1_toss", "case2_wind", "case3_nominal", "case3_coin_step"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load(name: str) -> None:
    s = load_scenario(SCENARIOS / f"{name}.toml")
    assert s.physics_rate_hz == 1000.0
    assert s.source.endswith(f"{name}.toml")
    assert scenario_from_dict(s.as_dict(), s.source) == s
    assert json.loads(json.dumps(s.as_dict())) == s.as_dict()


def test_paper_cases() -> None:
    c1 = load_scenario(SCENARIOS / "case1_toss.toml")
    r, p, y = (math.degrees(a) for a in qm.to_euler_zyx(c1.initial.q_wxyz))
    assert (r, p, y) == pytest.approx((-159.556, -62.748, -169.603), abs=1e-6)
    assert c1.initial.release_time_s == 2.4
    assert math.hypot(*c1.initial.omega_frd_rad_s) == pytest.approx(5.0)
    assert c1.initial.vel_ned_m_s[2] < 0.0 and c1.initial.pos_ned_m[2] == pytest.approx(-1.5)
    c2 = load_scenario(SCENARIOS / "case2_wind.toml")
    assert math.hypot(*c2.wind.mean_ned_m_s) == pytest.approx(1.6)
    assert c2.initial.pos_ned_m == (0.0, 0.0, 0.0)
    c3 = load_scenario(SCENARIOS / "case3_coin_step.toml")
    assert c3.payload.mass_kg == 0.006 and c3.payload.offset_frd_m[1] != 0.0
    (inj,) = c3.injections
    # The paper's step comes 20 s into its run; ours 20 s into the Lissajous (the scenario
    # clock also counts the set-up and take-off before it).
    assert inj.kind == "torque" and inj.value == (0.002, 0.002, 0.0) and inj.start_s >= 20.0
    assert load_scenario(SCENARIOS / "hover_air.toml").initial.pos_ned_m == (0.0, 0.0, -1.0)


def test_default_is_on_the_ground_level() -> None:
    s = Scenario()
    assert s.initial.pos_ned_m == (0.0, 0.0, 0.0)
    assert s.initial.q_wxyz == qm.IDENTITY and s.initial.release_time_s == 0.0
    assert s.physics_dt_s == pytest.approx(1e-3)
    assert scenario_from_dict({}) == Scenario()


def test_vehicle_overrides() -> None:
    s = scenario_from_dict({"vehicle": {"mass_kg": 0.07, "inertia_kg_m2": [6e-5, 7e-5, 1e-4]}})
    v = s.vehicle_params(bundled_params().vehicle)
    assert v.mass_kg == 0.07 and v.inertia_kg_m2 == (6e-5, 7e-5, 1e-4)


BAD = [
    ({"wnd": {}}, "wnd"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"physics_rate_hz": 0}, "physics_rate_hz"),
    ({"description": 3}, "description"),
    ({"initial": {"pos": [0, 0, 0]}}, "initial.pos"),
    ({"initial": {"pos_ned_m": [0, 0]}}, "initial.pos_ned_m"),
    ({"initial": {"pos_ned_m": [0, 0, "x"]}}, "initial.pos_ned_m[2]"),
    ({"initial": {"pos_ned_m": [0, 0, 1.0]}}, "initial.pos_ned_m[2]"),
    ({"initial": {"q_wxyz": [1, 0, 0, 0], "euler_deg": [0, 0, 0]}}, "initial.euler_deg"),
    ({"initial": {"q_wxyz": [1, 1, 0, 0]}}, "initial.q_wxyz"),
    ({"initial": {"release_time_s": -1}}, "initial.release_time_s"),
    ({"initial": {"motors_at_hover": 1}}, "initial.motors_at_hover"),
    ({"initial": 3}, "initial"),
    ({"vehicle": {"mass": 0.07}}, "vehicle.mass"),
    ({"vehicle": {"mass_kg": -0.07}}, "vehicle.mass_kg"),
    ({"wind": {"mean_ned_m_s": [1, 2]}}, "wind.mean_ned_m_s"),
    ({"wind": {"gust": 1}}, "wind.gust"),
    ({"wind": {"drag_linear_n_s_m": -1}}, "wind.drag_linear_n_s_m"),
    ({"payload": {"mass_kg": "six"}}, "payload.mass_kg"),
    ({"injection": {"kind": "torque"}}, "injection"),
    ({"injection": [{"kind": "torque"}]}, "injection[0]"),
    ({"injection": [{"kind": "torque", "value": [0, 0, 0], "when": 1}]}, "injection[0].when"),
    ({"injection": [{"kind": "torque", "value": [0, 0, 0]}, {"kind": "x", "value": [0, 0, 0]}]},
     "injection[1].kind"),
    ({"injection": [{"kind": "force", "value": [0, 0, 0], "start_s": 5, "end_s": 1}]},
     "injection[0].end_s"),
    ({"sensors": {"delay_samples": 3}}, "sensors.delay_samples"),
    ({"sensors": {"noise": 3}}, "sensors.noise"),
]


@pytest.mark.parametrize(("doc", "key"), BAD)
def test_errors_name_the_key(doc: dict, key: str) -> None:
    with pytest.raises(ConfigError) as e:
        scenario_from_dict(doc)
    assert e.value.key == key
    assert "expected" in str(e.value) and "found" in str(e.value)


def test_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[initial\npos_ned_m = 1\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="valid TOML"):
        load_scenario(bad)
    with pytest.raises(ConfigError, match="readable"):
        load_scenario(tmp_path / "missing.toml")
    ok = tmp_path / "ok.toml"
    ok.write_text('seed = 4\n[initial]\neuler_deg = [90.0, 0.0, 0.0]\n'
                  'pos_ned_m = [0.0, 0.0, -1.0]\n', encoding="utf-8")
    s = load_scenario(ok)
    assert s.seed == 4
    assert s.initial.q_wxyz == pytest.approx((math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0))
