"""Closed-loop test harness: a controller against sim_vehicle.dynamics (eqs (1)-(4), RK4).

The plant runs at `physics_hz` (1 kHz), the controller at `control_hz` (200 Hz) with a
zero-order hold, ideal sensors (the true state). Options: a first-order actuator lag
(`motor_lag_s`, on thrust and torque, or per rotor with the mixer), an X-quad mixer with
per-rotor thrust limits (`rotor_limits=True`), constant or scheduled external force d_xi
(NED) and torque d_q (FRD).

    sim = ClosedLoop(params, q0=..., pos0=...)
    log = sim.run(duration_s, reference_fn)      # reference_fn(t, meas) -> Reference
    log.rmse_pos(t_from=5.0)

Anything with `update(dt_s, meas, ref) -> Command` can be flown (Cascade by default).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from sim_vehicle.dynamics import Inputs, RigidBody, RigidBodyParams, RigidBodyState, rk4_step
from ude_offboard.control import quaternion as qm
from ude_offboard.control.cascade import Cascade
from ude_offboard.control.params import ControllerParams, VehicleParams
from ude_offboard.control.types import Command, Measurement, Reference
from ude_offboard.control.vec import ZERO3, Vec3

ReferenceFn = Callable[[float, Measurement], Reference]
VecFn = Callable[[float], Vec3]


def lissajous(t: float, meas: Measurement | None = None) -> Reference:
    """The paper's Case II reference xi_r = [sin .5t, sin .25t, -1] with analytic derivatives."""
    return Reference(
        pos_ned_m=(math.sin(0.5 * t), math.sin(0.25 * t), -1.0),
        vel_ned_m_s=(0.5 * math.cos(0.5 * t), 0.25 * math.cos(0.25 * t), 0.0),
        acc_ned_m_s2=(-0.25 * math.sin(0.5 * t), -0.0625 * math.sin(0.25 * t), 0.0),
    )


def hover_at(pos: Vec3, yaw_rad: float = 0.0) -> ReferenceFn:
    def ref(t: float, meas: Measurement) -> Reference:
        return Reference(pos_ned_m=pos, yaw_rad=yaw_rad)

    return ref


class XMixer:
    """X quadrotor: rotors at +-45 deg, per-rotor thrust limits, plain clipping.

    Rotor (x, y) signs in FRD and reaction-torque sign about b3: front-right, back-left,
    front-left, back-right. A rotor at r = (x, y, 0) with thrust f along -b3 gives the torque
    r x (0, 0, -f) = (-y f, x f, 0).
    """

    def __init__(self, vehicle: VehicleParams) -> None:
        self.l = vehicle.arm_length_m * math.sqrt(0.5)
        self.k = vehicle.rotor_torque_per_thrust_m
        self.f_min = vehicle.rotor_thrust_min_n
        self.f_max = vehicle.rotor_thrust_max_n
        # Positions (x fwd, y right) and yaw reaction signs.
        self.rotors = ((1.0, 1.0, -1.0), (-1.0, -1.0, -1.0), (1.0, -1.0, 1.0), (-1.0, 1.0, 1.0))

    def allocate(self, thrust: float, tau: Vec3) -> tuple[float, float, float, float]:
        arm, k = self.l, self.k
        out = []
        for x, y, s in self.rotors:
            f = 0.25 * (thrust - tau[0] * y / arm + tau[1] * x / arm + tau[2] * s / k)
            out.append(min(self.f_max, max(self.f_min, f)))
        return tuple(out)  # type: ignore[return-value]

    def wrench(self, f: tuple[float, float, float, float]) -> tuple[float, Vec3]:
        arm, k = self.l, self.k
        thrust = tx = ty = tz = 0.0
        for fi, (x, y, s) in zip(f, self.rotors, strict=True):
            thrust += fi
            tx += -y * arm * fi
            ty += x * arm * fi
            tz += s * k * fi
        return thrust, (tx, ty, tz)


@dataclass
class Log:
    t: list[float] = field(default_factory=list)
    pos: list[Vec3] = field(default_factory=list)
    pos_ref: list[Vec3] = field(default_factory=list)
    q: list[qm.Quat] = field(default_factory=list)
    omega: list[Vec3] = field(default_factory=list)
    cmd: list[Command] = field(default_factory=list)
    states: list[dict] = field(default_factory=list)

    def add(self, t: float, meas: Measurement, ref: Reference, cmd: Command) -> None:
        self.t.append(t)
        self.pos.append(meas.pos_ned_m)
        self.pos_ref.append(ref.pos_ned_m)
        self.q.append(meas.q_wxyz)
        self.omega.append(meas.omega_frd_rad_s)
        self.cmd.append(cmd)

    def rmse_pos(self, t_from: float = 0.0) -> Vec3:
        sums = [0.0, 0.0, 0.0]
        n = 0
        for t, p, r in zip(self.t, self.pos, self.pos_ref, strict=True):
            if t >= t_from:
                n += 1
                for i in range(3):
                    sums[i] += (p[i] - r[i]) ** 2
        return tuple(math.sqrt(s / max(n, 1)) for s in sums)  # type: ignore[return-value]

    def max_abs_pos_err(self, t_from: float = 0.0) -> float:
        return max((max(abs(p[i] - r[i]) for i in range(3))
                    for t, p, r in zip(self.t, self.pos, self.pos_ref, strict=True)
                    if t >= t_from), default=0.0)


class ClosedLoop:
    def __init__(
        self,
        params: ControllerParams,
        *,
        controller: object | None = None,
        pos0: Vec3 = (0.0, 0.0, -1.0),
        vel0: Vec3 = ZERO3,
        q0: qm.Quat = qm.IDENTITY,
        omega0: Vec3 = ZERO3,
        control_hz: float = 200.0,
        physics_hz: float = 1000.0,
        motor_lag_s: float = 0.0,
        rotor_limits: bool = False,
        force_ned_n: Vec3 | VecFn = ZERO3,
        torque_frd_nm: Vec3 | VecFn = ZERO3,
        plant_vehicle: VehicleParams | None = None,
        ground: bool = False,
    ) -> None:
        self.params = params
        self.ctrl = controller if controller is not None else Cascade(params)
        v = plant_vehicle or params.vehicle
        self.vehicle = v
        self.body = RigidBody(RigidBodyParams(v.mass_kg, v.inertia_kg_m2, v.gravity_m_s2),
                              RigidBodyState(pos0, vel0, qm.normalize(q0), omega0))
        self.ground = ground
        self.n_sub = round(physics_hz / control_hz)
        self.dt_ctrl = 1.0 / control_hz
        self.dt_phys = self.dt_ctrl / self.n_sub
        self.lag = motor_lag_s
        self.mixer = XMixer(v) if rotor_limits else None
        self.force = force_ned_n
        self.torque = torque_frd_nm
        hover = v.hover_thrust_n
        self.act_thrust = hover
        self.act_torque: Vec3 = ZERO3
        self.act_rotors = [hover / 4.0] * 4
        self.t = 0.0

    def measurement(self) -> Measurement:
        s = self.body.state
        # Specific force in the body frame: (thrust force + d_xi)/m rotated to FRD.
        f = qm.rotate(s.q_wxyz, (0.0, 0.0, -self.act_thrust))
        m = self.vehicle.mass_kg
        d = self._vec(self.force)
        acc_b = qm.rotate_inverse(s.q_wxyz, ((f[0] + d[0]) / m, (f[1] + d[1]) / m,
                                             (f[2] + d[2]) / m))
        return Measurement(s.pos_ned_m, s.vel_ned_m_s, s.q_wxyz, s.omega_frd_rad_s, acc_b)

    def _vec(self, v: Vec3 | VecFn) -> Vec3:
        return v(self.t) if callable(v) else v

    def step(self, ref_fn: ReferenceFn) -> tuple[Measurement, Reference, Command]:
        meas = self.measurement()
        ref = ref_fn(self.t, meas)
        cmd = self.ctrl.update(self.dt_ctrl, meas, ref)
        thrust, tau = cmd.thrust_n, cmd.torque_frd_nm
        h = self.dt_phys
        a = 1.0 if self.lag <= 0.0 else 1.0 - math.exp(-h / self.lag)
        target_rotors = self.mixer.allocate(thrust, tau) if self.mixer is not None else None
        for _ in range(self.n_sub):
            if target_rotors is not None:
                self.act_rotors = [r + a * (tr - r) for r, tr in
                                   zip(self.act_rotors, target_rotors, strict=True)]
                self.act_thrust, self.act_torque = self.mixer.wrench(tuple(self.act_rotors))
            else:
                self.act_thrust += a * (thrust - self.act_thrust)
                at = self.act_torque
                self.act_torque = (at[0] + a * (tau[0] - at[0]), at[1] + a * (tau[1] - at[1]),
                                   at[2] + a * (tau[2] - at[2]))
            u = Inputs(self.act_thrust, self.act_torque, self._vec(self.force),
                       self._vec(self.torque))
            if self.ground:
                self.body.update(h, u)
            else:
                self.body.state = rk4_step(self.body.params, self.body.state, u, h)
            self.t += h
        return meas, ref, cmd

    def run(self, duration_s: float, ref_fn: ReferenceFn, *, keep_states: bool = False,
            stop: Callable[[Measurement, Command], bool] | None = None) -> Log:
        log = Log()
        n = round(duration_s / self.dt_ctrl)
        for _ in range(n):
            t = self.t
            meas, ref, cmd = self.step(ref_fn)
            log.add(t, meas, ref, cmd)
            if keep_states:
                log.states.append(self.ctrl.state.as_dict())  # type: ignore[attr-defined]
            if stop is not None and stop(meas, cmd):
                break
        return log
