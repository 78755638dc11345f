"""Config loading: presets, round trip, and every broken entry named by its dotted key."""

import copy
import json
import tomllib
from pathlib import Path

import pytest

from ude_offboard.config import bundled_params
from ude_offboard.control import (
    load_params,
    params_from_dict,
    params_to_dict,
)
from ude_offboard.errors import ConfigError

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "mambo.toml"
DOC = tomllib.loads(CONFIG.read_text())


def test_paper_preset_is_table_1_as_printed():
    p = load_params(CONFIG, preset="paper")
    assert p.preset == "paper" and p.controller == "ude"
    assert p.attitude.t_q_s == pytest.approx((1 / 60, 1 / 50, 1 / 20))
    assert p.attitude.c1 == (1.0, 1.0, 1.0) and p.attitude.c2 == (2.0, 2.0, 2.0)
    assert p.position.t_xi_s == pytest.approx((1 / 40, 1 / 40, 1 / 20))
    assert p.position.k1 == (1.0, 1.0, 1.0) and p.position.k2 == (2.0, 2.0, 2.0)
    assert p.reference_model.a_m1 == (100.0, 100.0, 25.0)
    assert p.reference_model.a_m2 == (20.0, 20.0, 10.0)
    h = p.hybrid  # Case III gains of [1] as printed
    assert h.k1 == (70.0, 70.0, 10.0) and h.k2 == (0.01, 0.01, 0.3)
    assert h.lambda1 == (10.0,) * 3 and h.lambda2 == (10.0,) * 3 and h.delta == 0.15
    assert h.j_u == (0.01, 0.01, 0.02) and h.kp == (0.03, 0.03, 0.01)
    assert h.kd == (0.06, 0.06, 0.02)
    assert p.vehicle.mass_kg == 0.063

    assert p.toss == bundled_params().toss  # Section V.C.1 thresholds as printed
    assert p.vehicle.inertia_kg_m2 == (5.82857e-5, 7.16914e-5, 1.0e-4)


def test_bundled_params_is_the_default_preset_of_the_bundled_config():
    p = load_params(CONFIG)
    assert p.preset == "default" and bundled_params() == p
    assert p.position.t_xi_s == pytest.approx((1 / 15, 1 / 15, 1 / 20))


@pytest.mark.parametrize("preset", ["paper", "default"])
@pytest.mark.parametrize("controller", [None, "ude", "hybrid"])
def test_round_trip(preset, controller):
    p = load_params(CONFIG, preset=preset, controller=controller)
    d = params_to_dict(p)
    assert params_from_dict(json.loads(json.dumps(d))) == p
    if controller:
        assert p.controller == controller


def broken(path, value):
    doc = copy.deepcopy(DOC)
    node = doc
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


@pytest.mark.parametrize("path, value, key", [
    (("presets", "default", "position", "k1"), [1.0, -1.0, 1.0], "presets.default.position.k1[1]"),
    (("presets", "default", "position", "k1"), [1.0, 1.0], "presets.default.position.k1"),
    (("presets", "default", "position", "k2"), "fast", "presets.default.position.k2"),
    (("presets", "default", "position", "t_xi_s"), [0.1, 0.0, 0.1],
     "presets.default.position.t_xi_s[1]"),
    (("presets", "default", "position", "tilt_max_deg"), 95.0,
     "presets.default.position.tilt_max_deg"),
    (("presets", "default", "position", "tilt_max_deg"), True,
     "presets.default.position.tilt_max_deg"),
    (("presets", "default", "position", "thrust_min_n"), 0.0,
     "presets.default.position.thrust_min_n"),
    (("presets", "default", "position", "thrust_max_n"), 5.0,
     "presets.default.position.thrust_max_n"),
    (("presets", "default", "position", "thrust_max_n"), 0.5,
     "presets.default.position.thrust_max_n"),
    (("presets", "default", "position", "init"), "warm", "presets.default.position.init"),
    (("presets", "default", "position", "gain"), 1.0, "presets.default.position.gain"),
    (("presets", "default", "reference_model", "a_m1"), [1.0, float("nan"), 1.0],
     "presets.default.reference_model.a_m1[1]"),
    (("presets", "default", "attitude", "t_q_s"), [0.01, 0.01, -1.0],
     "presets.default.attitude.t_q_s[2]"),
    (("presets", "default", "attitude"), [1, 2], "presets.default.attitude"),
    (("presets", "default", "controller"), "pid", "presets.default.controller"),
    (("presets", "default", "extra"), {}, "presets.default.extra"),
    (("presets", "default", "hybrid", "delta"), 2.0, "presets.default.hybrid.delta"),
    (("presets", "default", "hybrid", "foo"), 2.0, "presets.default.hybrid.foo"),
    (("presets", "default", "toss", "height_m"), -1.0, "presets.default.toss.height_m"),
    (("presets", "default", "toss", "stage_count"), 5, "presets.default.toss.stage_count"),
    (("vehicle", "mass_kg"), -0.063, "vehicle.mass_kg"),
    (("vehicle", "inertia_kg_m2"), [1e-5, 1e-5], "vehicle.inertia_kg_m2"),
    (("vehicle", "wingspan_m"), 1.0, "vehicle.wingspan_m"),
    (("presets",), [], "presets"),
    (("unexpected",), 1, "unexpected"),
])
def test_broken_configs_name_the_key(path, value, key):
    with pytest.raises(ConfigError) as e:
        params_from_dict(broken(path, value), preset="default")
    assert e.value.key == key
    assert "expected" in str(e.value) and "found" in str(e.value)


def test_unknown_preset_and_controller_override():
    with pytest.raises(ConfigError) as e:
        params_from_dict(DOC, preset="aggressive")
    assert e.value.key == "presets" and "default" in e.value.expected
    with pytest.raises(ConfigError) as e:
        params_from_dict(DOC, preset="default", controller="pid")
    assert e.value.key == "presets.default.controller"


@pytest.mark.parametrize("path, key", [
    (("presets", "default", "position", "k1"), "presets.default.position.k1"),
    (("presets", "default", "position", "init"), "presets.default.position.init"),
    (("presets", "default", "attitude"), "presets.default.attitude"),
    (("presets", "default", "controller"), "presets.default.controller"),
    (("vehicle", "mass_kg"), "vehicle.mass_kg"),
    (("vehicle",), "vehicle"),
])
def test_a_missing_key_is_an_error_naming_it(path, key):
    """The presets are the one source of the gains: nothing missing is filled in."""
    with pytest.raises(ConfigError) as e:
        params_from_dict(broken(path, KeyError), preset="default")
    assert e.value.key == key and e.value.found == "missing"


def test_empty_preset_and_empty_config_are_errors():
    with pytest.raises(ConfigError) as e:
        params_from_dict({"presets": {"bare": {}}}, preset="bare")
    assert e.value.key == "vehicle"
    with pytest.raises(ConfigError) as e:
        params_from_dict({"vehicle": DOC["vehicle"], "presets": {"bare": {}}}, preset="bare")
    assert e.value.key.startswith("presets.bare.") and e.value.found == "missing"
    with pytest.raises(ConfigError):
        params_from_dict({})


def test_hybrid_and_toss_tables_are_optional_until_used():
    doc = copy.deepcopy(DOC)
    del doc["presets"]["default"]["hybrid"], doc["presets"]["default"]["toss"]
    p = params_from_dict(doc)
    assert p.hybrid is None and p.toss is None
    with pytest.raises(ConfigError) as e:
        params_from_dict(doc, controller="hybrid")
    assert e.value.key == "presets.default.hybrid"


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError):
        load_params(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle\nmass_kg = 1")
    with pytest.raises(ConfigError) as e:
        load_params(bad)
    assert "TOML" in e.value.expected
