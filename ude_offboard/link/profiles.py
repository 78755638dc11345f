"""Vehicle profiles: what differs between flight stacks for an offboard companion.

| | `px4` | `ardupilot` (Copter) |
|---|---|---|
| HEARTBEAT autopilot | MAV_AUTOPILOT_PX4 (12) | MAV_AUTOPILOT_ARDUPILOTMEGA (3) |
| custom_mode | main << 16 \\| sub << 24 | the mode number |
| offboard mode | OFFBOARD, main 6 | GUIDED_NOGPS, 20 |
| mode request | DO_SET_MODE(1, 6, 0) | DO_SET_MODE(1, 20) |
| arming order (default) | mode, then arm (1) | mode, then arm |
| SET_ATTITUDE_TARGET thrust | normalized 0..1 | 0..1 with GUID_OPTIONS bit 3 (2) |
| SET_ACTUATOR_CONTROL_TARGET | PX4 <= 1.13, sim_vehicle (3) | not supported |
| setpoint loss | COM_OF_LOSS_T (1 s), failsafe | GUID_TIMEOUT (3 s): level, hold climb 0 |
| clean stop | MAV_CMD_NAV_LAND -> AUTO.LAND | MAV_CMD_NAV_LAND -> LAND (9) |
| fail-stop | stop streaming (its failsafe lands) | stop streaming and LAND (4) |
| after the arm | motors spin at once | idle for ARMING_DELAY_SEC (2 s) (5) |

(1) PX4 accepts OFFBOARD while disarmed and arms in it once setpoints stream.
(2) Without the bit ArduPilot reads `thrust` as a climb rate (0.5 = hold).
(3) PX4 >= 1.14 ignores the message entirely.
(4) GUID_TIMEOUT only levels the vehicle and holds its altitude, armed, drifting.
(5) The session stays in ARMING, streaming the idle setpoint, until it has passed.

Wire normalization (codec.py applies it): thrust_wire = thrust_n / vehicle.thrust_max_n in 0..1,
torque_wire = torque / vehicle.torque_max_nm per axis in -1..1 (docs/design.md §1).

ArduPilot needs two parameters on the vehicle that the companion checks (and sets only with
`--set-params`; link/param_check.py): GUID_OPTIONS
with bit 3 ("SetAttitudeTarget_ThrustAsThrust", add 8) so that `thrust` is thrust, and
ATC_ANGLE_BOOST = 0, because in thrust mode Copter otherwise divides the throttle by the cosine
of the tilt while the paper's F (eq. 13) already is the collective thrust along -b3. Its
throttle 0..1 spans MOT_SPIN_MIN..MOT_SPIN_MAX through the MOT_THST_EXPO linearization, so
`thrust_max_n` must be the thrust at MOT_SPIN_MAX. Copter reads the quaternion like PX4 (w, x,
y, z; body FRD -> NED) and uses the body rates as feed-forward to its attitude controller.
Copter only leaves "landed" once the thrust is positive, so a zero-thrust idle setpoint keeps
it on the ground after arming.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from ude_offboard.errors import ConfigError
from ude_offboard.link.connection import mavlink
from ude_offboard.link.param_check import ANGLE_BOOST_OFF, GUID_OPTIONS_THRUST, ParamRule

ARM_ORDERS = ("mode_then_arm", "arm_then_mode")


class Output(StrEnum):
    """What the companion sends (docs/design.md §4)."""

    ATTITUDE = "attitude"  # SET_ATTITUDE_TARGET: the outer loop here, the stack's attitude loop
    ACTUATOR = "actuator"  # SET_ACTUATOR_CONTROL_TARGET: the whole cascade here


OUTPUTS = tuple(o.value for o in Output)

PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                      8: "FOLLOW_TARGET", 9: "PRECLAND"}
ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED",
                    5: "LOITER", 6: "RTL", 7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT",
                    14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
                    19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD",
                    23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE",
                    27: "AUTO_RTL", 28: "TURTLE"}

NAN = math.nan


@dataclass(frozen=True, slots=True)
class CommandSpec:
    """A COMMAND_LONG to send: the command id and its 7 parameters."""

    name: str
    command: int
    params: tuple[float, float, float, float, float, float, float]


def _cmd(name: str, command: int, *params: float) -> CommandSpec:
    p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
    return CommandSpec(name, command, p)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class VehicleProfile:
    """Per-flight-stack constants and the mode/arming commands (table in the module doc)."""

    name: str
    autopilot: int                     # MAV_AUTOPILOT_* its HEARTBEAT carries
    offboard_custom_mode: int          # HEARTBEAT.custom_mode while in our mode
    offboard_mode_name: str
    default_arm_order: str
    supports_actuator_output: bool
    telemetry: tuple[str, ...] = ("HIGHRES_IMU", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION")
    vehicle_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    # SET_ATTITUDE_TARGET.type_mask: 0 = use attitude, all three body rates and the thrust;
    # 0x07 = the attitude and thrust only (body rates ignored). Per stack, as each really
    # treats the rates (below).
    attitude_type_mask: int = 0
    thrust_range: tuple[float, float] = (0.0, 1.0)
    # After the arm is confirmed the motors stay at idle this long whatever the setpoint
    # says; the mission (and every integrator) starts only after it (docs/design.md §9).
    arming_delay_s: float = 0.0
    # Whether a fail-stop also commands LAND: where the stack's own reaction to a stopped
    # stream is to hover armed (ArduPilot's GUID_TIMEOUT), stopping is no failsafe.
    failstop_lands: bool = False
    # Parameters that change what an attitude setpoint means (param_check.py).
    attitude_param_rules: tuple[ParamRule, ...] = ()

    def mode_name(self, custom_mode: int) -> str:
        if self.name == "px4":
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            name = PX4_MAIN_MODES.get(main, f"MAIN{main}")
            if main == 4:
                name += "." + PX4_AUTO_SUB_MODES.get(sub, f"SUB{sub}")
            return name
        return ARDUCOPTER_MODES.get(custom_mode, f"MODE{custom_mode}")

    def in_offboard(self, custom_mode: int, base_mode: int) -> bool:
        """Whether a vehicle HEARTBEAT shows our offboard mode."""
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return False
        if self.name == "px4":  # PX4 leaves the sub mode 0 outside AUTO
            return (custom_mode >> 16) & 0xFF == self.offboard_custom_mode >> 16
        return custom_mode == self.offboard_custom_mode

    @staticmethod
    def armed(base_mode: int) -> bool:
        return bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def set_offboard_command(self) -> CommandSpec:
        flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.name == "px4":
            main = self.offboard_custom_mode >> 16 & 0xFF
            sub = self.offboard_custom_mode >> 24 & 0xFF
            return _cmd("set_mode " + self.offboard_mode_name, mavlink.MAV_CMD_DO_SET_MODE,
                        flag, main, sub)
        return _cmd("set_mode " + self.offboard_mode_name, mavlink.MAV_CMD_DO_SET_MODE,
                    flag, self.offboard_custom_mode)

    @staticmethod
    def arm_command(arm: bool = True) -> CommandSpec:
        return _cmd("arm" if arm else "disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                    1.0 if arm else 0.0)

    @staticmethod
    def land_command() -> CommandSpec:
        # NaN yaw/lat/lon/alt: land here, keep the heading.
        return _cmd("land", mavlink.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, NAN, NAN, NAN, NAN)

    @staticmethod
    def message_request_command(message: str) -> CommandSpec:
        msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{message}")
        return _cmd(f"request {message}", mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)

    @staticmethod
    def message_interval_command(message: str, rate_hz: float) -> CommandSpec:
        msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{message}")
        return _cmd(f"interval {message}", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    msg_id, round(1e6 / rate_hz))


# PX4 v1.16 publishes SET_ATTITUDE_TARGET's body rates, when their bits are clear, as a rate
# setpoint of their own that competes with its attitude controller (measured: 13 % of the
# logged rate setpoints were the companion's raw rates; none with 0x07), not as feed-forward.
# omega_m is therefore not sent to PX4: the attitude is the setpoint, PX4's loop the tracker.
ATTITUDE_AND_THRUST_ONLY = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                            | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                            | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)

PX4 = VehicleProfile(
    name="px4",
    autopilot=mavlink.MAV_AUTOPILOT_PX4,
    offboard_custom_mode=6 << 16,
    offboard_mode_name="OFFBOARD",
    default_arm_order="mode_then_arm",
    supports_actuator_output=True,
    attitude_type_mask=ATTITUDE_AND_THRUST_ONLY,
)

# ArduCopter 4.6 uses the body rates as feed-forward of its attitude controller: send them.
# ARMING_DELAY_SEC is a compile-time constant of ArduCopter (config.h, 2.0 s), not a
# parameter: it cannot be read, so the profile carries it (`fly --arming-delay-s` overrides).
# Measured on Copter 4.6.3 SITL: with no wait the integrators wound up to the thrust limit in
# 0.6 s of idle motors and the take-off overshot by 194 mm. After a fail-stop ArduPilot hovers
# armed in GUIDED_NOGPS and drifts (0.9 m in 20 s), so its fail-stop lands.
ARDUCOPTER_ARMING_DELAY_S = 2.0
ARDUPILOT = VehicleProfile(
    name="ardupilot",
    autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    offboard_custom_mode=20,
    offboard_mode_name="GUIDED_NOGPS",
    default_arm_order="mode_then_arm",
    supports_actuator_output=False,
    arming_delay_s=ARDUCOPTER_ARMING_DELAY_S,
    failstop_lands=True,
    attitude_param_rules=(GUID_OPTIONS_THRUST, ANGLE_BOOST_OFF),
)

PROFILES = {p.name: p for p in (PX4, ARDUPILOT)}


def get_profile(name: str) -> VehicleProfile:
    """The profile called `name` ("px4" or "ardupilot")."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ConfigError("profile", f"one of {sorted(PROFILES)}", name) from None
