"""Which flight stack the simulated vehicle plays: the Mambo (PX4 v1.13 rules), PX4 v1.14+,
or ArduCopter 4.6 (`ardupilot`: its own state machine, ardupilot.py; docs/px4-compat.md §14).

What differs between the two (docs/px4-compat.md §2, §4, §5); each is only a default, also
a parameter or an option:
- AUTOPILOT_VERSION flight_sw_version: 1.13.3 for `mambo`; the chosen version for `px4`
  (default 1.16.0).
- SET_ACTUATOR_CONTROL_TARGET (139): accepted below 1.14 (the `actuator` path); ignored
  entirely from 1.14 on, no reply and no offboard signal, as PX4 dropped the message.
- SET_ATTITUDE_TARGET's body rates beside an attitude (`SIM_OF_RATES`): feed-forward of the
  attitude loop for `mambo`; for `px4` a separate rate setpoint competing with the attitude
  loop, as measured on v1.16 (`RateSetpointRace`, `offboard_rates`).
- Telemetry: `mambo` streams the per-tick trio every tick (profile `sim`), one per control
  tick at most (`SIM_TLM_MAX_HZ` 0); `px4` starts at v1.16's unasked offboard-link rates
  (profile `px4`) and delivers at most 125 Hz (200 Hz asked on PX4 SITL's onboard link).
- Identity and parameters: PX4 says MAV_AUTOPILOT_PX4 and encodes integer parameters
  bytewise; `ardupilot` says MAV_AUTOPILOT_ARDUPILOTMEGA, reports ArduCopter's capability
  bits and encodes every parameter as a plain float (PARAM_ENCODE_C_CAST).
"""

from __future__ import annotations

from dataclasses import dataclass

from ude_offboard.control import quaternion as qm
from ude_offboard.control.quaternion import Quat
from ude_offboard.control.vec import ZERO3, Vec3

FIRMWARE_OFFICIAL = 255  # FIRMWARE_VERSION_TYPE_OFFICIAL, the low byte of flight_sw_version
ACTUATOR_TARGET_DROPPED_IN = (1, 14, 0)  # PX4 removed SET_ACTUATOR_CONTROL_TARGET here
MAMBO_VERSION = (1, 13, 3)
PX4_DEFAULT_VERSION = (1, 16, 0)
# SIM_OF_RATES: what the body rates of an attitude setpoint do (docs/px4-compat.md §5).
RATES_FEED_FORWARD, RATES_SEPARATE = 0, 1
PX4_TLM_MAX_HZ = 125.0  # measured: 200 Hz asked on v1.16 SITL's onboard link, ~125 Hz came
ARDUPILOT_VERSION = (4, 6, 3)  # the ArduCopter release measured (docs/px4-compat.md §14)
STACK_NAMES = ("mambo", "px4", "ardupilot")
# MAV_AUTOPILOT
MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4 = 3, 12
# MAV_PROTOCOL_CAPABILITY bits.
(CAP_MISSION_FLOAT, CAP_COMMAND_INT, CAP_PARAM_BYTEWISE, CAP_MISSION_INT, CAP_FTP,
 CAP_SET_ATTITUDE_TARGET, CAP_SET_POSITION_LOCAL_NED, CAP_SET_POSITION_GLOBAL_INT, CAP_TERRAIN,
 CAP_FLIGHT_TERMINATION, CAP_MAVLINK2, CAP_PARAM_C_CAST) = (
    1, 8, 16, 4, 32, 64, 128, 256, 1024, 4096, 8192, 131072)
PX4_CAPABILITIES = (CAP_MAVLINK2 | CAP_SET_ATTITUDE_TARGET | CAP_COMMAND_INT | CAP_PARAM_BYTEWISE
                    | CAP_MISSION_INT)
# ArduCopter's GCS_MAVLINK_Copter::capabilities() (read from its source) with the common
# part of GCS_MAVLINK (MAVLink 2, C-cast parameters, FTP) and SITL's terrain.
ARDUPILOT_CAPABILITIES = (
    CAP_MISSION_FLOAT | CAP_MISSION_INT | CAP_COMMAND_INT | CAP_SET_POSITION_LOCAL_NED
    | CAP_SET_POSITION_GLOBAL_INT | CAP_FLIGHT_TERMINATION | CAP_SET_ATTITUDE_TARGET
    | CAP_TERRAIN | CAP_MAVLINK2 | CAP_PARAM_C_CAST | CAP_FTP)


@dataclass(frozen=True)
class FlightStack:
    name: str  # "mambo" or "px4"
    version: tuple[int, int, int]
    telemetry: str  # the default telemetry profile (telemetry.TELEMETRY_PROFILES)
    tlm_max_hz: float  # the default SIM_TLM_MAX_HZ (0: one per control tick)
    rates: int  # the default SIM_OF_RATES
    mav_autopilot: int = MAV_AUTOPILOT_PX4  # HEARTBEAT.autopilot
    capabilities: int = PX4_CAPABILITIES  # AUTOPILOT_VERSION.capabilities

    @property
    def ardupilot(self) -> bool:
        return self.mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA

    @property
    def param_bytewise(self) -> bool:
        """Integer parameters carried bytewise in PARAM_VALUE's float (PX4), or as their
        value cast to float (ArduPilot)."""
        return bool(self.capabilities & CAP_PARAM_BYTEWISE)

    @property
    def accepts_actuator_target(self) -> bool:
        return not self.ardupilot and self.version < ACTUATOR_TARGET_DROPPED_IN

    @property
    def flight_sw_version(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch, type, one byte each."""
        major, minor, patch = self.version
        return (major << 24) | (minor << 16) | (patch << 8) | FIRMWARE_OFFICIAL

    @property
    def label(self) -> str:
        product = "ArduCopter" if self.ardupilot else "PX4"
        return f"{self.name} ({product} v{'.'.join(map(str, self.version))})"


def parse_version(text: str) -> tuple[int, int, int]:
    """`1.16`, `1.16.0` or `v1.14.3` -> (major, minor, patch); ValueError otherwise."""
    parts = text.strip().removeprefix("v").split(".")
    if not 2 <= len(parts) <= 3 or not all(p.isdigit() and len(p) <= 3 for p in parts):
        raise ValueError(f"px4 version: expected MAJOR.MINOR[.PATCH], found {text!r}")
    nums = [int(p) for p in parts] + [0] * (3 - len(parts))
    if not all(0 <= n <= 255 for n in nums) or nums[0] != 1:
        raise ValueError(f"px4 version: expected 1.x.y with each part 0..255, found {text!r}")
    return nums[0], nums[1], nums[2]


def flight_stack(name: str = "mambo", version: str | None = None) -> FlightStack:
    """The stack `name` ("mambo", "px4" or "ardupilot"); `version` (px4 only) as
    parse_version reads it."""
    if name == "mambo":
        if version is not None:
            raise ValueError(f"px4 version: the mambo stack is PX4 v1.13, found {version!r}")
        return FlightStack("mambo", MAMBO_VERSION, "sim", 0.0, RATES_FEED_FORWARD)
    if name == "px4":
        v = PX4_DEFAULT_VERSION if version is None else parse_version(version)
        return FlightStack("px4", v, "px4", PX4_TLM_MAX_HZ, RATES_SEPARATE)
    if name == "ardupilot":
        if version is not None:
            raise ValueError(f"px4 version: the ardupilot stack is ArduCopter "
                             f"{'.'.join(map(str, ARDUPILOT_VERSION))}, found {version!r}")
        # 200 Hz of the per-tick trio delivered when asked (measured on 4.6.3 SITL): no cap.
        return FlightStack("ardupilot", ARDUPILOT_VERSION, "ardupilot", 0.0,
                           RATES_FEED_FORWARD, MAV_AUTOPILOT_ARDUPILOTMEGA,
                           ARDUPILOT_CAPABILITIES)
    raise ValueError(f"stack: expected one of {list(STACK_NAMES)}, found {name!r}")


MAMBO = flight_stack("mambo")


class RateSetpointRace:
    """PX4 v1.16 publishes the body rates of a SET_ATTITUDE_TARGET that also carries an
    attitude as a rate setpoint of its own, beside the attitude loop's: whichever was
    published last is what the rate controller flies. Measured, 13 % of the
    vehicle_rates_setpoint samples were the companion's raw rates. Deterministically here:
    `share` of such setpoints win the next rate-loop cycle (docs/px4-compat.md §5)."""

    def __init__(self) -> None:
        self._acc = 0.0
        self._pending = False
        self.wins = 0  # rate-loop cycles flown on a setpoint's raw rates

    def published(self, share: float) -> None:
        """A setpoint with attitude and rates was accepted."""
        self._acc += share
        if self._acc >= 1.0 - 1e-9:
            self._acc -= 1.0
            self._pending = True

    def take(self) -> bool:
        """This cycle flies the setpoint's raw rates (at most once per win)."""
        won, self._pending = self._pending, False
        self.wins += won
        return won


def offboard_rates(mode: int, q: Quat, att_rate_sp: Vec3, rates: Vec3, yaw_ignored: bool,
                   raw: bool) -> tuple[Vec3, Vec3]:
    """The rate setpoint of an attitude setpoint in OFFBOARD, from the attitude loop's
    `att_rate_sp` and the setpoint's `rates` (ignored axes 0), and the rates whose change the
    rate loop feeds forward. RATES_FEED_FORWARD: the rates added. RATES_SEPARATE: only the
    yaw rate fed forward, about NED down as PX4's yaw_sp_move_rate; with `raw` (the
    setpoint's rate setpoint won this cycle) its raw rates, the attitude loop's yaw if the
    setpoint's type_mask ignores its yaw rate."""
    a, r = att_rate_sp, rates
    if mode != RATES_SEPARATE:
        return (a[0] + r[0], a[1] + r[1], a[2] + r[2]), r
    if raw:
        return (r[0], r[1], a[2] if yaw_ignored else r[2]), ZERO3
    down = qm.rotate_inverse(q, (0.0, 0.0, 1.0))
    return (a[0] + down[0] * r[2], a[1] + down[1] * r[2], a[2] + down[2] * r[2]), ZERO3
