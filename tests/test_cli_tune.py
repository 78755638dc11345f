"""`ude-offboard analyze --output` and `ude-offboard tune [--write]`: exit codes, the printed
tables, and a --write round trip that keeps every comment and the other presets."""

import re
import shutil
import tomllib
from pathlib import Path

import pytest
import tomlkit

from ude_offboard.cli import main
from ude_offboard.config import load_params
from ude_offboard.control.analysis import analyze_output

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PX4, MAMBO = CONFIGS / "px4_sih_quadx.toml", CONFIGS / "mambo.toml"


@pytest.fixture
def px4_copy(tmp_path):
    p = tmp_path / "px4.toml"
    shutil.copy(PX4, p)
    return p


def _without_flight_stack(src: Path, dst: Path) -> Path:
    doc = tomlkit.parse(src.read_text())
    del doc["flight_stack"]
    dst.write_text(tomlkit.dumps(doc))
    return dst


def _comments(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.strip().startswith("#")]


def _in_order(needles: list[str], hay: list[str]) -> bool:
    """`needles` appear in `hay` in the same order (other lines may come between)."""
    it = iter(hay)
    return all(any(n == h for h in it) for n in needles)


@pytest.mark.parametrize("args, code", [
    ([str(PX4), "--preset", "tuned_attitude", "--output", "attitude"], 0),
    ([str(PX4), "--preset", "mambo_default", "--output", "attitude"], 1),
    ([str(PX4), "--preset", "hand", "--output", "attitude"], 1),  # at the boundary: short
    ([str(PX4), "--preset", "tuned_actuator", "--output", "actuator", "--margin-deg", "45"],
     0),
    ([str(MAMBO), "--preset", "default"], 0),  # the README's: actuator, 40 deg
    ([str(MAMBO), "--preset", "paper"], 1),
    ([str(MAMBO), "--preset", "default", "--margin-deg", "45"], 1),  # 43.8 deg with lag
    ([str(PX4), "--preset", "nope", "--output", "attitude"], 2),
])
def test_analyze_exit_codes(args, code, capsys):
    assert main(["analyze", *args]) == code
    out = capsys.readouterr().out
    if code != 2:
        assert ("does NOT meet" in out) == (code == 1)


def test_analyze_attitude_output_explains_its_columns(capsys):
    assert main(["analyze", str(PX4), "--preset", "tuned_attitude", "--output",
                 "attitude"]) == 0
    out = capsys.readouterr().out
    for col in ("PM", "w_gc", "GM+", "GM-", "w_pc", "delay", "poles"):
        assert re.search(rf"^  {re.escape(col)}\s", out, re.M), col
    assert "rad/s" in out and "dB" in out and "deg" in out
    assert "RMS tilt command" in out and "meets stability with >= 45 deg" in out


def test_analyze_attitude_output_without_flight_stack_is_a_config_error(tmp_path, capsys):
    cfg = _without_flight_stack(PX4, tmp_path / "bare.toml")
    assert main(["analyze", str(cfg), "--preset", "hand", "--output", "attitude"]) == 2
    err = capsys.readouterr().err
    assert "flight_stack" in err and "config error" in err
    assert main(["analyze", str(cfg), "--preset", "hand"]) in (0, 1)  # actuator: fine


def test_tune_write_round_trip_keeps_comments_and_other_presets(px4_copy, capsys):
    before_text = px4_copy.read_text()
    before = tomllib.loads(before_text)
    assert main(["tune", str(px4_copy), "--output", "attitude", "--write", "fresh"]) == 0
    out = capsys.readouterr().out
    assert "k1" in out and "GM+" in out and "wrote [presets.fresh]" in out
    text = px4_copy.read_text()
    after = tomllib.loads(text)
    assert {k: v for k, v in after.items() if k != "presets"} == \
        {k: v for k, v in before.items() if k != "presets"}
    for name, body in before["presets"].items():
        assert after["presets"][name] == body, name
    old_comments = _comments(before_text)
    assert _comments(text)[:len(old_comments)] == old_comments  # every comment, in order
    p = load_params(px4_copy, preset="fresh")
    assert analyze_output(p, "attitude").meets(45.0, 6.0)
    assert p.position.tilt_max_deg == 35.0  # limits from the first preset, `hand`

    # Replacing a preset in the middle (`hand`, followed by `mambo_default`) keeps every
    # comment, the next preset's heading right above its table, and the other presets.
    assert main(["tune", str(px4_copy), "--output", "actuator", "--write", "hand"]) == 0
    text2 = px4_copy.read_text()
    assert _in_order(old_comments, _comments(text2))
    head = "# The Mambo `default` preset's gains (configs/mambo.toml) exactly, with this"
    after_head = text2.split(head, 1)[1].splitlines()
    first_non_comment = next(line for line in after_head[1:] if not line.startswith("#"))
    assert first_non_comment == "[presets.mambo_default]"
    assert text2.index("[presets.hand]") < text2.index(head)
    after2 = tomllib.loads(text2)
    for name in ("mambo_default", "tuned_attitude", "tuned_actuator"):
        assert after2["presets"][name] == before["presets"][name], name
    assert after2["presets"]["fresh"] == after["presets"]["fresh"]
    assert load_params(px4_copy, preset="hand").attitude != \
        load_params(PX4, preset="hand").attitude  # replaced by the actuator design

    # Writing the same design again changes nothing.
    assert main(["tune", str(px4_copy), "--output", "actuator", "--write", "hand"]) == 0
    assert px4_copy.read_text() == text2


def test_tune_that_cannot_meet_the_margin_exits_1_and_writes_nothing(px4_copy, capsys):
    before = px4_copy.read_text()
    assert main(["tune", str(px4_copy), "--output", "attitude", "--margin-deg", "150",
                 "--write", "impossible"]) == 1
    assert "not written" in capsys.readouterr().out
    assert px4_copy.read_text() == before


def test_tune_config_errors_exit_2(tmp_path, capsys):
    cfg = _without_flight_stack(PX4, tmp_path / "bare.toml")
    assert main(["tune", str(cfg), "--output", "attitude"]) == 2
    assert main(["tune", str(PX4), "--output", "attitude", "--preset", "nope"]) == 2
    assert main(["tune", str(tmp_path / "missing.toml"), "--output", "attitude"]) == 2
    with pytest.raises(SystemExit) as e:  # --output is required
        main(["tune", str(PX4)])
    assert e.value.code == 2


def test_tune_prints_the_design_table(capsys):
    assert main(["tune", str(MAMBO), "--output", "actuator"]) == 0
    out = capsys.readouterr().out
    for row in ("attitude", "x", "y", "z"):
        assert re.search(rf"^{row}\s+\d", out, re.M), row
    assert "limited by" in out and "accepts" in out
