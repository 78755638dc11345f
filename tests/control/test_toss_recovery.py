"""Toss recovery (Section V.C.1): each stage transition, then closed-loop recoveries from the
paper's release attitude against the rigid body with rotor limits and against the Plant."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from harness import ClosedLoop

from ude_offboard.config import bundled_params
from ude_offboard.control import Cascade, Command, load_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.toss_recovery import STAGE_NAMES, TossRecovery
from ude_offboard.control.types import Measurement, Mission
from ude_offboard.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = bundled_params().vehicle
G = VEHICLE.gravity_m_s2
HELD = (0.0, 0.0, -G)  # specific force in the hand, level
FREE = (0.0, 0.0, 0.0)
RELEASE_Q = qm.from_euler_zyx(*(math.radians(a) for a in (-159.556, -62.748, -169.603)))


def meas(accel=FREE, q=qm.IDENTITY, omega=(0.0, 0.0, 0.0), pos=(0.0, 0.0, -1.5),
         vel=(0.0, 0.0, 0.0)) -> Measurement:
    return Measurement(pos_ned_m=pos, vel_ned_m_s=vel, q_wxyz=q, omega_frd_rad_s=omega,
                       accel_frd_m_s2=accel)


def test_defaults_are_the_papers_thresholds() -> None:
    p = bundled_params().toss
    assert (p.launch_accel_m_s2, p.launch_window_s, p.level_angle_deg, p.level_rate_rad_s,
            p.height_m, p.vz_max_m_s, p.vxy_max_m_s) == (3.0, 0.02, 10.0, 1.0, 1.0, 0.5, 0.2)
    assert isinstance(TossRecovery(bundled_params().toss, VEHICLE), Mission)
    assert [STAGE_NAMES[k] for k in range(1, 6)] == [
        "launch detection", "attitude", "height", "horizontal velocity", "position hold"]


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [({"launch_accel_m_s2": 0.0}, "toss.launch_accel_m_s2"),
     ({"launch_window_s": -0.02}, "toss.launch_window_s"),
     ({"level_angle_deg": 95.0}, "toss.level_angle_deg"),
     ({"height_m": "1"}, "toss.height_m"),
     ({"vxy_max_m_s": float("inf")}, "toss.vxy_max_m_s")],
)
def test_invalid_params_name_the_key(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError) as e:
        replace(bundled_params().toss, **kwargs)
    assert e.value.key == key


def feed(mission: TossRecovery, t0: float, t1: float, rate_hz: float, accel) -> float | None:
    """Feed accelerometer samples on [t0, t1); the time stage 2 was entered, if it was."""
    n = round((t1 - t0) * rate_hz)
    for k in range(n):
        t = t0 + k / rate_hz
        mission.reference(t, meas(accel=accel))
        if mission.stage == 2:
            return t
    return None


def test_waits_in_the_hand_with_motors_off() -> None:
    m = TossRecovery(bundled_params().toss, VEHICLE)
    q_hand = qm.from_euler_zyx(0.3, -1.0, 2.0)
    for k in range(200):
        ref = m.reference(0.005 * k, meas(accel=qm.rotate_inverse(q_hand, (0, 0, -G)),
                                          q=q_hand, omega=(0.0, -5.0, 0.0)))
        assert m.stage == 1 and m.stage_name == "launch detection"
        assert not m.motors_enabled
        assert ref.thrust_n == 0.0 and ref.attitude_wxyz == pytest.approx(q_hand)
    assert m.accel_norm_avg_m_s2 == pytest.approx(G)


@pytest.mark.parametrize("rate_hz", [200.0, 1000.0])
def test_launch_is_the_20ms_average_below_3(rate_hz: float) -> None:
    m = TossRecovery(bundled_params().toss, VEHICLE)
    assert feed(m, 0.0, 1.0, rate_hz, HELD) is None
    t_launch = feed(m, 1.0, 1.2, rate_hz, FREE)
    assert t_launch is not None
    # Every sample in the last 20 ms counts: the average drops below 3 m/s^2 once fewer than
    # 3/g of the samples in the window are still "in the hand".
    n_window = round(0.02 * rate_hz) + 1
    n_held_max = math.ceil(3.0 / G * n_window) - 1
    expected = 1.0 + (n_window - n_held_max - 1) / rate_hz
    assert t_launch == pytest.approx(expected, abs=1e-9)
    assert 1.012 <= t_launch <= 1.016  # the same ~14 ms at both rates: the window is in time
    assert m.stage_times_s == {2: t_launch} and m.motors_enabled


def test_a_short_dip_is_not_a_launch() -> None:
    m = TossRecovery(bundled_params().toss, VEHICLE)
    feed(m, 0.0, 0.5, 200.0, HELD)
    m.reference(0.5, meas(accel=FREE))  # one free-fall-like sample (a jolt)
    feed(m, 0.505, 1.0, 200.0, HELD)
    assert m.stage == 1
    # 2 m/s^2 in the hand (a hand moving down fast) for 10 ms, still not below the average.
    feed(m, 1.0, 1.01, 200.0, (0.0, 0.0, -2.0))
    feed(m, 1.01, 1.2, 200.0, HELD)
    assert m.stage == 1


def test_needs_a_full_window_and_ignores_bad_samples() -> None:
    m = TossRecovery(bundled_params().toss, VEHICLE)
    # Switched on already falling: no decision before 20 ms of data.
    m.reference(0.0, meas(accel=FREE))
    m.reference(0.01, meas(accel=(float("nan"), 0.0, 0.0)))
    assert m.stage == 1
    m.reference(0.015, meas(accel=FREE))
    assert m.stage == 1
    m.reference(0.02, meas(accel=FREE))
    assert m.stage == 2


def launched(**params) -> TossRecovery:
    m = TossRecovery(replace(bundled_params().toss, **params), VEHICLE)
    feed(m, 0.0, 0.1, 200.0, HELD)
    assert feed(m, 0.1, 0.2, 200.0, FREE) is not None
    return m


def test_stage_2_levels_with_the_weight() -> None:
    m = launched()
    ref = m.reference(0.2, meas(q=RELEASE_Q, omega=(0.0, -5.0, 0.0)))
    assert m.stage == 2 and m.stage_name == "attitude"
    assert ref.attitude_wxyz == (1.0, 0.0, 0.0, 0.0)
    assert ref.thrust_n == pytest.approx(VEHICLE.mass_kg * G)


@pytest.mark.parametrize(
    ("roll_deg", "pitch_deg", "omega", "switches"),
    [(9.0, -9.0, (0.9, -0.9, 3.0), True),  # yaw rate does not matter
     (11.0, 0.0, (0.0, 0.0, 0.0), False),
     (0.0, -11.0, (0.0, 0.0, 0.0), False),
     (0.0, 0.0, (1.1, 0.0, 0.0), False),
     (0.0, 0.0, (0.0, -1.1, 0.0), False)],
)
def test_stage_2_to_3_needs_level_and_slow(roll_deg, pitch_deg, omega, switches) -> None:
    m = launched()
    q = qm.from_euler_zyx(math.radians(roll_deg), math.radians(pitch_deg), math.radians(170.0))
    ref = m.reference(0.3, meas(q=q, omega=omega, pos=(0.4, -0.3, -1.2)))
    assert m.stage == (3 if switches else 2)
    if switches:
        assert ref.attitude_wxyz is None and ref.axis_modes == ("off", "off", "pos")
        assert ref.pos_ned_m[2] == -1.0 and ref.vel_ned_m_s == (0.0, 0.0, 0.0)
        assert ref.yaw_rad == 0.0
        assert m.stage_times_s[3] == 0.3


def to_stage(target: int, **params) -> TossRecovery:
    m = launched(**params)
    if target >= 3:
        m.reference(0.3, meas(vel=(1.0, 1.0, 2.0)))
    if target >= 4:
        m.reference(0.4, meas(vel=(1.0, 1.0, 0.1)))
    assert m.stage == target
    return m


def test_stage_3_to_4_on_vertical_speed() -> None:
    m = to_stage(3)
    m.reference(0.35, meas(vel=(0.0, 0.0, -0.6)))  # rising fast
    assert m.stage == 3
    ref = m.reference(0.4, meas(vel=(2.0, -2.0, 0.45)))
    assert m.stage == 4 and m.stage_name == "horizontal velocity"
    assert ref.axis_modes == ("vel", "vel", "pos")
    assert ref.vel_ned_m_s == (0.0, 0.0, 0.0) and ref.pos_ned_m[2] == -1.0


def test_stage_4_to_5_captures_the_position() -> None:
    m = to_stage(4)
    m.reference(0.45, meas(vel=(0.25, 0.0, 0.0)))
    m.reference(0.5, meas(vel=(0.0, -0.21, 0.0)))
    assert m.stage == 4
    ref = m.reference(0.55, meas(vel=(0.2, -0.2, 0.3), pos=(1.5, -0.7, -1.1)))
    assert m.stage == 5 and m.stage_name == "position hold"
    assert ref.axis_modes == ("pos", "pos", "pos") and ref.pos_ned_m == (1.5, -0.7, -1.0)
    ref = m.reference(0.6, meas(vel=(1.0, 1.0, 1.0), pos=(3.0, 3.0, -3.0)))
    assert m.stage == 5 and ref.pos_ned_m == (1.5, -0.7, -1.0)  # captured once, never left
    assert sorted(m.stage_times_s) == [2, 3, 4, 5]
    assert m.stage_times_s[5] == 0.55


def test_one_stage_per_step_and_custom_height() -> None:
    m = TossRecovery(replace(bundled_params().toss, height_m=1.6), VEHICLE,
                     hold_duration_s=1.0)
    feed(m, 0.0, 0.1, 200.0, HELD)
    stages = []
    for k in range(10):
        ref = m.reference(0.1 + 0.005 * k, meas())
        stages.append(m.stage)
    assert stages[:8] == [1, 1, 1, 2, 3, 4, 5, 5]  # launch on the 4th free-fall sample
    assert ref.pos_ned_m == (0.0, 0.0, -1.6)
    assert not m.done
    m.reference(m.stage_times_s[5] + 1.01, meas())
    assert m.done
    m.reset()
    assert m.stage == 1 and m.stage_times_s == {} and not m.done


# --- closed loop ---------------------------------------------------------------------------

class Runner:
    """The runner contract of toss_recovery.py: motors stopped and the cascade reset until
    the mission enables them."""

    def __init__(self, cascade: Cascade, mission: TossRecovery) -> None:
        self.cascade, self.mission = cascade, mission

    def update(self, dt_s: float, m: Measurement, ref) -> Command:
        if not self.mission.motors_enabled:
            self.cascade.reset()
            return Command(0.0, (0.0, 0.0, 0.0), m.q_wxyz, (0.0, 0.0, 0.0), True)
        return self.cascade.update(dt_s, m, ref)


def fly_toss(pos0, vel0, omega0, seconds=8.0, controller="ude"):
    params = load_params(ROOT / "configs" / "mambo.toml", preset="default", controller=controller)
    mission = TossRecovery(bundled_params().toss, params.vehicle)
    # In the hand for 0.5 s before the release (mission time < 0).
    for k in range(100):
        mission.reference(-0.5 + 0.005 * k, meas(accel=qm.rotate_inverse(RELEASE_Q, (0, 0, -G)),
                                                 q=RELEASE_Q))
    sim = ClosedLoop(params, controller=Runner(Cascade(params), mission), pos0=pos0, vel0=vel0,
                     q0=RELEASE_Q, omega0=omega0, rotor_limits=True, motor_lag_s=0.01,
                     ground=True)
    sim.act_rotors = [0.0] * 4  # rotors stopped at release
    sim.act_thrust = 0.0
    log = sim.run(seconds, mission.reference)
    return mission, sim, log


@pytest.mark.parametrize(
    ("pos0", "vel0", "omega0"),
    [
        # The paper's toss (configs/scenarios/case1_toss.toml): 1.5 m up, tossed up at 1.5 m/s,
        # spinning nose-over at 5 rad/s: level 0.34 s after the launch is detected, lowest
        # 1.2 m before settling at 1 m (0.3 m below the release height).
        ((0.0, 0.0, -1.5), (0.3, 0.0, -1.5), (0.0, -5.0, 0.0)),
        # The same spin about other axes.
        ((0.0, 0.0, -1.5), (0.3, 0.0, -1.5), (-2.9, -4.1, 0.1)),
        ((0.0, 0.0, -1.5), (0.3, 0.0, -1.5), (0.8, -0.6, 4.9)),
        # No toss at all, dropped from 2 m: it falls about 1.4 m before the height loop
        # catches it (dropped from 1.5 m it bottoms out about 0.3 m above the ground).
        ((0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (0.0, -5.0, 0.0)),
    ],
)
def test_recovers_from_the_papers_release_attitude(pos0, vel0, omega0) -> None:
    check_recovery(*fly_toss(pos0, vel0, omega0))


def test_the_comparison_controller_recovers_too() -> None:
    mission, sim, log = fly_toss((0.0, 0.0, -1.5), (0.3, 0.0, -1.5), (0.0, -5.0, 0.0),
                                 controller="hybrid")
    check_recovery(mission, sim, log)
    assert sim.ctrl.cascade.hybrid_attitude is not None


def check_recovery(mission: TossRecovery, sim: ClosedLoop, log) -> None:
    times = mission.stage_times_s
    assert sorted(times) == [2, 3, 4, 5]
    assert times[2] < times[3] < times[4] < times[5] < 4.0
    assert times[2] <= 0.02  # launch detected within the window after the release
    lowest_z = max(p[2] for p in log.pos)
    assert lowest_z < -0.3, f"altitude at the lowest point {-lowest_z:.2f} m"
    assert not sim.body.landed
    # Hovering at the captured position, 1 m up, level, at rest.
    s = sim.body.state
    hold = mission.hold_pos_ned_m
    assert all(abs(s.pos_ned_m[i] - hold[i]) < 0.03 for i in range(3))
    assert qm.tilt_rad(s.q_wxyz) < math.radians(2.0)
    assert max(abs(v) for v in s.vel_ned_m_s) < 0.05
    assert all(cmd.valid for cmd in log.cmd)


def test_case1_scenario_on_the_plant() -> None:
    """The same on the full simulated vehicle: held in the hand for 2.4 s after arming
    (|a| = g), IMU noise, mixer with rotor limits and motor lag
    (configs/scenarios/case1_toss.toml), thresholds from the preset's [toss] table."""
    from sim_vehicle.plant import Plant
    from sim_vehicle.scenario import load_scenario

    params = load_params(ROOT / "configs" / "mambo.toml", preset="default")
    plant = Plant(params.vehicle, load_scenario(ROOT / "configs" / "scenarios" / "case1_toss.toml"))
    plant.start_release_clock()  # "armed in OFFBOARD" now: released 2.4 s later
    mission = TossRecovery(params.toss, params.vehicle)
    ctrl = Cascade(params)
    dt = 0.005
    lowest_z = -10.0
    for _ in range(round(10.0 / dt)):
        s = plant.sensors()
        m = Measurement(s.pos_ned_m, s.vel_ned_m_s, s.q_wxyz, s.omega_frd_rad_s,
                        s.accel_frd_m_s2)
        ref = mission.reference(s.t_s, m)
        if mission.motors_enabled:
            cmd = ctrl.update(dt, m, ref)
            assert cmd.valid
            plant.step(dt, cmd.thrust_n, cmd.torque_frd_nm)
        else:
            ctrl.reset()
            plant.step(dt, 0.0, (0.0, 0.0, 0.0))
        lowest_z = max(lowest_z, plant.truth.pos_ned_m[2])
        assert not plant.landed
    times = mission.stage_times_s
    assert sorted(times) == [2, 3, 4, 5]
    assert 2.4 < times[2] <= 2.4 + 0.02 < times[3] < times[4] < times[5] < 6.0
    assert lowest_z < -0.5
    truth = plant.truth
    assert all(abs(truth.pos_ned_m[i] - mission.hold_pos_ned_m[i]) < 0.05 for i in range(3))
    assert qm.tilt_rad(truth.q_wxyz) < math.radians(3.0)


def test_bad_samples_cause_no_transition() -> None:
    m = to_stage(2)
    nan = float("nan")
    m.reference(0.3, meas(q=(nan, 0.0, 0.0, 0.0)))
    m.reference(0.31, meas(omega=(0.0, nan, 0.0)))
    assert m.stage == 2
    m = to_stage(4)
    ref = m.reference(0.5, meas(vel=(0.0, 0.0, 0.0), pos=(nan, 0.0, -1.0)))
    assert m.stage == 4 and ref.is_finite()
