"""Fly a set of cases: one vehicle (floats) or a shard of them (arrays) through the same
Cascade and the same plant (sim_vehicle.fleet), and judge every case (docs/design.md §14).

The one module of the campaign that imports sim_vehicle (tests/test_layers.py): a campaign
flies the plant's equations in-process, without the MAVLink loop.

Per control period dt = 1 / control_hz, in this order: the measurement is the true state
plus the case's sensor noise; the reference is the recovery attitude (attitude-only flight,
thrust m g of the nominal vehicle) or the mission's; the cascade's command then holds over
the plant's physics sub-steps. The judgement uses the true state at each measurement:
- time to level: the first control time with tilt < success.tilt_deg (NaN: never);
- sign flips: changes of sign of the scalar part of q_r* (x) q (|.| > 1e-9), the quaternion
  error's hemisphere: a start at rest that rotates the short way has none (no unwinding);
- position RMSE per axis and the peak error norm from metrics_from_s on;
- below ground: z > 0 (NED) at any time; valid: every command valid and every state finite.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from sim_vehicle.fleet import Fleet, TrueVehicles
from ude_offboard.campaign.cases import Cases, NoiseStreams
from ude_offboard.campaign.spec import CampaignSpec
from ude_offboard.control import elementwise as ew
from ude_offboard.control import quaternion as qm
from ude_offboard.control.cascade import Cascade
from ude_offboard.control.missions import Hover, Lissajous
from ude_offboard.control.params import ControllerParams
from ude_offboard.control.types import Command, Measurement, Reference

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
    noise = NoiseStreams(spec, cases.first, cases.n, gusty, sn.any)
    g0 = noise.start_gusts()
    if g0 is not None:
        fleet.start_gusts(_vec(np.array(g0), scalar))
    cascade = Cascade(params)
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
        z = _vec(noise.at(k, "sensor"), scalar)
        if z is not None:
            pos = tuple(pos[i] + sn.position_noise_m * z[i] for i in range(3))
            vel = tuple(vel[i] + sn.velocity_noise_m_s * z[3 + i] for i in range(3))
            w = tuple(w[i] + sn.gyro_noise_rad_s * z[6 + i] for i in range(3))
            a = sn.attitude_noise_rad
            q = qm.multiply(q, qm.exp_map((a * z[9], a * z[10], a * z[11]), 1.0))
        meas = Measurement(pos, vel, q, w)
        if mission is not None:
            ref = mission.reference(t, meas)
            if t >= spec.metrics_from_s:
                tp = fleet.pos_ned_m
                e = [tp[i] - ref.pos_ned_m[i] for i in range(3)]
                for i in range(3):
                    sq[i] = sq[i] + e[i] * e[i]
                peak = ew.maximum(peak, ew.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]))
                n_metric += 1
        cmd = cascade.update(dt, meas, ref)  # type: ignore[arg-type]
        valid = valid & cmd.valid
        if record is not None:
            record(t, meas, ref, cmd, cascade)  # type: ignore[arg-type]
        fleet.step(dt, cmd.thrust_n, cmd.torque_frd_nm, _vec(noise.at(k, "gust"), scalar))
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
