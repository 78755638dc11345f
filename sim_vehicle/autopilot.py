"""A PX4-like autopilot for the simulated Mambo: modes, arming, offboard rules, failsafes.

Pure: no sockets, no clocks. The endpoint feeds it decoded setpoints and commands with the
vehicle time and calls `update()` once per control tick with the plant's sensor sample; it
returns the collective thrust and body torque that the plant's mixer realizes. The plant is
the paper's rigid body (eqs (1)-(4)). The loops that compute that torque (PX4-style attitude
and position control, or the paper's attitude UDE with `SIM_ATT_CTRL = 1`) are in
onboard_control.py; the parameter set is autopilot_params.py.

PX4 behaviour reproduced (see docs/px4-compat.md; v1.16 measurements where the docs disagree):
- custom_mode = main << 16 | sub << 24; boots in AUTO.LOITER (Hold), as PX4 without RC.
- Arming: refused in OFFBOARD until the offboard signal is present (one accepted setpoint
  within COM_OF_LOSS_T is enough, as measured); refused in manual modes (no RC). Disarm in
  the air is refused unless param2 = 21196 (force).
- DO_SET_MODE OFFBOARD on the ground is accepted with no stream (measured v1.16). In the air
  it needs the offboard signal (one setpoint within COM_OF_LOSS_T), as v1.16's code and
  MAVSDK's set-then-start; SIM_OF_STREAM_T > 0 asks instead for PX4's documented rule,
  accepted setpoints with no gap > 0.5 s (> 2 Hz) for that long.
- Offboard loss: no accepted setpoint for COM_OF_LOSS_T while OFFBOARD is the selected mode
  trips the failsafe COM_OBL_RC_ACT (PX4 numbering: 4 Land (default here; PX4's default
  0 = Position is not available without RC), 5 Hold, 7 Disarm). OFFBOARD resumes by itself
  when setpoints come back (measured), unless the vehicle was disarmed.
- SET_ATTITUDE_TARGET type_mask: 1/2/4 ignore body roll/pitch/yaw rate, 32 thrust_body,
  64 ignore throttle (keep the last thrust), 128 ignore attitude. Attitude has priority; its
  rates are feed-forward (Mambo) or, for the PX4 stack, a separate rate setpoint that wins
  a share of the rate-loop cycles (SIM_OF_RATES, SIM_OF_RATE_SHR); with the attitude
  ignored, rates are flown alone if the roll and pitch rate bits are clear; with neither,
  the message is no setpoint (as PX4's offboard_control_mode with no flag set). Body rates
  beyond RATE_ABS_MAX are refused.
- SET_ACTUATOR_CONTROL_TARGET group 0: accepted for the Mambo stack (PX4 <= 1.13); the PX4
  stack from 1.14 on ignores it entirely (the endpoint does not hand it over).
- Safety parameters (ParamSpec.armed_locked) cannot be changed while armed.
- Land detector on ground contact; auto-disarm COM_DISARM_LAND after landing and
  COM_DISARM_PRFLT after arming without taking off.
"""

from __future__ import annotations

import math

# Shared with ardupilot.py (autopilot_base.py); the `as` imports are re-exported: the
# endpoint's modules and the tests read them here (`ap.FAILED`).
from sim_vehicle.autopilot_base import (
    ACCEPTED,
    DENIED,
    FLAG_AUTO,
    FLAG_GUIDED,
    FLAG_STABILIZE,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    SETPOINT_ACCEPTED,
    SEV_CRITICAL,
    SEV_INFO,
    TEMPORARILY_REJECTED,
    TM_ATTITUDE,
    TM_PITCH_RATE,
    TM_ROLL_RATE,
    TM_THROTTLE,
    TM_THRUST_BODY,
    TM_YAW_RATE,
    Events,
    Output,
    SetpointResult,
    finite,
    quaternion_fault,
    rates_fault,
)
from sim_vehicle.autopilot_base import FAILED as FAILED
from sim_vehicle.autopilot_base import FORCE_DISARM_MAGIC as FORCE_DISARM_MAGIC
from sim_vehicle.autopilot_base import RATE_ABS_MAX as RATE_ABS_MAX
from sim_vehicle.autopilot_base import SEV_WARNING as SEV_WARNING
from sim_vehicle.autopilot_base import UNSUPPORTED as UNSUPPORTED
from sim_vehicle.autopilot_params import LOOPS_PX4, OBL_DISARM, OBL_HOLD, vehicle_specs
from sim_vehicle.flight_stack import (
    MAMBO,
    RATES_SEPARATE,
    FlightStack,
    RateSetpointRace,
    offboard_rates,
)
from sim_vehicle.onboard_control import AttitudeControl, OnboardUde, PositionControl, yaw_of
from sim_vehicle.px4_attitude import Px4AttitudeStack
from sim_vehicle.px4_position import PositionTarget, Px4PositionControl, position_target
from sim_vehicle.sensors import SensorSample
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.quaternion import IDENTITY, Quat
from ude_offboard.control.vec import ZERO3, Vec3

# PX4 main modes and AUTO sub modes (px4_custom_mode.h).
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1, 2, 3, 4, 5, 6, 7)
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

MODE_NAMES: dict[tuple[int, int], str] = {
    (MAIN_MANUAL, 0): "MANUAL",
    (MAIN_ALTCTL, 0): "ALTCTL",
    (MAIN_POSCTL, 0): "POSCTL",
    (MAIN_ACRO, 0): "ACRO",
    (MAIN_OFFBOARD, 0): "OFFBOARD",
    (MAIN_STABILIZED, 0): "STABILIZED",
    (MAIN_AUTO, SUB_READY): "AUTO.READY",
    (MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_AUTO, SUB_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_MISSION): "AUTO.MISSION",
    (MAIN_AUTO, SUB_RTL): "AUTO.RTL",
    (MAIN_AUTO, SUB_LAND): "AUTO.LAND",
}
OFFBOARD = (MAIN_OFFBOARD, 0)
LOITER = (MAIN_AUTO, SUB_LOITER)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
LAND = (MAIN_AUTO, SUB_LAND)
RTL = (MAIN_AUTO, SUB_RTL)
POSCTL = (MAIN_POSCTL, 0)
ALTCTL = (MAIN_ALTCTL, 0)
GUIDED_MAINS = (MAIN_POSCTL, MAIN_ALTCTL, MAIN_OFFBOARD)  # HEARTBEAT: GUIDED_ENABLED

STREAM_MAX_GAP_S = 0.5  # "> 2 Hz": consecutive setpoints no further apart than this


def custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def decode_custom_mode(value: int) -> tuple[int, int]:
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


def mode_name(main: int, sub: int) -> str:
    return MODE_NAMES.get((main, sub), f"MODE({main},{sub})")


class Autopilot:
    """The flight-stack state machine, flying its onboard controllers. Times are vehicle
    seconds."""

    def __init__(self, vehicle: VehicleParams | None = None,
                 params: dict[str, float] | None = None,
                 stack: FlightStack = MAMBO) -> None:
        self.vehicle = vehicle if vehicle is not None else bundled_params().vehicle
        self.stack = stack
        self.armed = False  # before the overrides: the safety parameters check it
        # The onboard loops: the Mambo's own, or PX4 v1.16's for every other vehicle
        # (autopilot_params.OWN_LOOPS), each with its parameter set.
        self.loops, self.specs = vehicle_specs(self.vehicle, stack)
        self.params: dict[str, float] = {k: float(s.default) for k, s in self.specs.items()}
        self.events = Events()
        self.att: AttitudeControl | Px4AttitudeStack
        self.pos: PositionControl | Px4PositionControl
        if self.loops == LOOPS_PX4:
            self.att = Px4AttitudeStack(self.vehicle, self.params)
            self.pos = Px4PositionControl(self.vehicle, self.params)
        else:
            self.att = AttitudeControl(self.vehicle)
            self.pos = PositionControl(self.vehicle)
        self.sp_position = PositionTarget()  # the last SET_POSITION_TARGET_LOCAL_NED
        self._ude: OnboardUde | None = None
        for k, v in (params or {}).items():
            if not self.set_param(k, float(v)):
                raise ValueError(f"parameter {k}: expected a known name and an allowed value, "
                                 f"found {v!r}")
        self.armed = False
        self.intended: tuple[int, int] = LOITER  # the mode the user selected
        self.nav: tuple[int, int] = LOITER  # the mode actually flying (failsafe may differ)
        self.failsafe = False
        self.landed = True
        self.has_flown = False
        self._landed_since: float = 0.0
        self._armed_at: float = 0.0
        self.t_s = 0.0
        # Offboard signal.
        self.last_sp_t: float | None = None
        self.stream_start_t: float | None = None
        self.sp_kind = ""  # "attitude", "rates", "actuator"
        self.sp_q: Quat = IDENTITY
        self.sp_rates: Vec3 = ZERO3
        self.sp_thrust_norm = 0.0
        self.sp_controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.sp_type_mask = 0
        self.rate_race = RateSetpointRace()  # SIM_OF_RATES 1 (docs/px4-compat.md §5)
        # Autopilot-mode targets.
        self.hold_pos: Vec3 = ZERO3
        self.hold_yaw = 0.0
        self.takeoff_z = -1.0
        self.home: Vec3 = ZERO3
        # Last tracked attitude target (for ATTITUDE_TARGET).
        self.target_q: Quat = IDENTITY
        self.target_rates: Vec3 = ZERO3
        self.target_thrust_norm = 0.0
        self._last_meas = None
        self._held = False
        self.setpoints_accepted = 0
        self.setpoints_rejected = 0

    def set_param(self, name: str, value: float) -> bool:
        spec = self.specs.get(name)
        if spec is None or not spec.accepts(value):
            return False
        if spec.armed_locked and self.armed:
            return False
        if name == "SIM_ATT_CTRL" and int(value) == 1:
            # The onboard UDE flies the bundled config's attitude gains (the paper's Table I).
            self._ude = OnboardUde(bundled_params().attitude, self.vehicle)
        self.params[name] = float(value)
        self.att.configure(self.params)
        self.pos.configure(self.params)
        return True

    @property
    def main_mode(self) -> int:
        return self.nav[0]

    @property
    def sub_mode(self) -> int:
        return self.nav[1]

    @property
    def custom_mode(self) -> int:
        return custom_mode(*self.nav)

    @property
    def mode_name(self) -> str:
        return mode_name(*self.nav)

    @property
    def intended_mode_name(self) -> str:
        return mode_name(*self.intended)

    @property
    def mode_flags(self) -> int:
        """HEARTBEAT.base_mode bits of the flying mode (docs/px4-compat.md §2)."""
        guided = FLAG_STABILIZE | FLAG_GUIDED if self.nav[0] in GUIDED_MAINS else 0
        return FLAG_AUTO | FLAG_STABILIZE if self.nav[0] == MAIN_AUTO else guided

    @property
    def offboard_active(self) -> bool:
        """The companion's setpoints are what is flown now (OFFBOARD, no failsafe)."""
        return self.nav == OFFBOARD

    @property
    def flies_itself(self) -> bool:
        """Armed in an AUTO mode: no setpoint is due (docs/design.md §10)."""
        return self.armed and self.nav[0] == MAIN_AUTO

    def set_custom_mode(self, t_s: float, value: int) -> int:
        """SET_MODE's custom_mode (main << 16 | sub << 24)."""
        return self.set_mode(t_s, *decode_custom_mode(value))

    def return_to_launch(self, t_s: float) -> int:
        return self.set_mode(t_s, MAIN_AUTO, SUB_RTL)

    @property
    def landed_state(self) -> int:
        if self.landed:
            return LANDED_ON_GROUND
        if self.nav == TAKEOFF:
            return LANDED_TAKEOFF
        if self.nav == LAND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    def offboard_signal(self, t_s: float) -> bool:
        # 1 ns of slack: vehicle times are multiples of the period, their float differences
        # are not exact, and the loss must not depend on rounding.
        return (self.last_sp_t is not None
                and t_s - self.last_sp_t <= self.params["COM_OF_LOSS_T"] + 1e-9)

    def offboard_stream_ok(self, t_s: float) -> bool:
        if not self.offboard_signal(t_s) or self.stream_start_t is None:
            return False
        need_s = self.params["SIM_OF_STREAM_T"]
        if need_s <= 0.0:  # v1.16's code: the signal is enough (docs/px4-compat.md §6)
            return True
        if self.last_sp_t is not None and t_s - self.last_sp_t > STREAM_MAX_GAP_S:
            return False
        return t_s - self.stream_start_t >= need_s

    def _note_setpoint(self, t_s: float) -> None:
        if self.last_sp_t is None or t_s - self.last_sp_t > STREAM_MAX_GAP_S:
            self.stream_start_t = t_s
        self.last_sp_t = t_s
        self.setpoints_accepted += 1

    def _reject(self, reason: str) -> SetpointResult:
        self.setpoints_rejected += 1
        return SetpointResult(False, reason)

    def on_attitude_target(self, t_s: float, type_mask: int, q: tuple, rates: tuple,
                           thrust: float, thrust_body: tuple | None = None) -> SetpointResult:
        use_att = not type_mask & TM_ATTITUDE
        use_rates = not type_mask & TM_ROLL_RATE and not type_mask & TM_PITCH_RATE
        if not use_att and not use_rates:
            return self._reject("no attitude and no rates")
        if use_att:
            fault = quaternion_fault(q)
            if fault:
                return self._reject(fault)
        rr = (0.0 if type_mask & TM_ROLL_RATE else float(rates[0]),
              0.0 if type_mask & TM_PITCH_RATE else float(rates[1]),
              0.0 if type_mask & TM_YAW_RATE else float(rates[2]))
        fault = rates_fault(rr)
        if fault:
            return self._reject(fault)
        thrust_norm = self.sp_thrust_norm
        if not type_mask & TM_THROTTLE:
            if type_mask & TM_THRUST_BODY:
                tb = tuple(thrust_body or (0.0, 0.0, 0.0))
                if not finite(tb):
                    return self._reject("non-finite thrust_body")
                if not (-1.0 <= tb[2] <= 0.0 and abs(tb[0]) <= 1.0 and abs(tb[1]) <= 1.0):
                    return self._reject("thrust_body out of range")
                thrust_norm = -tb[2]
            else:
                if not math.isfinite(thrust):
                    return self._reject("non-finite thrust")
                if not 0.0 <= thrust <= 1.0:
                    return self._reject("thrust out of range")
                thrust_norm = thrust
        if use_att:
            self.sp_kind = "attitude"
            self.sp_q = qm.normalize(tuple(map(float, q)))  # type: ignore[arg-type]
        else:
            self.sp_kind = "rates"
        self.sp_rates = rr
        self.sp_thrust_norm = thrust_norm
        self.sp_type_mask = type_mask
        if use_att and use_rates and self.params["SIM_OF_RATES"] == RATES_SEPARATE:
            self.rate_race.published(self.params["SIM_OF_RATE_SHR"])
        self._note_setpoint(t_s)
        return SETPOINT_ACCEPTED

    def _offboard_rates(self, q: Quat, att_rate_sp: Vec3) -> tuple[Vec3, Vec3]:
        """Rate setpoint and feed-forward rates of an attitude setpoint (flight_stack.py)."""
        mode = int(self.params["SIM_OF_RATES"])
        raw = mode == RATES_SEPARATE and self.rate_race.take()
        return offboard_rates(mode, q, att_rate_sp, self.sp_rates,
                              bool(self.sp_type_mask & TM_YAW_RATE), raw)

    def on_actuator_target(self, t_s: float, group: int, controls: tuple) -> SetpointResult:
        if group != 0:
            return self._reject(f"actuator group {group}")
        c = tuple(map(float, controls[:4]))
        if not finite(c):
            return self._reject("non-finite actuator control")
        if abs(c[0]) > 1.0 or abs(c[1]) > 1.0 or abs(c[2]) > 1.0 or not 0.0 <= c[3] <= 1.0:
            return self._reject("actuator control out of range")
        self.sp_kind = "actuator"
        self.sp_controls = c  # type: ignore[assignment]
        self._note_setpoint(t_s)
        return SETPOINT_ACCEPTED

    def on_position_target(self, t_s: float, frame: int, type_mask: int, pos: tuple,
                           vel: tuple, acc: tuple, yaw: float, yaw_rate: float) -> SetpointResult:
        """SET_POSITION_TARGET_LOCAL_NED: a setpoint for PX4's position controller, which
        feeds the attitude loop in OFFBOARD (px4_position.py; PX4's loops only)."""
        q = self._last_meas.q_wxyz if self._last_meas is not None else IDENTITY
        target = position_target(frame, type_mask, pos, vel, acc, yaw, yaw_rate, q)
        if isinstance(target, str):
            return self._reject(target)
        if not isinstance(self.pos, Px4PositionControl):
            return self._reject("position setpoints need PX4's loops (not the Mambo's)")
        self.sp_kind = "position"
        self.sp_position = target
        self.sp_type_mask = TM_ROLL_RATE | TM_PITCH_RATE | TM_YAW_RATE  # ATTITUDE_TARGET's
        self._note_setpoint(t_s)
        return SETPOINT_ACCEPTED

    def arm(self, t_s: float, arm: bool, force: bool = False) -> int:
        if arm:
            if self.armed:
                return ACCEPTED
            if self.intended == OFFBOARD and not self.offboard_signal(t_s):
                self.events.add(SEV_CRITICAL, "Arming denied: offboard signal lost")
                return TEMPORARILY_REJECTED
            if self.intended[0] in (MAIN_MANUAL, MAIN_STABILIZED, MAIN_ACRO):
                self.events.add(SEV_CRITICAL, "Arming denied: manual control lost")
                return TEMPORARILY_REJECTED
            self.armed = True
            self.has_flown = False
            self._armed_at = t_s
            self.att.reset()
            self.pos.reset()
            self._enter_nav(self.intended, t_s)
            self.events.add(SEV_INFO, "Armed by external command")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self.events.add(SEV_CRITICAL, "Disarming denied: not landed")
            return DENIED
        self._disarm("external command")
        return ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.failsafe = False
        self.nav = self.intended
        if self.nav in (TAKEOFF, LAND, RTL):
            self.intended = self.nav = LOITER
        self.events.add(SEV_INFO, f"Disarmed by {why}")

    def set_mode(self, t_s: float, main: int, sub: int) -> int:
        target = (main, sub if main == MAIN_AUTO else 0)
        if target not in MODE_NAMES:
            return DENIED
        if target[0] in (MAIN_MANUAL, MAIN_STABILIZED, MAIN_ACRO):
            self.events.add(SEV_CRITICAL, "Switching to mode denied: no manual control")
            return TEMPORARILY_REJECTED
        if target in ((MAIN_AUTO, SUB_MISSION), (MAIN_AUTO, SUB_READY)):
            self.events.add(SEV_CRITICAL, "Switching to mode denied: no valid mission")
            return TEMPORARILY_REJECTED
        in_air = self.armed and not self.landed
        if target == OFFBOARD and in_air and not self.offboard_stream_ok(t_s):
            self.events.add(SEV_CRITICAL, "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        if target == TAKEOFF:
            self.takeoff_z = -self.params["MIS_TAKEOFF_ALT"]
        self.intended = target
        self.failsafe = False
        self._enter_nav(target, t_s)
        return ACCEPTED

    def takeoff(self, t_s: float, rel_alt_m: float | None) -> int:
        alt = rel_alt_m if rel_alt_m is not None and math.isfinite(rel_alt_m) and rel_alt_m > 0.0 \
            else self.params["MIS_TAKEOFF_ALT"]
        self.takeoff_z = self.home[2] - alt
        self.intended = TAKEOFF
        self.failsafe = False
        self._enter_nav(TAKEOFF, t_s)
        return ACCEPTED

    def land(self, t_s: float) -> int:
        self.intended = LAND
        self.failsafe = False
        self._enter_nav(LAND, t_s)
        return ACCEPTED

    def _enter_nav(self, mode: tuple[int, int], t_s: float) -> None:
        if mode != self.nav:
            self.events.add(SEV_INFO, f"Mode: {mode_name(*mode)}")
        prev = self.nav
        self.nav = mode
        m = self._last_meas
        if m is not None and (mode in (LOITER, POSCTL, ALTCTL, LAND, RTL) or prev != mode):
            self.hold_pos = m.pos_ned_m
            self.hold_yaw = yaw_of(m.q_wxyz)
        if mode in (TAKEOFF, LAND) and self.landed:
            self.pos.reset()

    def start_in_air(self) -> None:
        """A scenario that begins airborne: armed and holding, as if it had taken off."""
        self.armed = True
        self.landed = False
        self.has_flown = True
        self.intended = self.nav = LOITER

    def update(self, t_s: float, dt_s: float, meas: SensorSample, on_ground: bool,
               held: bool = False) -> Output:
        """One control period. `meas` has pos_ned_m, vel_ned_m_s, q_wxyz, omega_frd_rad_s;
        `on_ground` is the land detector's input (ground contact); `held` (in the hand
        before a toss) freezes the controllers' integrators."""
        self.t_s = t_s
        self._held = held
        first = self._last_meas is None
        self._last_meas = meas
        if first:
            self.hold_pos = meas.pos_ned_m
            self.hold_yaw = yaw_of(meas.q_wxyz)
        self._land_detector(t_s, on_ground)
        self._offboard_rules(t_s)
        self._auto_disarm(t_s)
        if not self.armed:
            self.att.reset()
            self.pos.reset()
            self.target_thrust_norm = 0.0
            return Output(0.0, ZERO3, False)
        return self._control(t_s, dt_s, meas)

    def _land_detector(self, t_s: float, on_ground: bool) -> None:
        if on_ground and not self.landed:
            self.landed = True
            self._landed_since = t_s
            self.events.add(SEV_INFO, "Landing detected")
        elif not on_ground and self.landed:
            self.landed = False
            if self.armed:
                self.has_flown = True
                self.events.add(SEV_INFO, "Takeoff detected")

    def _offboard_rules(self, t_s: float) -> None:
        if self.intended != OFFBOARD or not self.armed:
            return
        if not self.failsafe and not self.offboard_signal(t_s):
            self.failsafe = True
            act = int(self.params["COM_OBL_RC_ACT"])
            self.events.add(SEV_CRITICAL, "Failsafe activated: no offboard")
            if act == OBL_DISARM:
                self._disarm("failsafe")
                return
            self._enter_nav(LOITER if act == OBL_HOLD else LAND, t_s)
        elif self.failsafe and self.offboard_signal(t_s):
            self.failsafe = False
            self.events.add(SEV_INFO, "Failsafe cleared: offboard resumed")
            self._enter_nav(OFFBOARD, t_s)

    def _auto_disarm(self, t_s: float) -> None:
        if not self.armed or not self.landed:
            return
        since = max(self._landed_since, self._armed_at)
        if self.has_flown or self.nav == LAND:
            limit = self.params["COM_DISARM_LAND"]
        else:
            limit = self.params["COM_DISARM_PRFLT"]
            if self.nav == TAKEOFF:
                return
        if limit > 0.0 and t_s - since >= limit:
            self._disarm("auto disarm")

    def _control(self, t_s: float, dt_s: float, meas: SensorSample) -> Output:
        q, w = meas.q_wxyz, meas.omega_frd_rad_s
        nav = self.nav
        airborne_ctl = not self.landed and not self._held
        if nav == OFFBOARD:
            if self.sp_kind == "actuator":
                c = self.sp_controls
                tm = self.vehicle.torque_max_nm
                self.target_thrust_norm = c[3]
                return Output(c[3] * self.vehicle.thrust_max_n,
                              (c[0] * tm[0], c[1] * tm[1], c[2] * tm[2]), True)
            pos = self.pos
            if self.sp_kind == "position" and isinstance(pos, Px4PositionControl):
                # PX4's mc_pos_control feeds the attitude loop (px4_position.py).
                q_sp, thrust_n, yaw_rate = pos.track(
                    dt_s, meas.pos_ned_m, meas.vel_ned_m_s, q, self.sp_position,
                    self.params["MPC_Z_VEL_MAX_UP"], self.params["MPC_Z_VEL_MAX_DN"],
                    airborne_ctl)
                self.target_q, self.target_rates = q_sp, ZERO3
                self.target_thrust_norm = thrust_n / self.vehicle.thrust_max_n
                rate_sp = self.att.attitude_to_rates(q, q_sp, yaw_rate)
                return Output(thrust_n, self.att.rates_to_torque(
                    dt_s, w, rate_sp, airborne_ctl, thrust_n=thrust_n), False)
            thrust_n = self.sp_thrust_norm * self.vehicle.thrust_max_n
            if self.sp_kind == "attitude":
                rate_sp, rate_ff = self._offboard_rates(q, self.att.attitude_to_rates(q, self.sp_q))
                self.target_q = self.sp_q
            elif self.sp_kind == "rates":
                rate_sp = rate_ff = self.sp_rates
                self.target_q = q
            else:  # armed in OFFBOARD on the ground before any setpoint kind: idle
                return Output(0.0, ZERO3, False)
            self.target_rates = self.sp_rates
            self.target_thrust_norm = self.sp_thrust_norm
            if self._ude is not None and self.params["SIM_ATT_CTRL"] == 1 \
                    and self.sp_kind == "attitude":
                return Output(thrust_n, self._ude.track(dt_s, q, w, self.sp_q, self.sp_rates,
                                                        self.landed or self._held), False)
            return Output(thrust_n, self.att.rates_to_torque(dt_s, w, rate_sp, airborne_ctl,
                                                             rate_ff, thrust_n), False)

        # Autopilot modes: position control.
        vz_up = self.params["MPC_TKO_SPEED"]
        vz_down = self.params["MPC_LAND_SPEED"]
        hp = self.hold_pos
        if nav == TAKEOFF:
            sp: tuple = (hp[0], hp[1], self.takeoff_z)
            if abs(meas.pos_ned_m[2] - self.takeoff_z) < 0.1:
                self.intended = LOITER
                self._enter_nav(LOITER, t_s)
                self.hold_pos = (hp[0], hp[1], self.takeoff_z)
        elif nav == LAND:
            sp = (hp[0], hp[1], None)
        elif nav == RTL:
            h = self.home
            sp = (h[0], h[1], min(hp[2], h[2] - 1.0))
            if math.hypot(meas.pos_ned_m[0] - h[0], meas.pos_ned_m[1] - h[1]) < 0.2:
                self._enter_nav(LAND, t_s)
                self.hold_pos = (h[0], h[1], meas.pos_ned_m[2])
        else:  # LOITER, POSCTL, ALTCTL: hold where we are
            sp = hp
        if self.landed and nav != TAKEOFF:
            # On the ground in a hold or land mode: motors at idle (no lift).
            self.pos.reset()
            self.att.reset()
            self.target_q = q
            self.target_thrust_norm = 0.0
            return Output(0.0, ZERO3, False)
        q_sp, thrust_n = self.pos.update(dt_s, meas.pos_ned_m, meas.vel_ned_m_s, sp, vz_up,
                                         vz_down, self.hold_yaw, integrate=airborne_ctl)
        self.target_q = q_sp
        self.target_rates = ZERO3
        self.target_thrust_norm = thrust_n / self.vehicle.thrust_max_n
        rate_sp = self.att.attitude_to_rates(q, q_sp)
        return Output(thrust_n, self.att.rates_to_torque(dt_s, w, rate_sp, airborne_ctl,
                                                         thrust_n=thrust_n), False)
