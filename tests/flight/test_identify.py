"""The identification flight (`ude-offboard identify`, docs/design.md §13): the fit against a
loop known independently, the doublet plan, and the whole command against the simulated PX4
vehicle over loopback UDP (PX4 stack: 125 Hz telemetry, estimate errors), whose attitude
loop is also flown in-process with the same doublets to give the model to recover."""

from __future__ import annotations

import json
import math
import shutil
import socket
import tomllib

import numpy as np
import pytest
from scipy import signal

from sim_vehicle import autopilot as ap
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.disturbances import WindParams
from sim_vehicle.endpoint import SimVehicle
from sim_vehicle.flight_stack import flight_stack
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import InitialState, Scenario
from sim_vehicle.vehicle import vehicle_from_config
from ude_offboard.cli import main
from ude_offboard.config import bundled_config, load_params, scenario_path
from ude_offboard.control import quaternion as qm
from ude_offboard.control.attitude_fit import fit_axis
from ude_offboard.control.identification import (
    AXES,
    DoubletParams,
    IdentificationPlan,
    doublets,
    probed,
)
from ude_offboard.control.missions import Hover
from ude_offboard.control.types import Command, Measurement
from ude_offboard.errors import ConfigError

PX4_SIH = vehicle_from_config("px4_sih_quadx")
DT = 0.005


def _zoh_response(wn: float, zeta: float, delay_s: float, tick_s: float, half_s: float,
                  noise: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """Doublets held between ticks, through wn^2/(s^2 + 2 zeta wn s + wn^2) after a delay,
    simulated by scipy's lsim on a 0.1 ms grid and sampled at the ticks with noise."""
    fine = 1e-4
    every = 2.0 * half_s + 4.0
    tf = np.arange(0.0, 1.0 + 3.0 * every, fine)
    ts = np.arange(0.0, 1.0 + 3.0 * every, tick_s)
    us = np.zeros_like(ts)
    spans = []
    for k, a in enumerate((0.087, -0.06, 0.087)):
        t0 = 1.0 + every * k
        us[(ts >= t0) & (ts < t0 + half_s)] = a
        us[(ts >= t0 + half_s) & (ts < t0 + 2.0 * half_s)] = -a
        spans.append((t0, t0 + every - 0.5))
    held = us[np.clip(np.searchsorted(ts, tf, side="right") - 1, 0, None)]
    shift = round(delay_s / fine)
    delayed = np.concatenate([np.zeros(shift), held[:-shift]])
    _, y, _ = signal.lsim(([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn]), delayed, tf)
    rng = np.random.default_rng(seed)
    ys = np.interp(ts, tf, y) + rng.normal(0.0, noise, ts.size)
    return ts, us, ys, spans


@pytest.mark.parametrize(("wn", "zeta", "delay_s", "tick_s", "half_s"), [
    (11.4, 0.60, 0.049, 0.008, 0.5), (3.0, 0.38, 0.148, 0.008, 1.0),
    (25.0, 0.9, 0.012, 0.005, 0.5)])
def test_fit_recovers_a_known_second_order_with_delay(wn, zeta, delay_s, tick_s, half_s):
    t, u, y, spans = _zoh_response(wn, zeta, delay_s, tick_s, half_s, noise=0.002, seed=3)
    f = fit_axis(t, u, y, spans)
    assert f.wn_rad_s == pytest.approx(wn, rel=0.03)
    assert f.zeta == pytest.approx(zeta, rel=0.05)
    assert f.delay_s == pytest.approx(delay_s, abs=0.003)
    assert f.explained > 0.95
    assert abs(f.wn_rad_s - wn) < 3 * f.wn_ci95 + 0.02 * wn  # the interval means something


def test_fit_refuses_what_it_cannot_fit():
    with pytest.raises(ValueError, match="20 finite samples"):
        fit_axis([0.0, 1.0], [0.0, 0.0], [0.0, 0.0], [(0.0, 1.0)])
    t = np.arange(0.0, 5.0, 0.01)
    with pytest.raises(ValueError, match="no doublet window"):
        fit_axis(t, np.zeros_like(t), np.zeros_like(t), [(10.0, 12.0)])
    with pytest.raises(ValueError, match="finite"):
        fit_axis(t, np.full_like(t, np.nan), np.zeros_like(t), [(1.0, 2.0)])


def test_doublets_rotate_the_command_about_each_body_axis_in_turn():
    p = DoubletParams(amplitude_deg=4.0, repeats=1, settle_s=1.0, gap_s=1.0)
    plan = IdentificationPlan(Hover((0.0, 0.0, -1.5)), p)
    level = Command(thrust_n=9.8, q_m_wxyz=qm.IDENTITY, valid=True)
    seen = {}
    for d in plan.schedule:
        for t_m, sign in ((d.start_s + 0.1, 1.0), (d.start_s + d.half_s + 0.1, -1.0)):
            q = probed(level, plan.attitude_probe(plan.mission_start_s + t_m)).q_m_wxyz
            axis, angle = qm.to_axis_angle(q)
            seen[(d.axis, sign)] = round(math.degrees(angle), 6)
            assert abs(axis[d.axis]) == pytest.approx(1.0) and axis[d.axis] * sign > 0
    assert seen == {(0, 1.0): 4.0, (0, -1.0): 4.0, (1, 1.0): 4.0, (1, -1.0): 4.0,
                    (2, 1.0): 10.0, (2, -1.0): 10.0}
    gap = plan.mission_start_s + plan.schedule[0].end_s + 0.5
    assert plan.attitude_probe(gap) == qm.IDENTITY
    assert probed(Command(valid=False), plan.attitude_probe(plan.mission_start_s + 1.1)) \
        == Command(valid=False)  # an invalid command stays invalid, untouched


def test_a_tilt_beyond_the_bound_ends_the_doublets():
    p = DoubletParams()
    plan = IdentificationPlan(Hover((0.0, 0.0, -1.5)), p)
    t = plan.mission_start_s + p.settle_s + 0.1
    plan.reference(t, Measurement(q_wxyz=qm.from_euler_zyx(math.radians(4.0), 0.0, 0.0)))
    assert plan.abort_reason is None and plan.attitude_probe(t) != qm.IDENTITY
    plan.reference(t, Measurement(q_wxyz=qm.from_euler_zyx(math.radians(25.0), 0.0, 0.0)))
    assert "tilt 25.0 deg" in (plan.abort_reason or "")
    assert plan.attitude_probe(t) == qm.IDENTITY


@pytest.mark.parametrize(("key", "kw"), [
    ("identify.amplitude_deg", {"amplitude_deg": 20.0}),
    ("identify.axes", {"axes": ("roll", "roll")}),
    ("identify.max_tilt_deg", {"amplitude_deg": 10.0, "max_tilt_deg": 15.0}),
    ("identify.repeats", {"repeats": 0})])
def test_bad_doublet_parameters_are_refused(key, kw):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        DoubletParams(**kw)


def _loop_truth() -> dict[str, tuple[float, float, float]]:
    """The simulated PX4 attitude loop flown in-process (no link, no estimator, exact
    attitude) with the identification's doublets, fitted: the model to recover."""
    scenario = Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -2.0), motors_at_hover=True),
                        wind=WindParams(drag_linear_n_s_m=1.0, drag_quadratic_n_s2_m2=0.0),
                        angular_drag_n_m_s=0.025)
    hover = PX4_SIH.hover_thrust_n / PX4_SIH.thrust_max_n
    out = {}
    for axis_i, name in enumerate(AXES):
        p = DoubletParams(axes=(name,), settle_s=1.0)
        plant = Plant(PX4_SIH, scenario)
        pilot = Autopilot(PX4_SIH, {}, stack=flight_stack("px4"))
        pilot.start_in_air()
        t_s, u, y, k = [], [], [], 0
        sched = doublets(p)
        end = sched[-1].end_s + p.gap_s
        while k * DT < end:
            t = k * DT
            e = [0.0, 0.0, 0.0]
            for d in sched:
                e[d.axis] += d.offset_rad(t)
            q = qm.from_axis_angle(tuple(1.0 if i == axis_i else 0.0 for i in range(3)),
                                   e[axis_i])
            assert pilot.on_attitude_target(t, 7, q, (0.0, 0.0, 0.0), hover).accepted
            if k == 20:
                assert pilot.set_mode(t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
            cmd = pilot.update(t, DT, plant.sensors(), plant.landed)
            plant.step(DT, cmd.thrust_n, cmd.torque_frd_nm)
            k += 1
            t_s.append(k * DT)
            u.append(e[axis_i])
            y.append(qm.to_euler_zyx(plant.truth.q_wxyz)[axis_i])
        f = fit_axis(t_s, u, y, [(d.start_s, d.end_s + p.gap_s) for d in sched])
        out[name] = (f.wn_rad_s, f.zeta, f.delay_s)
    return out


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_identify_recovers_the_simulated_stack_and_writes_it(tmp_path, capsys):
    config = tmp_path / "px4.toml"
    shutil.copy(bundled_config("px4_sih_quadx"), config)
    config.write_text(config.read_text().replace("attitude_wn_rad_s = [11.4, 11.4, 3.0]",
                                                 "attitude_wn_rad_s = [5.0, 5.0, 1.0]"))
    port = _free_port()
    sim = SimVehicle(f"udpout:127.0.0.1:{port}", scenario=scenario_path("px4_sih_lissajous"),
                     vehicle=PX4_SIH, lockstep=True, stack="px4", lockstep_timeout_s=0.5)
    sim.start()
    try:
        code = main(["identify", "--connect", f"udpin:127.0.0.1:{port}", "--config",
                     str(config), "--preset", "tuned_attitude", "--log", str(tmp_path / "id.mcap"),
                     "--vehicle-clock", "--write", "--json", "--quiet"])
    finally:
        sim.stop()
    doc = json.loads(capsys.readouterr().out)
    assert code == 0, {k: doc[k] for k in ("reason", "errors", "fits")}
    assert doc["complete"] and doc["written"] and doc["version"]
    truth = _loop_truth()
    period = 1.0 / doc["telemetry_rate_hz"]
    assert doc["telemetry_rate_hz"] == pytest.approx(125.0, rel=0.05)  # the PX4 stack's
    for name in AXES:
        fit = doc["fits"][name]
        wn, _, delay = truth[name]
        assert fit["wn_rad_s"] == pytest.approx(wn, rel=0.15), (name, fit, truth[name])
        # The link (sample age, the command's way back, the tick it waits for) is inside
        # the identified delay: within one telemetry period of the loop's own.
        assert delay <= fit["delay_s"] + 0.002 <= delay + period + 0.002, (name, fit, truth)
    # The written [flight_stack] is the fit, and the config still loads.
    written = tomllib.loads(config.read_text())["flight_stack"]
    assert written["attitude_wn_rad_s"] == [round(doc["fits"][a]["wn_rad_s"], 4) for a in AXES]
    assert written["telemetry_rate_hz"] == round(doc["telemetry_rate_hz"], 1)
    assert "Lissajous" in config.read_text()  # comments and the rest kept
    params = load_params(config, "tuned_attitude")
    assert params.flight_stack is not None
    # The hover thrust the companion needed gives back the vehicle's full thrust.
    assert doc["thrust_max_n_estimate"] == pytest.approx(PX4_SIH.thrust_max_n, rel=0.03)


def test_identify_refuses_the_actuator_output_and_a_bundled_config_to_write(capsys):
    with pytest.raises(ConfigError, match="attitude"):
        from ude_offboard.config import resolve_params
        from ude_offboard.flight.spec import FlightSpec, build_mission
        spec = FlightSpec(connect="", mission="identify", output="actuator")
        build_mission(spec, resolve_params(None, "default", None))
    code = main(["identify", "--connect", "udpin:127.0.0.1:9", "--config", "px4_sih_quadx",
                 "--write"])
    assert code == 2 and "bundled config is not written" in capsys.readouterr().err
