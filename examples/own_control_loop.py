"""Your own control loop: the UDE cascade flying the simulated Mambo's physics directly.

No MAVLink, sockets or threads: `sim_vehicle.Plant` is the vehicle (rigid body, rotors with
their 10 ms lag, the paper's Case II fan wind with gusts), `Cascade` the controller of the
paper (UDE position law, thrust vectoring, reference model, UDE attitude law) and
`FlightPlan(Lissajous())` the mission: take-off, settle, a ramp, then the paper's Lissajous.
Prints the position RMSE over the Lissajous at full rate.

    python examples/own_control_loop.py [--duration 40]
"""

import argparse
import math

from sim_vehicle import Plant, load_scenario
from ude_offboard.config import scenario_path
from ude_offboard.control import Cascade, FlightPlan, Lissajous, bundled_params

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--duration", type=float, default=40.0, help="seconds of Lissajous (default 40)")
duration_s = ap.parse_args().duration

params = bundled_params()  # configs/mambo.toml, preset "default"
plant = Plant(params.vehicle, load_scenario(scenario_path("case2_wind")), seed=0)
cascade = Cascade(params)
plan = FlightPlan(Lissajous())
dt = 0.005  # 200 Hz, as on the Mambo
squares, n = [0.0, 0.0, 0.0], 0
for k in range(round((plan.mission_start_s + plan.ramp_s + duration_s) / dt)):
    meas = plant.measurement  # what the sensors read, as the control core's Measurement
    ref = plan.reference(k * dt, meas)
    cmd = cascade.update(dt, meas, ref)
    plant.step(dt, cmd.thrust_n, cmd.torque_frd_nm)
    if plan.stage_name == "lissajous":  # after take-off, settle and ramp
        n += 1
        for i in range(3):
            squares[i] += (meas.pos_ned_m[i] - ref.pos_ned_m[i]) ** 2

rmse_mm = [1e3 * math.sqrt(s / max(n, 1)) for s in squares]
print(f"position RMSE x {rmse_mm[0]:.1f} mm, y {rmse_mm[1]:.1f} mm, z {rmse_mm[2]:.1f} mm "
      f"over {n * dt:.1f} s of the Lissajous; wind force estimated "
      f"{cascade.state.d_xi_hat_ned_n[0]:.3f} N north")
