"""PX4 v1.16's multicopter rate loop: the gyro filters, the rate PID and the allocator's
torque normalization, as the simulated flight stack's inner loop (docs/px4-compat.md §12).

Written from a reading of PX4's sources (no code copied); the files, and what each gives:

- `src/modules/sensors/vehicle_angular_velocity/VehicleAngularVelocity.cpp`: the rate the
  controller sees is the gyro through a 2nd-order Butterworth low-pass at IMU_GYRO_CUTOFF
  (40 Hz; `LowPassFilter2p`, bilinear with pre-warping); the angular acceleration for the
  D term is the raw gyro's difference per sample through a 1st-order low-pass at
  IMU_DGYRO_CUTOFF (30 Hz; `AlphaFilter`).
- `src/lib/rate_control/rate_control.cpp` (RateControl::update, updateIntegral):
      u = P e + i - D dw/dt + FF w_sp,        e = w_sp - w
  the integral i += f(e) I e dt with f(e) = max(0, 1 - (e / 400 deg/s)^2), not while
  landed, clamped to +-MC_*_INT_LIM, and not grown in the direction in which the allocator
  reported the axis saturated (control_allocator_status.unallocated_torque).
- `src/modules/mc_rate_control/MulticopterRateControl.cpp`: P, I, D are each multiplied by
  MC_*RATE_K (the parallel form for K = 1); the yaw torque goes through a 1st-order
  low-pass at MC_YAW_TQ_CUTOFF (2 Hz). That low-pass is what makes PX4's yaw slow: it
  accounts for most of the 0.15 s delay and the low damping identified on real PX4 SIH.
- `src/modules/control_allocator/ControlAllocation/ControlAllocationPseudoInverse.cpp`
  (updateControlAllocationMatrixScale): the controller's output is a normalized torque,
  and the allocator scales its pseudo-inverse so that for roll and pitch the column norm is
  sqrt(n / 2) (n = 4 rotors: a unit roll torque moves each rotor by 1/sqrt(2) of its range)
  and for yaw the largest entry is 1 (a unit yaw torque moves each rotor by its full range).
  With the vehicle's `torque_max_nm` defined as the torque of all four rotors moved by half
  their range (configs/*.toml, docs/design.md §1), a unit of PX4's normalized torque is
  therefore sqrt(2) torque_max_nm in roll and pitch and 2 torque_max_nm in yaw:
  `PX4_TORQUE_SCALE`. On PX4's SIH quadrotor that is 2.83 N m and 0.4 N m
  (simulator_sih/sih.cpp: roll torque = SIH_L_ROLL SIH_T_MAX (-u0 + u1 + u2 - u3), and a
  unit roll torque moves the four u_i by 1/sqrt(2): 0.2 m x 5 N x 4 / sqrt(2)).

The loop runs once per control tick (200 Hz here; PX4 SIH in lockstep also steps its
sensors at 200 Hz: min(IMU_GYRO_RATEMAX, IMU_INTEGRATION_RATE)).

One vehicle or many (docs/design.md §14): rates and torques are tuples of floats or of numpy
arrays of shape (N,); the filters' states, the integral and the allocator's saturation
flags are then arrays too (the clamps and the saturation gating element-wise selects), while
the gains, the filter coefficients and `integrate` are shared by the batch.
"""

from __future__ import annotations

import math

from sim_vehicle.vehicle import Mixer
from ude_offboard.control import elementwise as ew
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.vec import ZERO3, Vec3

# Normalized torque -> N m, per axis, in units of the vehicle's torque_max_nm (module
# docstring: PX4's allocation normalization for a four-rotor X).
PX4_TORQUE_SCALE: Vec3 = (math.sqrt(2.0), math.sqrt(2.0), 2.0)
I_FACTOR_RATE_RAD_S = math.radians(400.0)  # rate_control.cpp's i_factor scale


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class LowPass2p:
    """PX4's `LowPassFilter2p`: 2nd-order Butterworth, bilinear transform with pre-warping,
    direct form II; disabled (pass-through) for a cutoff <= 0 or at/above Nyquist."""

    def __init__(self) -> None:
        self._b = (1.0, 0.0, 0.0)
        self._a = (0.0, 0.0)
        self._on = False
        self._d1 = self._d2 = 0.0
        self._fresh = True

    def set_cutoff(self, sample_hz: float, cutoff_hz: float) -> None:
        if cutoff_hz <= 0.0 or cutoff_hz >= 0.5 * sample_hz:
            self._on = False
            return
        ohm = math.tan(math.pi * cutoff_hz / sample_hz)
        k = 2.0 * math.cos(math.pi / 4.0) * ohm
        c = 1.0 + k + ohm * ohm
        b0 = ohm * ohm / c
        self._b = (b0, 2.0 * b0, b0)
        self._a = (2.0 * (ohm * ohm - 1.0) / c, (1.0 - k + ohm * ohm) / c)
        self._on = True

    def reset(self) -> None:
        self._fresh = True

    def apply(self, x: float) -> float:
        if not self._on:
            return x
        b0, b1, b2 = self._b
        a1, a2 = self._a
        if self._fresh:  # start at steady state on the first sample (PX4's reset(sample))
            self._d1 = self._d2 = x / (b0 + b1 + b2)
            self._fresh = False
        d0 = x - self._d1 * a1 - self._d2 * a2
        y = d0 * b0 + self._d1 * b1 + self._d2 * b2
        self._d2, self._d1 = self._d1, d0
        return y


def alpha(dt_s: float, cutoff_hz: float) -> float:
    """PX4's `AlphaFilter` gain for a cutoff: dt / (dt + 1 / (2 pi fc)); 1 (off) for fc <= 0."""
    if cutoff_hz <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


class Px4RateControl:
    """mc_rate_control + rate_control.cpp + the allocator's scale: body rates (rad/s) in,
    body torque (N m) out. Parameters by PX4 name through `configure`; no code defaults."""

    def __init__(self, vehicle: VehicleParams) -> None:
        tm = vehicle.torque_max_nm
        self.torque_unit_nm: Vec3 = (tm[0] * PX4_TORQUE_SCALE[0], tm[1] * PX4_TORQUE_SCALE[1],
                                     tm[2] * PX4_TORQUE_SCALE[2])
        self._mixer = Mixer(vehicle)  # stands in for control_allocator's status feedback
        self.p: Vec3 = ZERO3
        self.i: Vec3 = ZERO3
        self.d: Vec3 = ZERO3
        self.ff: Vec3 = ZERO3
        self.int_lim: Vec3 = ZERO3
        self.yaw_cutoff_hz = 0.0
        self.gyro_cutoff_hz = 0.0
        self.dgyro_cutoff_hz = 0.0
        self._gyro_lp = (LowPass2p(), LowPass2p(), LowPass2p())
        self._lp_rate_hz = 0.0
        self.reset()

    def configure(self, p: dict[str, float]) -> None:
        k = (p["MC_ROLLRATE_K"], p["MC_PITCHRATE_K"], p["MC_YAWRATE_K"])
        axes = ("ROLLRATE", "PITCHRATE", "YAWRATE")
        self.p = tuple(k[i] * p[f"MC_{a}_P"] for i, a in enumerate(axes))  # type: ignore[assignment]
        self.i = tuple(k[i] * p[f"MC_{a}_I"] for i, a in enumerate(axes))  # type: ignore[assignment]
        self.d = tuple(k[i] * p[f"MC_{a}_D"] for i, a in enumerate(axes))  # type: ignore[assignment]
        self.ff = (p["MC_ROLLRATE_FF"], p["MC_PITCHRATE_FF"], p["MC_YAWRATE_FF"])
        self.int_lim = (p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"])
        self.yaw_cutoff_hz = p["MC_YAW_TQ_CUTOFF"]
        self.gyro_cutoff_hz = p["IMU_GYRO_CUTOFF"]
        self.dgyro_cutoff_hz = p["IMU_DGYRO_CUTOFF"]
        self._lp_rate_hz = 0.0  # re-derive the filter coefficients at the next step

    def reset(self) -> None:
        """Disarmed / on the ground before take-off: integrals, filters and the allocator
        status start again (MulticopterRateControl resets the integral when disarmed)."""
        self.integral: Vec3 = ZERO3
        self._yaw_out = 0.0
        self._yaw_fresh = True
        self._prev_raw: Vec3 | None = None
        self._accel: Vec3 = ZERO3
        self._sat_pos = (False, False, False)
        self._sat_neg = (False, False, False)
        for f in self._gyro_lp:
            f.reset()
        self.rates_filtered: Vec3 = ZERO3
        self.normalized: Vec3 = ZERO3  # the last torque setpoint, PX4's vehicle_torque_setpoint

    def _filters(self, dt_s: float, omega: Vec3) -> tuple[Vec3, Vec3]:
        """The rate and the angular acceleration the controller sees (VehicleAngularVelocity)."""
        fs = 1.0 / dt_s
        if abs(fs - self._lp_rate_hz) > 1e-6 * fs:
            for f in self._gyro_lp:
                f.set_cutoff(fs, self.gyro_cutoff_hz)
            self._lp_rate_hz = fs
        prev = self._prev_raw
        self._prev_raw = omega
        a = alpha(dt_s, self.dgyro_cutoff_hz)
        if prev is None:
            acc = ZERO3
        else:
            raw = ((omega[0] - prev[0]) * fs, (omega[1] - prev[1]) * fs, (omega[2] - prev[2]) * fs)
            acc0 = self._accel
            acc = (acc0[0] + a * (raw[0] - acc0[0]), acc0[1] + a * (raw[1] - acc0[1]),
                   acc0[2] + a * (raw[2] - acc0[2]))
        self._accel = acc
        lp = self._gyro_lp
        rates = (lp[0].apply(omega[0]), lp[1].apply(omega[1]), lp[2].apply(omega[2]))
        self.rates_filtered = rates
        return rates, acc

    def update(self, dt_s: float, omega: Vec3, rate_sp: Vec3, integrate: bool,
               thrust_n: float) -> Vec3:
        """One rate-control step: the torque (N m) for body rates `omega` (gyro, FRD) to
        follow `rate_sp`; `integrate` False while landed; `thrust_n` is the collective the
        allocator receives with it (for its saturation feedback to the next step)."""
        if not dt_s > 0.0:
            return self._torque(self.normalized, thrust_n)
        w, dw = self._filters(dt_s, omega)
        out = [0.0, 0.0, 0.0]
        ii = list(self.integral)
        for k in range(3):
            e = rate_sp[k] - w[k]
            out[k] = self.p[k] * e + ii[k] - self.d[k] * dw[k] + self.ff[k] * rate_sp[k]
            if integrate:
                e = ew.where(self._sat_pos[k], ew.minimum(e, 0.0), e)
                e = ew.where(self._sat_neg[k], ew.maximum(e, 0.0), e)
                f = e / I_FACTOR_RATE_RAD_S
                f = ew.maximum(0.0, 1.0 - f * f)
                v = ii[k] + f * self.i[k] * e * dt_s
                ii[k] = ew.where(ew.isfinite(v), ew.clip(v, -self.int_lim[k], self.int_lim[k]),
                                 ii[k])
        self.integral = (ii[0], ii[1], ii[2])
        # Yaw torque low-pass (MC_YAW_TQ_CUTOFF), applied after the PID as PX4 does.
        if self._yaw_fresh:
            self._yaw_out = out[2]
            self._yaw_fresh = False
        else:
            self._yaw_out += alpha(dt_s, self.yaw_cutoff_hz) * (out[2] - self._yaw_out)
        u = (ew.clip(out[0], -1.0, 1.0), ew.clip(out[1], -1.0, 1.0),
             ew.clip(self._yaw_out, -1.0, 1.0))
        self.normalized = u
        return self._torque(u, thrust_n)

    def _torque(self, u: Vec3, thrust_n: float) -> Vec3:
        s = self.torque_unit_nm
        tau = (u[0] * s[0], u[1] * s[1], u[2] * s[2])
        # The allocator's status for the next step: the torque the rotors cannot give, by
        # sign (ControlAllocator publishes unallocated_torque = setpoint - allocated).
        rotors, sat = self._mixer.mix(thrust_n, tau)
        any_sat = sat.roll_pitch | sat.thrust | sat.yaw | sat.rotor
        if ew.any_(any_sat):
            _, got = self._mixer.unmix(rotors)
            miss = (tau[0] - got[0], tau[1] - got[1], tau[2] - got[2])
            eps = (1e-6 * s[0], 1e-6 * s[1], 1e-6 * s[2])
            # any_sat & ...: a batch's unsaturated vehicles report nothing (as the branch)
            self._sat_pos = tuple(any_sat & (miss[i] > eps[i]) for i in range(3))  # type: ignore[assignment]
            self._sat_neg = tuple(any_sat & (miss[i] < -eps[i]) for i in range(3))  # type: ignore[assignment]
        else:
            self._sat_pos = self._sat_neg = (False, False, False)
        return tau
