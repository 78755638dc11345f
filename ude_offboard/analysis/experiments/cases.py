"""The paper's three experiments as flights: which missions, scenarios and controllers, for
how long, and the paper's own numbers they are compared with (package docstring).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ude_offboard.control.missions import Lissajous
from ude_offboard.control.params import CONTROLLERS
from ude_offboard.control.sequence import FlightPlan

CASES = ("case1", "case2", "case3")
ROMAN = {"case1": "Case I", "case2": "Case II", "case3": "Case III"}

# The paper's Table II (hardware, Parrot Mambo): x, y, z in m; roll, pitch, yaw in deg.
PAPER_TABLE2: dict[str, dict[str, tuple[float, float, float]]] = {
    "case1": {"pos_m": (0.005, 0.013, 0.013), "att_deg": (0.257, 0.148, 0.093)},
    "case2": {"pos_m": (0.058, 0.038, 0.020), "att_deg": (0.945, 1.365, 0.588)},
}
PAPER_CASE1_WINDOW_S = (15.0, 35.0)
PAPER_TOSS_TIME_S = 2.4
# Our Case I window, relative to launch detection (the paper's 15-35 s minus its 2.4 s toss).
CASE1_WINDOW_AFTER_LAUNCH_S = (PAPER_CASE1_WINDOW_S[0] - PAPER_TOSS_TIME_S,
                               PAPER_CASE1_WINDOW_S[1] - PAPER_TOSS_TIME_S)

CASE1_DURATION_S = 36.0   # mission seconds; launch is detected <= 3.4 s in, the window fits
CASE2_DURATION_S = 60.0   # seconds of Lissajous after the flight plan's take-off and ramp
CASE3_DURATION_S = 60.0
# The flight plan around the Lissajous (control/sequence.py, its defaults): after the ramp
# the Lissajous clock lags mission time by the take-off, the settle and half the ramp.
_PLAN = FlightPlan(Lissajous())
LISSAJOUS_CLOCK_OFFSET_S = _PLAN.mission_start_s + _PLAN.ramp_s / 2.0

CASE3_SCENARIOS = ("case3_nominal", "case3_coin_step")

# --noise: white noise at the 200 Hz telemetry rate plus a one-sample (5 ms) delay of every
# sensed quantity, standing for a Mambo-class onboard estimate (MEMS IMU; optical-flow,
# ultrasonic and barometric position): see the README for where the values come from.
NOISE_SENSORS: dict[str, Any] = {
    "accel_noise_std_m_s2": 0.05,
    "gyro_noise_std_rad_s": 0.005,
    "pos_noise_std_m": 0.002,
    "vel_noise_std_m_s": 0.01,
    "delay_samples": 1,
}


@dataclass(frozen=True)
class FlightDef:
    """One flight of an experiment."""

    name: str          # file stem of its log
    case: str
    mission: str
    scenario: str
    controller: str
    duration_s: float


def flights_for(case: str) -> list[FlightDef]:
    """The flights a case consists of (Case III: 2 controllers x 2 scenarios)."""
    if case == "case1":
        return [FlightDef("case1_ude", "case1", "toss", "case1_toss", "ude", CASE1_DURATION_S)]
    if case == "case2":
        return [FlightDef("case2_ude", "case2", "lissajous", "case2_wind", "ude",
                          CASE2_DURATION_S)]
    if case == "case3":
        return [FlightDef(f"case3_{c}_{s.removeprefix('case3_')}", "case3", "lissajous", s, c,
                          CASE3_DURATION_S) for s in CASE3_SCENARIOS for c in CONTROLLERS]
    raise ValueError(f"case: expected one of {CASES}, found {case!r}")
