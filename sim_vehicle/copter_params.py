"""The ArduPilot personality's parameters: ArduCopter 4.6's names, defaults, units and ranges
for what it models (docs/px4-compat.md §14), and the simulator's own (SIM_*).

Names and defaults as read from ArduCopter's Parameters.cpp, mode_guided.cpp,
AC_AttitudeControl_Multi.cpp, AC_PosControl.cpp, AC_WPNav.cpp and AP_MotorsMulticopter.cpp,
in ArduPilot's units (cm/s, centidegrees/s^2: what a ground station shows). Integer
parameters go on the wire as their value cast to float (PARAM_ENCODE_C_CAST).
"""

from __future__ import annotations

from sim_vehicle.autopilot_params import PARAM_INT32, PARAM_REAL32, ParamSpec
from ude_offboard.control.params import VehicleParams

# GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate.
GUID_THRUST_AS_THRUST = 8
# ArduCopter's config.h ARMING_DELAY_SEC: a compile-time constant, not a parameter; the
# simulator's SIM_ARM_DELAY_S defaults to it.
ARMING_DELAY_SEC = 2.0
LAND_DETECTOR_TRIGGER_SEC = 1.0  # land_detector.cpp: landed criteria held this long


def _f(default: float, lo: float, hi: float, locked: bool = False) -> ParamSpec:
    return ParamSpec(default, PARAM_REAL32, lo, hi, armed_locked=locked)


def _i(default: int, lo: int, hi: int, allowed: tuple[int, ...] = (),
       locked: bool = False) -> ParamSpec:
    return ParamSpec(default, PARAM_INT32, lo, hi, allowed, armed_locked=locked)


def copter_specs(vehicle: VehicleParams) -> dict[str, ParamSpec]:
    """Every parameter of the ArduPilot personality."""
    hover = vehicle.hover_thrust_n / vehicle.thrust_max_n
    specs = {
        # Guided: bit 3 thrust-as-thrust (the others are accepted and not modelled).
        "GUID_OPTIONS": _i(0, 0, (1 << 24) - 1),
        "GUID_TIMEOUT": _f(3.0, 0.1, 5.0),
        "ATC_ANGLE_BOOST": _i(1, 0, 1, (0, 1)),
        "ATC_INPUT_TC": _f(0.15, 0.0, 1.0),
        "ATC_ACCEL_R_MAX": _f(110000.0, 0.0, 180000.0),
        "ATC_ACCEL_P_MAX": _f(110000.0, 0.0, 180000.0),
        "ATC_ACCEL_Y_MAX": _f(27000.0, 0.0, 72000.0),
        # Motors: the throttle 0..1 spans MOT_SPIN_MIN..MOT_SPIN_MAX of the ESC range and is
        # thrust-linear there (MOT_THST_EXPO's linearization taken as exact), so the thrust is
        # throttle x thrust_max_n, the thrust at MOT_SPIN_MAX (ardupilot.py).
        "MOT_SPIN_ARM": _f(0.10, 0.0, 0.2),
        "MOT_SPIN_MIN": _f(0.15, 0.0, 0.3),
        "MOT_SPIN_MAX": _f(0.95, 0.9, 1.0),
        "MOT_SPOOL_TIME": _f(0.5, 0.05, 2.0),
        # The learned hover throttle, started where it converges on this model: m g over the
        # thrust at MOT_SPIN_MAX.
        "MOT_THST_HOVER": _f(round(hover, 4), 0.125, 0.6875),
        # SET_ATTITUDE_TARGET's climb-rate mode spans WPNAV_SPEED_DN..WPNAV_SPEED_UP (cm/s):
        # GCS_MAVLINK_Copter::handle_message_set_attitude_target.
        "WPNAV_SPEED_UP": _f(250.0, 10.0, 1000.0),
        "WPNAV_SPEED_DN": _f(150.0, 10.0, 500.0),
        "PILOT_SPEED_UP": _f(250.0, 50.0, 500.0),
        "PILOT_SPEED_DN": _f(0.0, 0.0, 500.0),
        "LAND_SPEED": _f(50.0, 30.0, 200.0),
        "DISARM_DELAY": _i(10, 0, 127, locked=True),
        # AC_PosControl's vertical loops (climb-rate mode, LAND): position P (1/s), velocity
        # P (1/s), acceleration PID in throttle per (cm/s^2) x 1000.
        "PSC_POSZ_P": _f(1.0, 0.0, 3.0),
        "PSC_VELZ_P": _f(5.0, 0.0, 10.0),
        "PSC_ACCZ_P": _f(0.5, 0.0, 1.5),
        "PSC_ACCZ_I": _f(1.0, 0.0, 3.0),
        "PSC_ACCZ_IMAX": _f(800.0, 0.0, 1000.0),
        "ATC_ANG_RLL_P": _f(4.5, 3.0, 12.0),
        "ATC_ANG_PIT_P": _f(4.5, 3.0, 12.0),
        "ATC_ANG_YAW_P": _f(4.5, 3.0, 12.0),
        # The simulator's: the motors' wait after arming (ARMING_DELAY_SEC in Copter).
        "SIM_ARM_DELAY_S": _f(ARMING_DELAY_SEC, 0.0, 10.0, locked=True),
        # Telemetry cap, as for the other stacks (0: one per control tick).
        "SIM_TLM_MAX_HZ": _f(0.0, 0.0, 2000.0),
    }
    # Rate PIDs, AC_ATC_MULTI_RATE_* defaults (AC_AttitudeControl_Multi.h).
    rate = {"RLL": (0.135, 0.135, 0.0036, 20.0, 0.0), "PIT": (0.135, 0.135, 0.0036, 20.0, 0.0),
            "YAW": (0.18, 0.018, 0.0, 20.0, 2.5)}
    for axis, (p, i, d, fltt, flte) in rate.items():
        specs[f"ATC_RAT_{axis}_P"] = _f(p, 0.0, 2.0)
        specs[f"ATC_RAT_{axis}_I"] = _f(i, 0.0, 2.0)
        specs[f"ATC_RAT_{axis}_D"] = _f(d, 0.0, 0.05)
        specs[f"ATC_RAT_{axis}_IMAX"] = _f(0.5, 0.0, 1.0)
        specs[f"ATC_RAT_{axis}_FLTT"] = _f(fltt, 0.0, 100.0)
        specs[f"ATC_RAT_{axis}_FLTE"] = _f(flte, 0.0, 100.0)
        specs[f"ATC_RAT_{axis}_FLTD"] = _f(20.0 if axis != "YAW" else 0.0, 0.0, 100.0)
    return specs


def climb_rate_m_s(thrust: float, speed_up_cm_s: float, speed_dn_cm_s: float) -> float:
    """SET_ATTITUDE_TARGET's thrust (0..1) as a climb rate, m/s up: 0.5 holds, 1 climbs at
    WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN (linear on each half)."""
    t = min(max(thrust, 0.0), 1.0)
    if t >= 0.5:
        return (t - 0.5) * 2.0 * speed_up_cm_s * 0.01
    return -(0.5 - t) * 2.0 * abs(speed_dn_cm_s) * 0.01
