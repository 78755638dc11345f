"""The simulated Mambo as a plant: rigid body (eqs 1-4) + rotors/mixer/motor lag +
disturbances + sensors, advanced in fixed physics sub-steps.

Per physics sub-step h (default 1 ms, `Scenario.physics_rate_hz`):
  1. the motor lags move the four rotor thrusts towards the (held) command;
  2. the allocation matrix gives the realised thrust F and torque tau (eqs 2, 4);
  3. d_xi = drag on the air-relative velocity (wind and gusts advanced by h, the wind taken
     at the body's position) + force injections; d_q = torque injections + the thrust's
     torque about a payload-shifted CoM, and the angular damper -k_w omega
     (`Scenario.angular_drag_n_m_s`, PX4 SIH's SIH_KDW; 0 by default); all from the
     sub-step's starting state and held over it (the drag time constants m / c_lin ~ 8 s
     and J / k_w ~ 1 s are far longer than h);
  4. one RK4 step of (1)-(4) with ground contact (sim_vehicle.dynamics), unless held.
A control period dt_s is split into n = dt_s / h sub-steps (rounded up to a whole number
when dt_s is not a multiple of h; the sub-step is then dt_s / n so time stays exact).

The state (`truth`, the sensors' position) is that of the centre of mass, which a payload
moves off the geometric centre by r_c = m_p r_p / (m + m_p) (3.5 mm for the 6 g coin).

Held (before `initial.release_time_s`): pose fixed in the hand, zero velocity and rate; at
release the body gets the scenario's initial velocity and body rate. The accelerometer
reads the hand's reaction (-g in the body frame) while held and the ground's while landed.

Randomness (gusts, sensor noise, the estimator's errors) comes from numpy Generators seeded
by SeedSequence([scenario.seed, seed]), one independent stream each (spawned children 0, 1,
2: adding the third left the first two unchanged), so a run is a pure function of
(vehicle, scenario, seed, the command sequence).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim_vehicle.disturbances import Injections, MassProperties, Wind, drag, mass_properties
from sim_vehicle.dynamics import RigidBody, RigidBodyParams, RigidBodyState, Touchdown, from_flat
from sim_vehicle.scenario import Scenario
from sim_vehicle.sensors import Sensors, SensorSample
from sim_vehicle.vehicle import NO_SATURATION, Mixer, Motors, Rotors, Saturation, motor_lag_step
from ude_offboard.config import bundled_params
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.types import Measurement
from ude_offboard.control.vec import ZERO3, Vec3


class Plant:
    """The vehicle's physics, stepped once per control period (by the autopilot, or by any
    controller of your own: no sockets, threads or clocks, so it is the fastest way to fly
    the control core against the full simulated vehicle).

        plant = Plant(params.vehicle, load_scenario(scenario_path("case2_wind")), seed=0)
        cascade = Cascade(params)
        meas = plant.measurement                # what the sensors read now, as a Measurement
        cmd = cascade.update(dt_s, meas, ref)
        plant.step(dt_s, cmd.thrust_n, cmd.torque_frd_nm)

    `vehicle` is the nominal model the controller was designed for (default: the Mambo);
    the scenario makes the true vehicle from it (payload, mass and inertia errors), adds
    wind, injected forces and sensor noise. What can be read after each step: `sample` (the
    sensors' SensorSample, stamped with the vehicle time), `measurement` (the same as the
    control core's Measurement), `truth` (the exact state), `t_s`, `landed`, `saturated`.
    Readings are properties like `Cascade.state`; `sensors()` is the older spelling of
    `sample`, kept for the callers that use it.
    """

    def __init__(self, vehicle: VehicleParams | None = None, scenario: Scenario | None = None,
                 seed: int = 0) -> None:
        nominal = vehicle if vehicle is not None else bundled_params().vehicle
        sc = scenario if scenario is not None else Scenario()
        self.scenario = sc
        self.seed = seed
        self.nominal_vehicle = nominal
        self.vehicle = sc.vehicle_params(nominal)  # the true vehicle
        v = self.vehicle
        self.mass: MassProperties = mass_properties(v.mass_kg, v.inertia_kg_m2, sc.payload)
        self.body_params = RigidBodyParams(self.mass.mass_kg, self.mass.inertia_kg_m2,
                                           v.gravity_m_s2)
        self._deriv = self.body_params.deriv
        self._g = v.gravity_m_s2
        ss = np.random.SeedSequence([sc.seed, seed])
        wind_ss, sensor_ss, estimate_ss = ss.spawn(3)
        self.wind = Wind(sc.wind, np.random.Generator(np.random.PCG64(wind_ss)))
        self.sensor_model = Sensors(sc.sensors, np.random.Generator(np.random.PCG64(sensor_ss)),
                                    v.gravity_m_s2,
                                    np.random.Generator(np.random.PCG64(estimate_ss)))
        self.injections = Injections(sc.injections)
        self.mixer = Mixer(v)
        self._mix = self.mixer.mix
        ini = sc.initial
        hover = 0.25 * self.hover_thrust_n
        self.motors = Motors(v, (hover,) * 4 if ini.motors_at_hover else (0.0,) * 4)
        self.physics_dt_s = sc.physics_dt_s
        self._split_dt_s, self._split = -1.0, (1, 0.0)  # the last `_substeps`
        # With release_after = "armed_offboard" the hand waits (release time unknown) until
        # start_release_clock() is called, when the vehicle is armed in OFFBOARD.
        self.awaiting_release_trigger = ini.release_after == "armed_offboard"
        self._release_s = math.inf if self.awaiting_release_trigger else ini.release_time_s
        self.held = self.awaiting_release_trigger or ini.release_time_s > 0.0
        if self.held:
            state = RigidBodyState(ini.pos_ned_m, ZERO3, ini.q_wxyz, ZERO3)
        else:
            state = RigidBodyState(ini.pos_ned_m, ini.vel_ned_m_s, ini.q_wxyz,
                                   ini.omega_frd_rad_s)
        self.body = RigidBody(self.body_params, state,
                              landed=(not self.held) and ini.pos_ned_m[2] >= 0.0)
        self._t_ns = 0
        self._cmd: Rotors = self.motors.thrusts_n
        self.saturation: Saturation = NO_SATURATION
        self.thrust_n, self.torque_frd_nm = self.mixer.unmix(self.motors.thrusts_n)
        self.force_ned_n: Vec3 = ZERO3  # last d_xi (drag + injections)
        self.dist_torque_frd_nm: Vec3 = ZERO3  # last d_q (injections + CoM offset)
        self.physics_steps = 0
        s0 = self.body.flat
        self.wind.at(s0[0], s0[1], s0[2])
        f0 = self.wind.force(s0[3], s0[4], s0[5])
        i0 = self.injections.force_ned_n(0.0)
        self._last_inputs = (self.thrust_n, f0[0] + i0[0], f0[1] + i0[1], f0[2] + i0[2])
        self._sample = self._measure()

    @property
    def t_s(self) -> float:
        return self._t_ns * 1e-9

    @property
    def t_ns(self) -> int:
        return self._t_ns

    @property
    def truth(self) -> RigidBodyState:
        return from_flat(self.body.flat)

    @property
    def landed(self) -> bool:
        return self.body.landed and not self.held

    @property
    def touchdown(self) -> Touchdown | None:
        """The last arrival on the ground (speed, tilt), or None."""
        return self.body.touchdown

    @property
    def rotor_thrusts_n(self) -> Rotors:
        """Actual rotor thrusts (after the motor lag), PX4 order 1..4."""
        return self.motors.thrusts_n

    @property
    def rotor_commands_n(self) -> Rotors:
        """Rotor thrusts commanded (after mixing and limits), PX4 order 1..4."""
        return self._cmd

    @property
    def motor_outputs(self) -> Rotors:
        """Actual rotor thrusts normalized to 0..1 of rotor_thrust_max_n (SERVO_OUTPUT_RAW)."""
        k = 1.0 / self.vehicle.rotor_thrust_max_n
        t = self.motors.thrusts_n
        return (t[0] * k, t[1] * k, t[2] * k, t[3] * k)

    @property
    def saturated(self) -> bool:
        return self.saturation.any

    @property
    def hover_thrust_n(self) -> float:
        """The true hover thrust (payload included)."""
        return self.mass.mass_kg * self._g

    @property
    def wind_ned_m_s(self) -> Vec3:
        return self.wind.velocity_ned_m_s

    @property
    def sample(self) -> SensorSample:
        """The sample taken at the end of the last step (noise/bias/delay per scenario)."""
        return self._sample

    @property
    def measurement(self) -> Measurement:
        """`sample` as the control core's Measurement (what `Cascade.update` takes)."""
        return self._sample.to_measurement()

    def sensors(self) -> SensorSample:
        """The same as `sample` (the method form the autopilot and telemetry call)."""
        return self._sample

    def step(self, dt_s: float, thrust_n: float, torque_frd_nm: Sequence[float]) -> None:
        """Mix (thrust, torque) with saturation priority, then advance dt_s."""
        rotors, self.saturation = self._mix(thrust_n, (torque_frd_nm[0], torque_frd_nm[1],
                                                       torque_frd_nm[2]))
        self._advance(dt_s, rotors)

    def step_rotors(self, dt_s: float, rotor_thrusts_n: Sequence[float]) -> None:
        """Advance dt_s with rotor thrust commands (PX4 order 1..4), clipped to the limits."""
        r = (float(rotor_thrusts_n[0]), float(rotor_thrusts_n[1]), float(rotor_thrusts_n[2]),
             float(rotor_thrusts_n[3]))
        rotors, self.saturation = self.mixer.clip(r)
        self._advance(dt_s, rotors)

    def _advance(self, dt_s: float, cmd: Rotors) -> None:
        if not dt_s > 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s: expected a finite number > 0, found {dt_s!r}")
        self._cmd = cmd
        n, h = self._substeps(dt_s)
        t0 = self._t_ns * 1e-9
        body = self.body
        advance = body.advance
        wind = self.wind
        jet = wind.jet
        mean_at = wind.mean_at
        c_lin, c_quad = wind.drag_linear_n_s_m, wind.drag_quadratic_n_s2_m2
        wx, wy, wz = wind.velocity_ned_m_s
        # The gusts the sub-steps see, drawn all at once (they do not depend on the state).
        gusts = wind.advance_gusts(h, n) if wind.gusty else None
        varying = gusts is not None or jet  # else the wind is the same throughout
        if varying:
            m, g = wind.params.mean_ned_m_s, wind.gust
        inj = self.injections
        unmix = self.mixer.unmix
        rc = self.mass.com_offset_frd_m
        rcx, rcy = rc[0], rc[1]
        has_inj = bool(inj.items)
        kw = self.scenario.angular_drag_n_m_s
        held = self.held
        lag, lag_step = self.motors.alpha(h), motor_lag_step
        rotors = self.motors.thrusts_n
        thrust, tau = self.thrust_n, self.torque_frd_nm
        drag_on = drag
        fx = fy = fz = dx = dy = 0.0
        ix = iy = iz = 0.0
        for i in range(n):
            t = t0 + i * h
            # The motor lags move the rotors towards the held command, then B [T1..T4].
            rotors = lag_step(rotors, cmd, lag)
            thrust, tau = unmix(rotors)
            # d_xi: drag on the air-relative velocity; the wind at the body's position.
            s = body.flat
            if varying:
                if gusts is not None:
                    g = gusts[i]
                if jet:
                    m = mean_at(s[0], s[1], s[2])
                wx, wy, wz = m[0] + g[0], m[1] + g[1], m[2] + g[2]
            fx, fy, fz = drag_on(c_lin, c_quad, s[3] - wx, s[4] - wy, s[5] - wz)
            # The thrust's torque about a payload-shifted CoM: r_c x (0, 0, F).
            dx = rcy * thrust
            dy = -rcx * thrust
            if has_inj:
                f = inj.force_ned_n(t)
                fx, fy, fz = fx + f[0], fy + f[1], fz + f[2]
                ix, iy, iz = inj.torque_frd_nm(t)
            if kw:  # the angular damper joins the torque injections (both d_q)
                ix, iy, iz = ((ix if has_inj else 0.0) - kw * s[10],
                              (iy if has_inj else 0.0) - kw * s[11],
                              (iz if has_inj else 0.0) - kw * s[12])
            body.t_s = t
            if held:
                if t + 0.5 * h < self._release_s:
                    continue
                self._release()
                held = False
            advance(h, thrust, fx, fy, fz, tau[0] + dx + ix, tau[1] + dy + iy, tau[2] + iz)
        wind.velocity_ned_m_s = (wx, wy, wz)
        self.motors.thrusts_n = rotors
        self.physics_steps += n
        self._t_ns += round(dt_s * 1e9)
        self.thrust_n = thrust
        self.torque_frd_nm = tau
        self.force_ned_n = (fx, fy, fz)
        self.dist_torque_frd_nm = (dx + ix, dy + iy, iz)
        self._last_inputs = (thrust, fx, fy, fz)
        self._sample = self._measure()

    def _substeps(self, dt_s: float) -> tuple[int, float]:
        """(n, h) for a control period dt_s (module docstring), kept for the next call with
        the same period (every tick's)."""
        if dt_s != self._split_dt_s:
            ratio = dt_s / self.physics_dt_s
            n = round(ratio)
            if abs(ratio - n) > 1e-9 * ratio:
                n = math.ceil(ratio)
            n = max(1, n)
            self._split_dt_s, self._split = dt_s, (n, dt_s / n)
        return self._split

    def start_release_clock(self) -> None:
        """Start counting `initial.release_time_s` from now (release_after = armed_offboard)."""
        if self.awaiting_release_trigger:
            self.awaiting_release_trigger = False
            self._release_s = self.t_s + self.scenario.initial.release_time_s

    def _release(self) -> None:
        ini = self.scenario.initial
        s = self.body.flat
        v, w = ini.vel_ned_m_s, ini.omega_frd_rad_s
        self.body.flat = (s[0], s[1], s[2], v[0], v[1], v[2], s[6], s[7], s[8], s[9],
                          w[0], w[1], w[2])
        self.body.landed = False
        self.held = False

    def acceleration_ned(self) -> Vec3:
        """Total acceleration now (eq 2 with the last step's inputs; 0 when held or landed)."""
        if self.held or self.body.landed:
            return ZERO3
        s = self.body.flat
        thrust, fx, fy, fz = self._last_inputs
        r = self._deriv(s[6], s[7], s[8], s[9], 0.0, 0.0, 0.0, thrust, fx, fy, fz, 0.0, 0.0, 0.0)
        return (r[0], r[1], r[2])

    def _measure(self) -> SensorSample:
        s = self.body.flat
        acc = self.acceleration_ned()
        return self.sensor_model.measure(self.t_s, (s[0], s[1], s[2]), (s[3], s[4], s[5]),
                                         (s[6], s[7], s[8], s[9]), (s[10], s[11], s[12]), acc)
