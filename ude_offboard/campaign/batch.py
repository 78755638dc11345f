"""Fly a set of cases: one vehicle (floats) or a shard of them (arrays) through the same
Cascade and the same plant (sim_vehicle.fleet), and judge every case (docs/design.md §14).

The one module of the campaign that imports sim_vehicle (tests/test_layers.py): a campaign
flies the plant's equations in-process, without the MAVLink loop.

Per control period dt = 1 / control_hz, in this order: the measurement is the true state,
through the estimator's errors ([sensors] estimator: sim_vehicle.estimator's processes on
the batch, each case's normals from its own stream), plus the case's white sensor noise,
and the controller gets the one of delay_s ago (rounded to whole periods; the first until
then); the reference is the recovery attitude (attitude-only flight,
thrust m g of the nominal vehicle) or the mission's; the cascade's command then holds over
the plant's physics sub-steps. The judgement uses the true state at each measurement:
- time to level: the first control time with tilt < success.tilt_deg (NaN: never);
- sign flips: changes of sign of the scalar part of q_r* (x) q (|.| > 1e-9), the quaternion
  error's hemisphere: a start at rest that rotates the short way has none (no unwinding);
- position RMSE per axis and the peak error norm from metrics_from_s on;
- below ground: z > 0 (NED) at any time; valid: every command valid and every state finite.

`output = "attitude"` (docs/design.md §14): the vehicle's PX4 v1.16 attitude and rate loops
(sim_vehicle.fleet.px4_stack) run every control period on the measured attitude and rates
and fly the plant; the companion's cascade steps only at the telemetry samples of the
config's [flight_stack] (125 Hz on PX4: the samples of a 200 Hz loop the link lets through,
so 5 or 10 ms apart, each step's dt the time since the last) and its q_m (normalized) and F
(within 0..thrust_max_n) are SET_ATTITUDE_TARGET with the body rates ignored (PX4's type
mask 0x07), applied from the next period on and held until the next answer: the one-tick
hold of the loopback, where the vehicle's tick k answers the companion's reply to tick k-1.
Before the first answer the vehicle holds the start attitude at the nominal hover thrust.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from sim_vehicle.estimator import MODELS, EstimateErrorProcesses
from sim_vehicle.fleet import Fleet, TrueVehicles, px4_stack
from ude_offboard.campaign.cases import Cases, NoiseStreams
from ude_offboard.campaign.spec import CampaignSpec
from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.cascade import Cascade
from ude_offboard.control.missions import Hover, Lissajous
from ude_offboard.control.params import ControllerParams
from ude_offboard.control.types import Command, Measurement, Reference
from ude_offboard.errors import ConfigError

Recorder = Callable[[float, Measurement, Reference, Command, Cascade], None]
HOVER_POINT = (0.0, 0.0, -1.0)


def _mission(spec: CampaignSpec) -> Lissajous | Hover | None:
    if spec.mode == "lissajous":
        return Lissajous()
    if spec.mode == "hover":
        return Hover(HOVER_POINT)
    return None


def _start(spec: CampaignSpec, cases: Cases) -> tuple:
    """Initial position and velocity: on the mission's first point (with its velocity), or
    at the recovery's start altitude."""
    mission = _mission(spec)
    if mission is None:
        return (0.0, 0.0, -spec.recovery.start_altitude_m), (0.0, 0.0, 0.0)
    ref = mission.reference(0.0)
    return ref.pos_ned_m, ref.vel_ned_m_s


def _recovery_reference(spec: CampaignSpec, q0: qm.Quat) -> Reference:
    if spec.recovery.reference == "identity":  # Section V.C.1's q_r = [1 0 0 0]
        return Reference(attitude_wxyz=qm.IDENTITY)
    # level with the heading of the start (the tilt is what a recovery needs)
    yaw = qm.to_euler_zyx(q0)[2]
    return Reference(attitude_wxyz=qm.from_euler_zyx(0.0, 0.0, yaw))


class AttitudeLink:
    """`output = "attitude"`: the companion's answers through PX4's loops (module docstring)."""

    def __init__(self, spec: CampaignSpec, params: ControllerParams, q0: qm.Quat,
                 zero: Any) -> None:
        fs = params.flight_stack
        if fs is None:
            raise ConfigError("campaign.output", "'actuator', or a config with a "
                              "[flight_stack] table (its telemetry rate)", spec.config)
        v = params.vehicle
        self.stack = px4_stack(v)
        self.ratio = fs.telemetry_rate_hz / spec.control_hz  # samples per control period
        self.thrust_max_n = v.thrust_max_n
        self.q_sp: qm.Quat = tuple(c + zero for c in q0)  # type: ignore[assignment]
        self.thrust_n: Any = v.hover_thrust_n + zero
        self._answer: tuple | None = None
        self._last_k: int | None = None

    def sample_dt(self, k: int, dt: float) -> float | None:
        """The companion's step at period k (the time since its last sample), or None if
        the link sends no telemetry sample in this period."""
        if k > 0 and math.floor(k * self.ratio + 1e-9) == math.floor((k - 1) * self.ratio
                                                                     + 1e-9):
            return None
        last, self._last_k = self._last_k, k
        return dt / self.ratio if last is None else (k - last) * dt

    def answer(self, cmd: Command) -> None:
        """The companion's reply, for the vehicle from the next period on; an invalid
        command is not sent (link/codec.attitude_target), so the vehicle keeps its setpoint."""
        ok = cmd.valid
        if not ew.is_batch(ok) and not ok:
            return
        q = qm.normalize(cmd.q_m_wxyz)
        thrust = ew.clip(cmd.thrust_n, 0.0, self.thrust_max_n)
        if ew.is_batch(ok):
            q = tuple(ew.where(ok, q[i], self.q_sp[i]) for i in range(4))  # type: ignore[assignment]
            thrust = ew.where(ok, thrust, self.thrust_n)
        self._answer = (q, thrust)

    def step(self, dt: float, meas: Measurement) -> tuple[Any, Any]:
        """PX4's loops on the held setpoint: the thrust and torque of this period."""
        rate_sp = self.stack.attitude_to_rates(meas.q_wxyz, self.q_sp)
        thrust = self.thrust_n
        tau = self.stack.rates_to_torque(dt, meas.omega_frd_rad_s, rate_sp, True,
                                         thrust_n=thrust)
        if self._answer is not None:
            self.q_sp, self.thrust_n = self._answer
            self._answer = None
        return thrust, tau


def _vec(x: Any, scalar: bool) -> Any:
    """A block of noise normals (width, n) as floats for one vehicle."""
    if x is None or not scalar:
        return x
    return tuple(float(v) for v in x[:, 0])


def fly_cases(spec: CampaignSpec, params: ControllerParams, cases: Cases, *,
              scalar: bool = False, record: Recorder | None = None) -> dict[str, np.ndarray]:
    """Fly the cases (all at once; `scalar`: `cases` is one case held as floats) and return
    the per-case results, each an array of shape (n,)."""
    v = params.vehicle
    true = TrueVehicles(
        mass_kg=cases.mass_kg, inertia_kg_m2=cases.inertia_kg_m2,
        com_offset_frd_m=cases.com_offset_frd_m,
        motor_time_constant_s=cases.motor_time_constant_s, thrust_scale=cases.thrust_scale,
        drag_linear_n_s_m=spec.wind.drag_linear_n_s_m,
        drag_quadratic_n_s2_m2=spec.wind.drag_quadratic_n_s2_m2,
        wind_mean_ned_m_s=cases.wind_mean_ned_m_s, gust_std_m_s=spec.wind.gust_std_m_s,
        gust_time_constant_s=spec.wind.gust_time_constant_s, force_ned_n=cases.force_ned_n,
        torque_frd_nm=cases.torque_frd_nm, step_torque_frd_nm=cases.step_torque_frd_nm,
        step_time_s=spec.disturbance.step_time_s)
    pos0, vel0 = _start(spec, cases)
    zero = 0.0 * cases.mass_kg  # 0.0, or zeros of the shard's shape
    fleet = Fleet(v, true, tuple(p + zero for p in pos0), tuple(u + zero for u in vel0),
                  cases.q_wxyz, cases.omega_frd_rad_s, physics_dt_s=1.0 / spec.physics_hz)
    gusty = any(s > 0.0 for s in spec.wind.gust_std_m_s)
    sn = spec.sensors
    noise = NoiseStreams(spec, cases.first, cases.n, gusty, sn.any, sn.estimator != "none")
    g0 = noise.start_gusts()
    if g0 is not None:
        fleet.start_gusts(_vec(np.array(g0), scalar))
    e0 = noise.start_estimator()
    estimate = None if e0 is None else EstimateErrorProcesses(MODELS[sn.estimator],
                                                              _vec(e0, scalar))
    delay = round(sn.delay_s * spec.control_hz)
    past: deque[Measurement] = deque(maxlen=delay + 1)
    cascade = Cascade(params)
    link = AttitudeLink(spec, params, fleet.q_wxyz, zero) if spec.output == "attitude" \
        else None
    mission = _mission(spec)
    ref = None if mission is not None else _recovery_reference(spec, fleet.q_wxyz)
    q_r = ref.attitude_wxyz if ref is not None else None
    dt = 1.0 / spec.control_hz
    cos_tilt = math.cos(math.radians(spec.success.tilt_deg))
    t_level = math.nan + zero
    sign0 = None
    flips = zero
    z_max = -math.inf + zero
    valid = (zero == 0.0)
    sq = [zero, zero, zero]
    peak = zero
    n_metric = 0
    saturated = zero
    for k in range(spec.steps):
        t = k * dt
        pos, vel, q, w = fleet.pos_ned_m, fleet.vel_ned_m_s, fleet.q_wxyz, fleet.omega_frd_rad_s
        # -- judge the true state ------------------------------------------------------
        level = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]) > cos_tilt
        t_level = ew.where(level & ew.not_(t_level == t_level), t, t_level)
        z_max = ew.maximum(z_max, pos[2])
        if q_r is not None:
            e0 = qm.multiply(qm.conjugate(q_r), q)[0]
            sign = ew.sign_nonnegative(e0)
            if sign0 is None:
                sign0 = sign
            flips = flips + ((sign != sign0) & (abs(e0) > 1e-9))
            sign0 = ew.where(abs(e0) > 1e-9, sign, sign0)
        # -- measure ------------------------------------------------------------------
        if estimate is not None:
            pos, vel, q = estimate.apply(0.0 if k == 0 else dt, _vec(noise.at(k, "estimator"),
                                                                     scalar), pos, vel, q)
        z = _vec(noise.at(k, "sensor"), scalar)
        if z is not None:
            pos = tuple(pos[i] + sn.position_noise_m * z[i] for i in range(3))
            vel = tuple(vel[i] + sn.velocity_noise_m_s * z[3 + i] for i in range(3))
            w = tuple(w[i] + sn.gyro_noise_rad_s * z[6 + i] for i in range(3))
            a = sn.attitude_noise_rad
            q = qm.multiply(q, qm.exp_map((a * z[9], a * z[10], a * z[11]), 1.0))
        meas = Measurement(pos, vel, q, w)
        onboard = meas  # the vehicle's own loops fly its estimate without the link's delay
        past.append(meas)
        meas = past[0]
        if mission is not None:
            ref = mission.reference(t, meas)
            if t >= spec.metrics_from_s:
                tp = fleet.pos_ned_m
                e = [tp[i] - ref.pos_ned_m[i] for i in range(3)]
                for i in range(3):
                    sq[i] = sq[i] + e[i] * e[i]
                peak = ew.maximum(peak, ew.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]))
                n_metric += 1
        gust = _vec(noise.at(k, "gust"), scalar)
        if link is None:
            cmd = cascade.update(dt, meas, ref)  # type: ignore[arg-type]
            valid = valid & cmd.valid
            if record is not None:
                record(t, meas, ref, cmd, cascade)  # type: ignore[arg-type]
            fleet.step(dt, cmd.thrust_n, cmd.torque_frd_nm, gust)
        else:
            dt_c = link.sample_dt(k, dt)
            if dt_c is not None:
                cmd = cascade.update(dt_c, meas, ref)  # type: ignore[arg-type]
                valid = valid & cmd.valid
                if record is not None:
                    record(t, meas, ref, cmd, cascade)  # type: ignore[arg-type]
                link.answer(cmd)
            thrust, tau = link.step(dt, onboard)
            fleet.step(dt, thrust, tau, gust)
        saturated = saturated + fleet.saturated
    s = fleet.flat
    finite = ew.isfinite(sum(s))
    valid = valid & finite
    below = z_max > 0.0
    out: dict[str, Any] = {"valid": valid, "below_ground": below,
                           "saturated_frac": saturated / spec.steps,
                           "altitude_lost_m": z_max - pos0[2]}
    if mission is None:
        q = fleet.q_wxyz
        final = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
        out.update(t_level_s=t_level, sign_flips=flips,
                   tilt_final_deg=np.degrees(np.arccos(np.clip(final, -1.0, 1.0))))
        out["success"] = valid & ew.not_(below) & (t_level <= spec.success.within_s)
    else:
        m = max(n_metric, 1)
        rmse = [ew.sqrt(x / m) for x in sq]
        out.update(rmse_x_m=rmse[0], rmse_y_m=rmse[1], rmse_z_m=rmse[2],
                   rmse_m=ew.sqrt((sq[0] + sq[1] + sq[2]) / m), peak_error_m=peak)
        out["success"] = valid & ew.not_(below) & (peak <= spec.success.max_error_m)
    return {k: np.broadcast_to(np.asarray(x), (cases.n,)).copy() for k, x in out.items()}
