"""The autopilot's parameters: PX4's names, defaults and ranges, and their wire encoding.

PX4 names where PX4 has one; SIM_* are the simulator's own. The PARAM protocol carries every
value in a float field; PX4 encodes integer parameters bytewise (the int32 bits in that
float, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), which `param_to_wire` and
`param_from_wire` do (docs/px4-compat.md).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from sim_vehicle.flight_stack import MAMBO, FlightStack
from ude_offboard.control.params import VehicleParams

# MAV_PARAM_TYPE of the two kinds the autopilot has.
PARAM_REAL32, PARAM_INT32 = 9, 6
# COM_OBL_RC_ACT values (PX4 numbering) that the simulator implements.
OBL_LAND, OBL_HOLD, OBL_DISARM = 4, 5, 7


@dataclass(frozen=True)
class ParamSpec:
    default: float
    kind: int  # PARAM_REAL32 or PARAM_INT32
    lo: float
    hi: float
    allowed: tuple[int, ...] = ()
    # A safety parameter (the offboard-loss rules, auto-disarm, the attitude controller):
    # PARAM_SET refuses it while armed, so no peer can loosen the failsafe in flight
    # (docs/px4-compat.md §8).
    armed_locked: bool = False

    def accepts(self, value: float) -> bool:
        """A finite value in [lo, hi]; for an integer parameter, an integer (of `allowed`)."""
        if not math.isfinite(value) or not self.lo <= value <= self.hi:
            return False
        if self.kind == PARAM_INT32:
            return value == int(value) and (not self.allowed or int(value) in self.allowed)
        return True


def param_specs(vehicle: VehicleParams, stack: FlightStack = MAMBO) -> dict[str, ParamSpec]:
    """The parameter set (PX4 names where PX4 has one; SIM_* are the simulator's own); the
    SIM_* defaults that differ between the stacks come from `stack` (flight_stack.py)."""
    hover = vehicle.hover_thrust_n / vehicle.thrust_max_n
    return {
        # PX4's ranges: COM_OF_LOSS_T 0..60 s; COM_OBL_RC_ACT is PX4's enum 0..7, of which
        # the simulator implements Land, Hold and Disarm.
        "COM_OF_LOSS_T": ParamSpec(1.0, PARAM_REAL32, 0.0, 60.0, armed_locked=True),
        "COM_OBL_RC_ACT": ParamSpec(OBL_LAND, PARAM_INT32, 0, 7, (OBL_LAND, OBL_HOLD, OBL_DISARM),
                                    armed_locked=True),
        "COM_DISARM_LAND": ParamSpec(2.0, PARAM_REAL32, -1.0, 20.0, armed_locked=True),
        "COM_DISARM_PRFLT": ParamSpec(10.0, PARAM_REAL32, -1.0, 60.0, armed_locked=True),
        "MIS_TAKEOFF_ALT": ParamSpec(1.0, PARAM_REAL32, 0.1, 20.0),
        "MPC_THR_HOVER": ParamSpec(round(hover, 4), PARAM_REAL32, 0.05, 0.95),
        "MPC_TKO_SPEED": ParamSpec(1.0, PARAM_REAL32, 0.1, 5.0),
        "MPC_LAND_SPEED": ParamSpec(0.5, PARAM_REAL32, 0.1, 0.95),
        "MPC_XY_VEL_MAX": ParamSpec(2.0, PARAM_REAL32, 0.1, 10.0),
        "MPC_TILTMAX_AIR": ParamSpec(35.0, PARAM_REAL32, 5.0, 70.0),
        "MC_ROLL_P": ParamSpec(18.0, PARAM_REAL32, 0.0, 40.0),
        "MC_PITCH_P": ParamSpec(18.0, PARAM_REAL32, 0.0, 40.0),
        "MC_YAW_P": ParamSpec(8.0, PARAM_REAL32, 0.0, 20.0),
        "MC_YAW_WEIGHT": ParamSpec(0.4, PARAM_REAL32, 0.0, 1.0),
        # Rate loop as closed-loop bandwidths (1/s); torque = J * (K (w_sp - w) + I int) + w x Jw.
        "SIM_RATE_K_RP": ParamSpec(60.0, PARAM_REAL32, 0.0, 200.0),
        "SIM_RATE_K_Y": ParamSpec(20.0, PARAM_REAL32, 0.0, 200.0),
        "SIM_RATE_I": ParamSpec(300.0, PARAM_REAL32, 0.0, 2000.0),
        # OFFBOARD in the air: 0 (default) needs only the offboard signal, as v1.16's code;
        # > 0 needs a > 2 Hz stream for that long, PX4's documented rule (px4-compat.md §6).
        "SIM_OF_STREAM_T": ParamSpec(0.0, PARAM_REAL32, 0.0, 10.0, armed_locked=True),
        # 0: PX4-style attitude loop; 1: the paper's attitude UDE onboard.
        "SIM_ATT_CTRL": ParamSpec(0, PARAM_INT32, 0, 1, (0, 1), armed_locked=True),
        # SET_ATTITUDE_TARGET body rates with an attitude: 0 feed-forward of the attitude loop
        # (Mambo), 1 a separate rate setpoint competing with it (PX4 v1.16, measured), whose
        # raw rates win the next rate-loop cycle for SIM_OF_RATE_SHR of the setpoints (13 %
        # of vehicle_rates_setpoint samples were the companion's); px4-compat.md §5.
        "SIM_OF_RATES": ParamSpec(stack.rates, PARAM_INT32, 0, 1, (0, 1), armed_locked=True),
        "SIM_OF_RATE_SHR": ParamSpec(0.13, PARAM_REAL32, 0.0, 1.0, armed_locked=True),
        # The most any stream is delivered at, Hz (0: one per control tick); px4-compat.md §4.
        "SIM_TLM_MAX_HZ": ParamSpec(stack.tlm_max_hz, PARAM_REAL32, 0.0, 2000.0),
    }


# SIM_ATT_CTRL: which loops fly the attitude (and position) setpoints.
ATT_SIM, ATT_UDE, ATT_PX4 = 0, 1, 2
# The onboard loops a vehicle flies: "mambo", sim_vehicle's own, tuned for the 63 g Mambo
# (PX4 names, values chosen for it: the table above); "px4", PX4 v1.16's mc_att_control,
# mc_rate_control and mc_pos_control with PX4's defaults and ranges (px4_attitude.py,
# px4_rate.py, px4_position.py), which scale to any vehicle through its torque_max_nm and
# thrust_max_n. A vehicle flies its own loops only if listed in OWN_LOOPS; every other one
# (PX4's SIH quadrotor of configs/px4_sih_quadx.toml included) flies PX4's, whichever
# protocol stack (flight_stack.py) it plays.
LOOPS_MAMBO, LOOPS_PX4 = "mambo", "px4"
OWN_LOOPS: dict[str, str] = {"parrot-mambo": LOOPS_MAMBO}
# Parameters of the Mambo's loops that PX4's loops do not have.
MAMBO_LOOP_ONLY = ("SIM_RATE_K_RP", "SIM_RATE_K_Y", "SIM_RATE_I")


def loops_of(vehicle: VehicleParams) -> str:
    """The onboard loops `vehicle` flies (OWN_LOOPS, else PX4's)."""
    return OWN_LOOPS.get(vehicle.name, LOOPS_PX4)


def with_loops(specs: dict[str, ParamSpec], vehicle: VehicleParams,
               loops: str) -> dict[str, ParamSpec]:
    """`specs` (param_specs) for loops `loops`: unchanged for the Mambo's, with PX4's loop
    parameters in place of the Mambo's for PX4's."""
    if loops != LOOPS_PX4:
        return specs
    out = {k: v for k, v in specs.items() if k not in MAMBO_LOOP_ONLY}
    out.update(px4_loop_specs(vehicle))
    return out


def vehicle_specs(vehicle: VehicleParams, stack: FlightStack = MAMBO
                  ) -> tuple[str, dict[str, ParamSpec]]:
    """The loops `vehicle` flies and its whole parameter set for protocol stack `stack`."""
    loops = loops_of(vehicle)
    return loops, with_loops(param_specs(vehicle, stack), vehicle, loops)


def px4_loop_specs(vehicle: VehicleParams) -> dict[str, ParamSpec]:
    """PX4 v1.16's parameters of its loops: defaults and ranges of mc_att_control_params,
    mc_rate_control_params, mc_pos_control's multicopter_*_params, the sensors module's
    IMU_*GYRO_CUTOFF and navigator's MIS_TAKEOFF_ALT (PX4 gives no maximum for some: inf)."""
    hover = vehicle.hover_thrust_n / vehicle.thrust_max_n
    inf = math.inf

    def f(default: float, lo: float, hi: float) -> ParamSpec:
        return ParamSpec(default, PARAM_REAL32, lo, hi)

    specs = {
        "MIS_TAKEOFF_ALT": f(2.5, 0.1, 100.0),
        # The hover-thrust estimate, started where PX4's estimator converges (px4_position.py).
        "MPC_THR_HOVER": f(round(hover, 4), 0.1, 0.8),
        "MPC_THR_MIN": f(0.05, 0.05, 0.5),
        "MPC_THR_MAX": f(1.0, 0.0, 1.0),
        "MPC_THR_XY_MARG": f(0.3, 0.0, 0.5),
        "MPC_TKO_SPEED": f(1.5, 1.0, 5.0),
        "MPC_LAND_SPEED": f(0.7, 0.6, inf),
        "MPC_XY_VEL_MAX": f(12.0, 0.0, 20.0),
        "MPC_Z_VEL_MAX_UP": f(3.0, 0.5, 8.0),
        "MPC_Z_VEL_MAX_DN": f(1.5, 0.5, 4.0),
        "MPC_TILTMAX_AIR": f(45.0, 20.0, 89.0),
        "MPC_XY_P": f(0.95, 0.0, 2.0),
        "MPC_XY_VEL_P_ACC": f(1.8, 1.2, 5.0),
        "MPC_XY_VEL_I_ACC": f(0.4, 0.0, 60.0),
        "MPC_XY_VEL_D_ACC": f(0.2, 0.1, 2.0),
        "MPC_Z_P": f(1.0, 0.1, 1.5),
        "MPC_Z_VEL_P_ACC": f(4.0, 2.0, 15.0),
        "MPC_Z_VEL_I_ACC": f(2.0, 0.2, 3.0),
        "MPC_Z_VEL_D_ACC": f(0.0, 0.0, 2.0),
        "MPC_VELD_LP": f(5.0, 0.0, 10.0),
        "MC_ROLL_P": f(6.5, 0.0, 12.0),
        "MC_PITCH_P": f(6.5, 0.0, 12.0),
        "MC_YAW_P": f(2.8, 0.0, 5.0),
        "MC_YAW_WEIGHT": f(0.4, 0.0, 1.0),
        "MC_ROLLRATE_MAX": f(220.0, 0.0, 1800.0),
        "MC_PITCHRATE_MAX": f(220.0, 0.0, 1800.0),
        "MC_YAWRATE_MAX": f(200.0, 0.0, 1800.0),
        "MC_YAW_TQ_CUTOFF": f(2.0, 0.0, 10.0),
        "IMU_GYRO_CUTOFF": f(40.0, 0.0, 1000.0),
        "IMU_DGYRO_CUTOFF": f(30.0, 0.0, 1000.0),
        # 1: the paper's attitude UDE for attitude setpoints; 2 (default): PX4's loops.
        "SIM_ATT_CTRL": ParamSpec(ATT_PX4, PARAM_INT32, 1, 2, (ATT_UDE, ATT_PX4),
                                  armed_locked=True),
    }
    # Rate PID per axis: default P, I, D and PX4's maximum of P and D.
    rate = {"ROLLRATE": (0.15, 0.2, 0.003, 0.5, 0.01), "PITCHRATE": (0.15, 0.2, 0.003, 0.6, inf),
            "YAWRATE": (0.2, 0.1, 0.0, 0.6, inf)}
    for axis, (p, i, d, p_max, d_max) in rate.items():
        specs[f"MC_{axis}_P"] = f(p, 0.0 if axis == "YAWRATE" else 0.01, p_max)
        specs[f"MC_{axis}_I"] = f(i, 0.0, inf)
        specs[f"MC_{axis}_D"] = f(d, 0.0, d_max)
        specs[f"MC_{axis}_FF"] = f(0.0, 0.0, inf)
        specs[f"MC_{axis}_K"] = f(1.0, 0.01, 5.0)
    for name in ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"):
        specs[name] = f(0.3, 0.0, inf)
    return specs


def param_to_wire(kind: int, value: float, bytewise: bool = True) -> float:
    """PX4 encodes integer parameters bytewise: the int32 bits carried in the float field;
    ArduPilot (`bytewise` False) sends the value cast to float."""
    if kind == PARAM_INT32 and bytewise:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def param_from_wire(kind: int, value: float, bytewise: bool = True) -> float:
    if kind == PARAM_INT32 and bytewise:
        if not math.isfinite(value):
            return value
        as_int = struct.unpack("<i", struct.pack("<f", value))[0]
        # Clients that send the plain float (e.g. 5.0) instead of the bits: accept that too.
        if value == int(value) and abs(value) < 1000 and not (-1000 < as_int < 1000):
            return float(int(value))
        return float(as_int)
    return float(value)
