"""Missions: hover, the paper's Lissajous (analytic derivatives), CSV splines."""

from __future__ import annotations

import math

import pytest

from ude_offboard.control.missions import CsvTrajectory, Hover, Lissajous
from ude_offboard.control.types import Measurement, Mission, Reference
from ude_offboard.errors import ConfigError

MEAS = Measurement()


def central_diff(f, t: float, h: float = 1e-5):
    a, b = f(t + h), f(t - h)
    return tuple((x - y) / (2.0 * h) for x, y in zip(a, b, strict=True))


def test_missions_satisfy_protocol() -> None:
    csv = CsvTrajectory.from_text("0,0,0,-1,0\n1,1,0,-1,0\n")
    for m in (Hover(), Lissajous(), csv):
        assert isinstance(m, Mission)
        assert isinstance(m.reference(0.5, MEAS), Reference)
        assert isinstance(m.stage, int) and isinstance(m.stage_name, str)


def test_hover_defaults_and_duration() -> None:
    h = Hover(duration_s=2.0)
    ref = h.reference(0.0, MEAS)
    assert ref.pos_ned_m == (0.0, 0.0, -1.0)
    assert ref.vel_ned_m_s == (0.0, 0.0, 0.0) and ref.acc_ned_m_s2 == (0.0, 0.0, 0.0)
    assert ref.yaw_rad == 0.0 and ref.axis_modes == ("pos", "pos", "pos")
    assert not h.done
    h.reference(2.0, MEAS)
    assert h.done
    with pytest.raises(ConfigError) as e:
        Hover(pos_ned_m=(0.0, float("nan"), -1.0))
    assert e.value.key == "mission.hover.pos_ned_m"


def test_lissajous_is_the_papers_curve() -> None:
    m = Lissajous()
    for t in (0.0, 1.3, 7.0, 40.0):
        ref = m.reference(t, MEAS)
        assert ref.pos_ned_m == pytest.approx((math.sin(0.5 * t), math.sin(0.25 * t), -1.0))
    assert m.stage == 1 and m.stage_name == "lissajous"


@pytest.mark.parametrize("t", [0.0, 0.7, 3.1, 6.0, 12.57, 25.0])
def test_lissajous_derivatives_match_finite_differences(t: float) -> None:
    m = Lissajous(center_ne_m=(0.5, -0.2), altitude_m=1.5, amplitude_m=(0.8, 1.2),
                  omega_rad_s=(0.6, 0.3))
    pos, vel, acc = m.evaluate(t)
    assert pos[2] == -1.5
    assert vel == pytest.approx(central_diff(lambda s: m.evaluate(s)[0], t), abs=1e-8)
    assert acc == pytest.approx(central_diff(lambda s: m.evaluate(s)[1], t), abs=1e-8)


def test_lissajous_holds_first_point_before_start() -> None:
    m = Lissajous(start_time_s=5.0, duration_s=10.0)
    ref = m.reference(2.0, MEAS)
    assert m.stage == 0 and m.stage_name == "hold start"
    assert ref.pos_ned_m == (0.0, 0.0, -1.0) and ref.vel_ned_m_s == (0.0, 0.0, 0.0)
    ref = m.reference(6.0, MEAS)
    assert m.stage == 1
    assert ref.pos_ned_m == pytest.approx((math.sin(0.5), math.sin(0.25), -1.0))
    assert not m.done
    m.reference(15.0, MEAS)
    assert m.done
    m.reset()
    assert not m.done and m.stage == 0


TEXT = """t,x,y,z,yaw
# a comment
0.0, 0.0, 0.0, -1.0, 0.0
1.0, 1.0, 0.5, -1.2, 0.3
2.5, 0.5, 1.5, -1.0, 0.1

4.0, 0.0, 0.0, -1.0, -0.2
"""


def test_csv_interpolates_rows_and_is_c2() -> None:
    traj = CsvTrajectory.from_text(TEXT)
    rows = [(0.0, (0.0, 0.0, -1.0), 0.0), (1.0, (1.0, 0.5, -1.2), 0.3),
            (2.5, (0.5, 1.5, -1.0), 0.1), (4.0, (0.0, 0.0, -1.0), -0.2)]
    for t, p, yaw in rows[1:-1]:
        pos, _, _, y = traj.evaluate(t)
        assert pos == pytest.approx(p, abs=1e-12) and y == pytest.approx(yaw, abs=1e-12)
    # Derivatives are the spline's, and continuous (C2) across the knots.
    for t in (0.3, 1.7, 3.2):
        _, vel, acc, _ = traj.evaluate(t)
        assert vel == pytest.approx(central_diff(lambda s: traj.evaluate(s)[0], t), abs=1e-6)
        assert acc == pytest.approx(central_diff(lambda s: traj.evaluate(s)[1], t), abs=1e-5)
    for knot in (1.0, 2.5):
        for k in range(3):
            left = traj.evaluate(knot - 1e-9)[k]
            right = traj.evaluate(knot + 1e-9)[k]
            assert left == pytest.approx(right, abs=1e-6)
    # Clamped: at rest at both ends, so holding the end points is continuous in velocity.
    assert traj.evaluate(1e-9)[1] == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    assert traj.evaluate(4.0 - 1e-9)[1] == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_csv_holds_ends_and_reports_stages() -> None:
    traj = CsvTrajectory.from_text(TEXT, start_time_s=2.0)
    ref = traj.reference(1.0, MEAS)
    assert traj.stage == 0 and ref.pos_ned_m == (0.0, 0.0, -1.0)
    traj.reference(3.0, MEAS)
    assert traj.stage == 1 and traj.stage_name == "trajectory" and not traj.done
    ref = traj.reference(100.0, MEAS)
    assert traj.stage == 2 and traj.done
    assert ref.pos_ned_m == (0.0, 0.0, -1.0)
    assert ref.vel_ned_m_s == (0.0, 0.0, 0.0) and ref.acc_ned_m_s2 == (0.0, 0.0, 0.0)
    assert ref.yaw_rad == pytest.approx(-0.2)


def test_csv_natural_boundary() -> None:
    traj = CsvTrajectory.from_text(TEXT, bc_type="natural")
    assert traj.evaluate(1e-9)[2] == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    with pytest.raises(ConfigError):
        CsvTrajectory.from_text(TEXT, bc_type="quadratic")


def test_csv_yaw_is_unwrapped_across_pi() -> None:
    # 170 deg -> -170 deg is a 20 deg turn through 180, not 340 deg back through 0.
    text = "t x y z yaw_deg\n0 0 0 -1 170\n1 0 0 -1 -170\n2 0 0 -1 -150\n"
    traj = CsvTrajectory.from_text(text)
    for k in range(0, 21):
        yaw = traj.reference(0.1 * k, MEAS).yaw_rad
        assert -math.pi <= yaw < math.pi
        assert abs(yaw) >= math.radians(140.0)  # never swings through zero
    _, _, _, y_mid = traj.evaluate(0.5)
    assert math.radians(170.0) < y_mid < math.radians(200.0)


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("0,0,0,-1,0\n1,1,0,-1\n", 2),                 # 4 columns
        ("t,x,y,z,yaw\n0,0,0,-1,0\n1,a,0,-1,0\n", 3),  # not a number
        ("0,0,0,-1,0\n1,0,0,-1,0\nx,y,z,w,v\n", 3),    # header after data
        ("0,0,0,-1,0\n1,0,0,-1,0\n1,1,0,-1,0\n", 3),   # repeated t
        ("0,0,0,-1,0\n2,0,0,-1,0\n1,1,0,-1,0\n", 3),   # t going back
        ("0,0,0,-1,0\n1,0,nan,-1,0\n", 2),             # non-finite
    ],
)
def test_csv_errors_name_the_line(text: str, line: int) -> None:
    with pytest.raises(ConfigError) as e:
        CsvTrajectory.from_text(text, source="traj.csv")
    assert e.value.key == f"traj.csv line {line}"


def test_csv_needs_two_rows() -> None:
    with pytest.raises(ConfigError):
        CsvTrajectory.from_text("t,x,y,z,yaw\n0,0,0,-1,0\n")
    with pytest.raises(ConfigError):
        CsvTrajectory([0.0, 0.0], [(0, 0, 0), (1, 0, 0)])
