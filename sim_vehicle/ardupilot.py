"""The ArduPilot personality: ArduCopter 4.6's modes, arming and GUIDED_NOGPS rules for the
simulated vehicle (`--stack ardupilot`; docs/px4-compat.md §14).

Pure, as autopilot.py (the PX4-like one, whose interface to the endpoint it shares): the
endpoint feeds it decoded setpoints and commands with the vehicle time and calls `update()`
once per control tick; it returns the collective thrust and body torque. Behaviour, as
measured on ArduCopter 4.6.3 SITL and read from its source (mode_guided.cpp,
GCS_Mavlink.cpp, motors.cpp, land_detector.cpp, mode_land.cpp):

- custom_mode is the Copter mode number: boots in STABILIZE (0); GUIDED (4), LAND (9) and
  GUIDED_NOGPS (20) are modelled, other Copter modes FAILED ("not modelled"), unknown
  numbers DENIED. DO_SET_MODE(1, mode) and SET_MODE; MAV_CMD_NAV_LAND switches to LAND.
- Arming: accepted in STABILIZE, GUIDED and GUIDED_NOGPS without any setpoint; refused
  (FAILED) in LAND. For ARMING_DELAY_SEC (2 s, `SIM_ARM_DELAY_S`) the motors are held
  shut down whatever the setpoint says; then, once the setpoint's thrust (or climb rate) is
  positive, they spool up for MOT_SPOOL_TIME and only then is the vehicle no longer
  "landed" (until then: no thrust, attitude controller relaxed). Disarm in the air only
  with param2 = 21196. Auto-disarm after DISARM_DELAY s landed.
- SET_ATTITUDE_TARGET (GUIDED, GUIDED_NOGPS): quaternion w, x, y, z (FRD -> NED); the body
  rates, all three or none (type_mask 1|2|4), are the attitude controller's feed-forward;
  bit 128 flies the rates alone; bit 64 (throttle ignored), a non-unit quaternion or some
  rates ignored but not all make Copter re-initialize guided: level, climb rate 0.
  `thrust`: with GUID_OPTIONS bit 3 the throttle 0..1 (x thrust_max_n; ATC_ANGLE_BOOST
  divides it by cos(tilt)); without, a climb rate (0.5 holds, 0/1 = WPNAV_SPEED_DN/UP)
  flown by the vertical controller. Outside the guided modes a valid setpoint is counted
  as accepted (it ends a lockstep tick) but not flown, as Copter drops it.
- GUID_TIMEOUT: no setpoint for that long -> attitude level (yaw kept), climb rate 0; the
  vehicle stays armed in its mode, drifting, and never lands by itself.
- LAND: level, descends at LAND_SPEED; the land detector (thrust low on the ground for
  1 s) ends it, the motors spool down and the vehicle disarms itself. No horizontal
  position hold (as Copter's LAND without a position estimate).
"""

from __future__ import annotations

import math

from sim_vehicle.autopilot_base import (
    ACCEPTED,
    DENIED,
    FAILED,
    FLAG_GUIDED,
    FLAG_STABILIZE,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    SETPOINT_ACCEPTED,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    TM_ATTITUDE,
    TM_RATES,
    TM_THROTTLE,
    UNSUPPORTED,
    Events,
    Output,
    SetpointResult,
    quaternion_fault,
    rates_fault,
)
from sim_vehicle.copter_attitude import CopterAttitudeControl, CopterRatePid, angle_boost
from sim_vehicle.copter_params import (
    GUID_THRUST_AS_THRUST,
    LAND_DETECTOR_TRIGGER_SEC,
    climb_rate_m_s,
    copter_specs,
)
from sim_vehicle.flight_stack import FlightStack, flight_stack
from sim_vehicle.onboard_control import yaw_of
from sim_vehicle.sensors import SensorSample
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.quaternion import IDENTITY, Quat
from ude_offboard.control.vec import ZERO3, Vec3

# ArduCopter's mode numbers (Mode::Number), and the ones modelled.
COPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER",
                6: "RTL", 7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP",
                15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB",
                20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW",
                24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE"}
STABILIZE, GUIDED, LAND, GUIDED_NOGPS = 0, 4, 9, 20
MODELLED = (STABILIZE, GUIDED, LAND, GUIDED_NOGPS)
GUIDED_MODES = (GUIDED, GUIDED_NOGPS)
FLAG_MANUAL_INPUT = 64  # MAV_MODE_FLAG_MANUAL_INPUT_ENABLED: Copter sets it in every mode
# The land detector's "throttle at its lower limit": below 1/8 of the hover throttle
# (land_detector.cpp's motor limit, here on the throttle actually output).
LAND_THROTTLE_FRACTION = 0.125
COPTER = flight_stack("ardupilot")


def copter_mode_name(number: int) -> str:
    return COPTER_MODES.get(number, f"MODE{number}")


class CopterAutopilot:
    """ArduCopter's state machine (module docstring); the attribute and method names are
    those the endpoint, telemetry and GCS protocol use of autopilot.Autopilot."""

    def __init__(self, vehicle: VehicleParams | None = None,
                 params: dict[str, float] | None = None,
                 stack: FlightStack = COPTER) -> None:
        self.vehicle = vehicle if vehicle is not None else bundled_params().vehicle
        self.stack = stack
        self.armed = False
        self.specs = copter_specs(self.vehicle)
        self.params: dict[str, float] = {k: float(s.default) for k, s in self.specs.items()}
        self.events = Events()
        self.att = CopterAttitudeControl(self.vehicle, self.params)
        self.accel_z = CopterRatePid()  # AC_PosControl's vertical acceleration PID
        for k, v in (params or {}).items():
            if not self.set_param(k, float(v)):
                raise ValueError(f"parameter {k}: expected a known name and an allowed value, "
                                 f"found {v!r}")
        self.mode = STABILIZE
        self.landed = True  # Copter's ap.land_complete
        self.failsafe = False  # GUID_TIMEOUT is no failsafe: nothing to report
        self.t_s = 0.0
        self.home: Vec3 = ZERO3
        self._armed_at = 0.0
        self._spool = 0.0  # 0 ground idle .. 1 throttle unlimited (MOT_SPOOL_TIME)
        self._land_criteria_s = 0.0  # how long the land detector's criteria have held
        self._landed_since = 0.0
        self._throttle = 0.0  # the last throttle output, 0..1
        self._z_target: float | None = None  # the vertical controller's altitude target
        # The guided angle target (guided_angle_state).
        self.sp_t: float | None = None
        self.sp_q: Quat | None = IDENTITY  # None: rates only (attitude ignored)
        self.sp_rates: Vec3 = ZERO3
        self.sp_use_thrust = False
        self.sp_value = 0.5  # thrust 0..1, or the climb rate's setpoint 0..1
        self.sp_type_mask = 0
        self._holding = False  # GUID_TIMEOUT's level hold applied
        self.target_q: Quat = IDENTITY
        self.target_rates: Vec3 = ZERO3
        self.target_thrust_norm = 0.0
        self._last_meas: SensorSample | None = None
        self.setpoints_accepted = 0
        self.setpoints_rejected = 0
        self.setpoints_outside_guided = 0

    # ---- parameters and identity ----
    def set_param(self, name: str, value: float) -> bool:
        spec = self.specs.get(name)
        if spec is None or not spec.accepts(value) or (spec.armed_locked and self.armed):
            return False
        self.params[name] = float(value)
        self.att.configure(self.params)
        p = self.params
        self.accel_z.kp, self.accel_z.ki = p["PSC_ACCZ_P"], p["PSC_ACCZ_I"]
        self.accel_z.imax, self.accel_z.flte = p["PSC_ACCZ_IMAX"], 20.0
        return True

    @property
    def main_mode(self) -> int:
        return self.mode

    @property
    def sub_mode(self) -> int:
        return 0

    @property
    def custom_mode(self) -> int:
        return self.mode

    @property
    def mode_name(self) -> str:
        return copter_mode_name(self.mode)

    @property
    def intended_mode_name(self) -> str:
        return self.mode_name

    @property
    def mode_flags(self) -> int:
        """GCS_MAVLINK_Copter::base_mode(): STABILIZE and MANUAL_INPUT always, GUIDED in
        GUIDED."""
        return FLAG_STABILIZE | FLAG_MANUAL_INPUT | (FLAG_GUIDED if self.mode == GUIDED else 0)

    @property
    def offboard_active(self) -> bool:
        """The companion's setpoints are what is flown (a guided mode, no timeout)."""
        return self.mode in GUIDED_MODES and not self.timed_out(self.t_s)

    @property
    def flies_itself(self) -> bool:
        """Landing, or holding after GUID_TIMEOUT: no setpoint is due (docs/design.md §10)."""
        return self.armed and (self.mode == LAND or (
            self.mode in GUIDED_MODES and self.sp_t is not None and self.timed_out(self.t_s)))

    @property
    def landed_state(self) -> int:
        if self.landed:
            return LANDED_ON_GROUND
        return LANDED_LANDING if self.mode == LAND else LANDED_IN_AIR

    @property
    def in_arming_delay(self) -> bool:
        return self.armed and self.t_s - self._armed_at < self.params["SIM_ARM_DELAY_S"] - 1e-9

    def timed_out(self, t_s: float) -> bool:
        # 1 ns of slack, as autopilot.offboard_signal: vehicle times are not exact floats.
        return self.sp_t is None or t_s - self.sp_t > self.params["GUID_TIMEOUT"] + 1e-9

    # ---- setpoints ----
    def _reject(self, reason: str, t_s: float) -> SetpointResult:
        self.setpoints_rejected += 1
        if self.mode in GUIDED_MODES:  # Copter: mode_guided.init(true): level, climb 0
            self._hold_level(t_s)
        return SetpointResult(False, reason)

    def _hold_level(self, t_s: float | None) -> None:
        """The guided angle target reset to level at the target's yaw, rates 0, climb 0."""
        self.sp_q = self._level_q()
        self.sp_rates = ZERO3
        if self.sp_use_thrust:
            self._z_target = None  # the vertical controller starts again
        self.sp_use_thrust = False
        self.sp_value = 0.5
        if t_s is not None:  # a fresh hold: GUID_TIMEOUT counts from now
            self.sp_t = t_s
            self._holding = False

    def _level_q(self) -> Quat:
        """Level at the attitude target's heading."""
        y = yaw_of(self.att.q_target)
        return (math.cos(y / 2), 0.0, 0.0, math.sin(y / 2))

    def on_attitude_target(self, t_s: float, type_mask: int, q: tuple, rates: tuple,
                           thrust: float, thrust_body: tuple | None = None) -> SetpointResult:
        """GCS_MAVLINK_Copter::handle_message_set_attitude_target (module docstring).
        `thrust_body` is not read by Copter."""
        if type_mask & TM_THROTTLE:
            return self._reject("throttle ignored", t_s)
        use_att = not type_mask & TM_ATTITUDE
        if use_att:
            fault = quaternion_fault(q)
            if fault:
                return self._reject(fault, t_s)
        ignored = type_mask & TM_RATES
        if ignored not in (0, TM_RATES):
            return self._reject("some body rates ignored, not all", t_s)
        rr = ZERO3 if ignored else (float(rates[0]), float(rates[1]), float(rates[2]))
        fault = rates_fault(rr)
        if fault or not math.isfinite(thrust):
            return self._reject(fault or "non-finite thrust", t_s)
        self.setpoints_accepted += 1
        if self.mode not in GUIDED_MODES:
            self.setpoints_outside_guided += 1
            return SETPOINT_ACCEPTED
        use_thrust = bool(int(self.params["GUID_OPTIONS"]) & GUID_THRUST_AS_THRUST)
        if self.sp_use_thrust and not use_thrust:
            self._z_target = None
        q_sp = tuple(map(float, q))
        self.sp_q = qm.normalize(q_sp) if use_att else None  # type: ignore[arg-type]
        self.sp_rates = rr
        self.sp_use_thrust = use_thrust
        self.sp_value = min(max(thrust, -1.0), 1.0) if use_thrust else min(max(thrust, 0.0), 1.0)
        self.sp_type_mask = type_mask
        self.sp_t = t_s
        self._holding = False
        return SETPOINT_ACCEPTED

    def on_position_target(self, t_s: float, frame: int, type_mask: int, pos: tuple,
                           vel: tuple, acc: tuple, yaw: float, yaw_rate: float) -> SetpointResult:
        return self._reject("position setpoints are not modelled for ardupilot", t_s)

    def on_actuator_target(self, t_s: float, group: int, controls: tuple) -> SetpointResult:
        return self._reject("ArduPilot has no actuator setpoints", t_s)

    # ---- commands ----
    def arm(self, t_s: float, arm: bool, force: bool = False) -> int:
        if arm:
            if self.armed:
                return ACCEPTED
            if self.mode not in (STABILIZE, *GUIDED_MODES):
                self.events.add(SEV_CRITICAL, "Arm: Mode not armable")
                return FAILED
            self.armed = True
            self._armed_at = self._landed_since = t_s
            self._spool = 0.0
            self._reset_controllers()
            self.events.add(SEV_INFO, "Arming motors")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self.events.add(SEV_CRITICAL, "Disarm: vehicle is flying")
            return FAILED
        self._disarm("Disarming motors")
        return ACCEPTED

    def _disarm(self, text: str) -> None:
        self.armed = False
        self._spool = 0.0
        self.events.add(SEV_INFO, text)

    def set_mode(self, t_s: float, number: int, _sub: int = 0) -> int:
        if number not in COPTER_MODES:
            return DENIED
        if number not in MODELLED:
            self.events.add(SEV_WARNING, f"Mode change to {copter_mode_name(number)} failed: "
                                         "not modelled")
            return FAILED
        if number != self.mode:
            self.events.add(SEV_INFO, f"Mode {copter_mode_name(number)}")
        self.mode = number
        if number in GUIDED_MODES:  # angle_control_start: level, climb 0, timer restarted
            self._hold_level(t_s)
        self._z_target = None
        return ACCEPTED

    def set_custom_mode(self, t_s: float, value: int) -> int:
        return self.set_mode(t_s, int(value))

    def land(self, t_s: float) -> int:
        return self.set_mode(t_s, LAND)

    def takeoff(self, t_s: float, rel_alt_m: float | None) -> int:
        return UNSUPPORTED  # GUIDED's position-controlled take-off is not modelled

    def return_to_launch(self, t_s: float) -> int:
        return self.set_mode(t_s, 6)  # RTL: not modelled, FAILED

    def start_in_air(self) -> None:
        """A scenario that begins airborne: armed in GUIDED_NOGPS, holding (no setpoint)."""
        self.armed = True
        self.landed = False
        self._spool = 1.0
        self.mode = GUIDED_NOGPS
        self._armed_at = -1e9

    # ---- the control period ----
    def _reset_controllers(self) -> None:
        m = self._last_meas
        self.att.reset(m.q_wxyz if m is not None else IDENTITY)
        self.accel_z.reset()
        self._z_target = None

    def update(self, t_s: float, dt_s: float, meas: SensorSample, on_ground: bool,
               held: bool = False) -> Output:
        """One control period; `on_ground` is ground contact, `held` (in the hand before a
        toss) keeps the vehicle landed."""
        self.t_s = t_s
        if self._last_meas is None:
            self.att.reset(meas.q_wxyz)
        self._last_meas = meas
        out = self._control(t_s, dt_s, meas) if self.armed else None
        self._land_detector(dt_s, on_ground or held, t_s)
        self._auto_disarm(t_s)
        if out is None or not self.armed:
            self._throttle = self.target_thrust_norm = 0.0
            self.target_q = meas.q_wxyz
            return Output(0.0, ZERO3, False)
        return out

    def _spool_towards(self, dt_s: float, up: bool) -> None:
        step = dt_s / max(self.params["MOT_SPOOL_TIME"], 1e-3)
        self._spool = min(1.0, self._spool + step) if up else max(0.0, self._spool - step)

    def _idle(self, meas: SensorSample) -> Output:
        """On the ground at idle: no thrust, the attitude controller relaxed."""
        self._reset_controllers()
        self._throttle = self.target_thrust_norm = 0.0
        self.target_q, self.target_rates = meas.q_wxyz, ZERO3
        return Output(0.0, ZERO3, False)

    def _control(self, t_s: float, dt_s: float, meas: SensorSample) -> Output:
        if self.in_arming_delay:  # motors shut down (motors.cpp: no interlock)
            return self._idle(meas)
        if self.mode in GUIDED_MODES:
            return self._guided(t_s, dt_s, meas)
        if self.mode == LAND:
            if self.landed:
                self._spool_towards(dt_s, up=False)
                if self._spool <= 0.0:
                    self._disarm("Disarming motors: landed")
                return self._idle(meas)
            return self._fly(dt_s, meas, self._level_q(), ZERO3, None,
                             -self.params["LAND_SPEED"] * 0.01)
        return self._idle(meas)  # STABILIZE: no pilot, throttle at zero

    def _guided(self, t_s: float, dt_s: float, meas: SensorSample) -> Output:
        """ModeGuided::angle_control_run."""
        if self.timed_out(t_s) and not self._holding:
            self._hold_level(None)
            self._holding = True
            self.events.add(SEV_WARNING, "Guided: setpoint timeout, holding level")
        p = self.params
        climb = 0.0 if self.sp_use_thrust else climb_rate_m_s(
            self.sp_value, p["WPNAV_SPEED_UP"], p["WPNAV_SPEED_DN"])
        positive = (self.sp_value > 0.0) if self.sp_use_thrust else climb > 0.0
        if self.landed:
            if not positive:
                self._spool_towards(dt_s, up=False)
                return self._idle(meas)
            self._spool_towards(dt_s, up=True)
            if self._spool < 1.0:
                return self._idle(meas)
            self.landed = False
            self._land_criteria_s = 0.0
            self.events.add(SEV_INFO, "Takeoff")
        thrust = self.sp_value if self.sp_use_thrust else None
        q_des = self.sp_q if self.sp_q is not None else None
        return self._fly(dt_s, meas, q_des, self.sp_rates, thrust, climb)

    def _fly(self, dt_s: float, meas: SensorSample, q_des: Quat | None, rates: Vec3,
             thrust: float | None, climb_m_s: float) -> Output:
        """Attitude controller plus the throttle: `thrust` (0..1) or the vertical
        controller at `climb_m_s` (up), then the angle boost (ATC_ANGLE_BOOST)."""
        q, w = meas.q_wxyz, meas.omega_frd_rad_s
        self._spool = 1.0
        if q_des is None:  # rates alone: input_rate_bf_roll_pitch_yaw
            self.att.q_target = q
            self.att.w_target = rates
            torque = self.att.rates_to_torque(dt_s, w, rates)
        else:
            torque, q_next = self.att.update(dt_s, q, w, q_des, rates)
            if q_des is self.sp_q:
                self.sp_q = q_next  # Copter turns its stored target at the rates
        throttle = thrust if thrust is not None else self._vertical(dt_s, meas, climb_m_s)
        if self.params["ATC_ANGLE_BOOST"] >= 1:
            throttle = angle_boost(throttle, q)
        throttle = min(max(throttle, 0.0), 1.0)
        self._throttle = self.target_thrust_norm = throttle
        self.target_q, self.target_rates = self.att.q_target, self.att.w_target
        return Output(throttle * self.vehicle.thrust_max_n, torque, False)

    def _vertical(self, dt_s: float, meas: SensorSample, climb_m_s: float) -> float:
        """AC_PosControl's vertical loops: the altitude target moves at the climb rate;
        velocity = rate + PSC_POSZ_P error, acceleration = PSC_VELZ_P velocity error, the
        acceleration PID (cm/s^2, PSC_ACCZ_*) adds to MOT_THST_HOVER in 1/1000 units."""
        p = self.params
        up = -meas.pos_ned_m[2]
        vz_up = -meas.vel_ned_m_s[2]
        if self._z_target is None:
            self._z_target = up
            self.accel_z.reset()
        self._z_target += climb_m_s * dt_s
        # The target is not let run away from the vehicle (AC_PosControl limits it too).
        self._z_target = min(max(self._z_target, up - 1.0), up + 1.0)
        v_sp = climb_m_s + p["PSC_POSZ_P"] * (self._z_target - up)
        v_sp = min(max(v_sp, -abs(p["WPNAV_SPEED_DN"]) * 0.01), p["WPNAV_SPEED_UP"] * 0.01)
        a_sp = p["PSC_VELZ_P"] * (v_sp - vz_up)
        f_ned = qm.rotate(meas.q_wxyz, meas.accel_frd_m_s2)
        a_up = -(f_ned[2] + self.vehicle.gravity_m_s2)
        u = self.accel_z.update(dt_s, a_sp * 100.0, a_up * 100.0,
                                self._throttle <= 0.0 or self._throttle >= 1.0)
        return p["MOT_THST_HOVER"] + u * 0.001

    def _land_detector(self, dt_s: float, on_ground: bool, t_s: float) -> None:
        """land_detector.cpp: throttle at its lower limit, not accelerating, slow (the
        ground contact stands for both) for LAND_DETECTOR_TRIGGER_SEC -> landed."""
        if self.landed:
            return
        low = self._throttle <= LAND_THROTTLE_FRACTION * self.params["MOT_THST_HOVER"]
        if on_ground and (low or not self.armed):
            self._land_criteria_s += dt_s
            if self._land_criteria_s >= LAND_DETECTOR_TRIGGER_SEC - 1e-9 or not self.armed:
                self.landed = True
                self._landed_since = t_s
                self.events.add(SEV_INFO, "Land complete")
        else:
            self._land_criteria_s = 0.0

    def _auto_disarm(self, t_s: float) -> None:
        """auto_disarm_check: landed (the throttle low in every mode without a pilot) for
        DISARM_DELAY s -> disarmed."""
        if not self.armed or not self.landed:
            return
        delay = self.params["DISARM_DELAY"]
        since = max(self._landed_since, self._armed_at)
        if delay > 0 and t_s - since >= delay - 1e-9:
            self._disarm("Disarming motors: auto disarm")

