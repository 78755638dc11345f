"""What every autopilot personality of the simulated vehicle shares: the MAVLink result and
state numbers, the events it reports, what one control period outputs, and the checks of an
attitude setpoint's fields that PX4 and ArduCopter make alike.

The PX4-like state machine (autopilot.py) and the ArduCopter one (ardupilot.py) both speak
through these, so the endpoint, telemetry and GCS protocol modules handle either the same
way (docs/px4-compat.md §14).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import mul

from ude_offboard.control.vec import Vec3

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_INFO = 2, 4, 6
FORCE_DISARM_MAGIC = 21196.0
# MAV_MODE_FLAG bits of HEARTBEAT.base_mode that an autopilot sets beside CUSTOM_MODE_ENABLED
# and SAFETY_ARMED (its `mode_flags`).
FLAG_GUIDED, FLAG_STABILIZE, FLAG_AUTO = 8, 16, 4

# SET_ATTITUDE_TARGET type_mask bits.
TM_ROLL_RATE, TM_PITCH_RATE, TM_YAW_RATE = 1, 2, 4
TM_THRUST_BODY, TM_THROTTLE, TM_ATTITUDE = 32, 64, 128
TM_RATES = TM_ROLL_RATE | TM_PITCH_RATE | TM_YAW_RATE

# |norm(q) - 1| beyond this rejects the setpoint (PX4's check, and ArduPilot's
# Quaternion::is_unit_length, "+/- 1E-3").
QUAT_NORM_TOL = 1e-3
# A body rate beyond this (rad/s, any axis) rejects the setpoint: no quadrotor turns at
# 16 rev/s, and PX4's own rate limits (MC_*RATE_MAX) stop at 1800 deg/s = 31 rad/s.
RATE_ABS_MAX = 100.0


def finite(values) -> bool:
    return all(map(math.isfinite, values))


def quaternion_fault(q) -> str:
    """Why `q` (w, x, y, z) is no attitude setpoint, or "" if it is one."""
    if not finite(q):
        return "non-finite quaternion"
    n = math.sqrt(sum(map(mul, q, q)))
    if abs(n - 1.0) > QUAT_NORM_TOL:
        return f"quaternion norm {n:.4g}"
    return ""


def rates_fault(rates) -> str:
    """Why body `rates` (rad/s, the used axes) are no setpoint, or "" if they are one."""
    if not finite(rates):
        return "non-finite body rate"
    if max(map(abs, rates), default=0.0) > RATE_ABS_MAX:
        return "body rate out of range"
    return ""


@dataclass(frozen=True)
class SetpointResult:
    accepted: bool
    reason: str = ""


SETPOINT_ACCEPTED = SetpointResult(True)


@dataclass
class Events:
    """STATUSTEXT-worthy events produced since the last drain: (severity, text)."""

    items: list[tuple[int, str]] = field(default_factory=list)

    def add(self, severity: int, text: str) -> None:
        self.items.append((severity, text))

    def drain(self) -> list[tuple[int, str]]:
        out, self.items = self.items, []
        return out


@dataclass(frozen=True)
class Output:
    thrust_n: float
    torque_frd_nm: Vec3
    direct: bool  # True: thrust/torque came straight from an actuator setpoint
