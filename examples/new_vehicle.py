"""A vehicle of your own: copy the template config, describe the airframe, let `tune` design
the gains, check them with `analyze`, and fly them against the simulated vehicle.

The steps are those of the shell session in the README ("Your own vehicle"):

    cp configs/template.toml myquad.toml            # then edit [vehicle]
    ude-offboard tune myquad.toml --output actuator --write tuned_actuator
    ude-offboard analyze myquad.toml --preset tuned_actuator --output actuator
    ude-offboard demo --config myquad.toml --preset tuned_actuator --scenario hover

here run through the same command line entry point (`ude_offboard.cli.main`), with the
edit done by tomlkit so the template's comments stay. The vehicle is a 500 g quadrotor on
12 cm arms. For a vehicle flown through its flight stack's attitude loop (PX4 >= 1.14), fill in
`[flight_stack]` and use `--output attitude` for tune and analyze.

    python examples/new_vehicle.py [--duration 12] [--out DIR]
"""

import argparse
import shutil
from pathlib import Path

import tomlkit

from ude_offboard.cli import main
from ude_offboard.control import bundled_config, load_params

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--duration", type=float, default=12.0,
                help="seconds of the Lissajous flight (default 12)")
ap.add_argument("--out", default=".", help="where myquad.toml and the log go (default .)")
args = ap.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

# 1. The template, with this airframe in [vehicle] (every key is explained in the file).
config = out / "myquad.toml"
shutil.copyfile(bundled_config("template"), config)
doc = tomlkit.parse(config.read_text(encoding="utf-8"))
doc["vehicle"].update({
    "name": "my-quad-500g", "mass_kg": 0.5, "inertia_kg_m2": [0.005, 0.005, 0.009],
    "arm_length_m": 0.12, "rotor_thrust_max_n": 3.0, "rotor_torque_per_thrust_m": 0.016,
    "motor_time_constant_s": 0.03, "thrust_max_n": 12.0, "torque_max_nm": [0.6, 0.6, 0.1],
})
# The preset's thrust limits must fit the new vehicle (load_params says so if they do not).
doc["presets"]["default"]["position"].update({"thrust_min_n": 0.25, "thrust_max_n": 12.0})
config.write_text(tomlkit.dumps(doc), encoding="utf-8")
print(f"{config}: {load_params(config).vehicle.name}, hover thrust "
      f"{load_params(config).vehicle.hover_thrust_n:.2f} N")

# 2. Gains for the whole cascade on the companion (--output actuator), written as a preset
#    only when they meet the margins; 3. analyze checks them on its own (exit 1 if short).
steps = [
    ["tune", str(config), "--output", "actuator", "--write", "tuned_actuator"],
    ["analyze", str(config), "--preset", "tuned_actuator", "--output", "actuator"],
    # 4. The simulated vehicle is built from the same [vehicle] table: fly the paper's
    #    Lissajous with the new gains (exit 4 if the flight's verdict is "failed").
    ["demo", "--config", str(config), "--preset", "tuned_actuator", "--scenario", "hover",
     "--mission", "lissajous", "--duration", f"{args.duration:g}",
     "--log", str(out / "myquad.mcap")],
]
for argv in steps:
    print("$ ude-offboard " + " ".join(argv), flush=True)
    code = main(argv)
    if code != 0:
        raise SystemExit(f"new_vehicle: `ude-offboard {argv[0]}` exited {code}")
print("tuned, analyzed and flown: preset tuned_actuator in " + str(config))
