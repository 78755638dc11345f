"""Case II on the full simulated vehicle (sim_vehicle.plant: mixer, rotor limits, 10 ms motor
lag, 1.6 m/s wind with gusts and drag), default preset, controller at 200 Hz: the tracking
targets the MAVLink flights are held to (RMSE <= 10 / 5 / 2 mm in x / y / z)."""

import dataclasses
import math
from pathlib import Path

from harness import lissajous

from ude_offboard.control import Cascade, Measurement, load_params

ROOT = Path(__file__).resolve().parents[2]


def test_case2_wind_lissajous_on_the_plant():
    from sim_vehicle.plant import Plant
    from sim_vehicle.scenario import InitialState, load_scenario

    params = load_params(ROOT / "configs" / "mambo.toml", preset="default")
    scenario = load_scenario(ROOT / "configs" / "scenarios" / "case2_wind.toml")
    # start on the trajectory (its take-off is the missions' business)
    scenario = dataclasses.replace(scenario, initial=InitialState(
        pos_ned_m=(0.0, 0.0, -1.0), vel_ned_m_s=(0.5, 0.25, 0.0), motors_at_hover=True))
    plant = Plant(params.vehicle, scenario, seed=0)
    ctrl = Cascade(params)
    dt = 0.005
    sq = [0.0, 0.0, 0.0]
    n = 0
    for k in range(round(40.0 / dt)):
        s = plant.sensors()
        t = k * dt
        ref = lissajous(t)
        cmd = ctrl.update(dt, Measurement(s.pos_ned_m, s.vel_ned_m_s, s.q_wxyz,
                                          s.omega_frd_rad_s, s.accel_frd_m_s2), ref)
        assert cmd.valid
        if t >= 10.0:
            n += 1
            for i in range(3):
                sq[i] += (s.pos_ned_m[i] - ref.pos_ned_m[i]) ** 2
        plant.step(dt, cmd.thrust_n, cmd.torque_frd_nm)
    rmse = [math.sqrt(x / n) for x in sq]
    assert rmse[0] <= 0.010 and rmse[1] <= 0.005 and rmse[2] <= 0.002, rmse
    # the wind's mean drag is estimated: ~0.028 N along +x
    assert 0.015 < ctrl.state.d_xi_hat_ned_n[0] < 0.05
