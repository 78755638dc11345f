"""A fleet: N simulated vehicles advanced together, the plant of a campaign (docs/design.md §14).

Every number of a vehicle is a float (one vehicle) or an array of shape (N,) (a batch); the
equations are those of the single plant, called on arrays: the rigid body (1)-(4) and RK4 of
`dynamics`, the mixer with its saturation priority and the motor lag of `vehicle`, the drag
and the Gauss-Markov gusts of `disturbances`, the thrust's torque about a shifted centre of
mass of `disturbances.MassProperties`. What the controller does not know, per vehicle: mass,
inertia, CoM offset, motor time constant, a thrust scale (the rotors give `thrust_scale` x
what the mixer asked), wind (mean and gusts), a constant force and torque and a torque step.

Differences from `plant.Plant`, chosen for speed over N vehicles: no ground contact (the
campaign counts a vehicle below z = 0 as failed), the gusts advance once per control period
(their correlation time, about 1 s, is 200 periods) from standard normals the caller draws
from each vehicle's own stream, and no sensor model (the campaign adds its noise).

`px4_stack` gives the onboard loops a campaign's `output = "attitude"` flies the fleet
through: PX4 v1.16's attitude and rate loops, which run on arrays as on floats.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim_vehicle.autopilot_params import LOOPS_PX4, loops_of, px4_loop_specs
from sim_vehicle.disturbances import MassProperties, drag_force, gust_coefficients, gust_step
from sim_vehicle.dynamics import Flat, diag, make_derivative, rk4_flat
from sim_vehicle.px4_attitude import Px4AttitudeStack
from sim_vehicle.vehicle import Mixer, motor_lag_factor, motor_lag_step
from ude_offboard.control import quaternion as qm
from ude_offboard.control.elementwise import Real
from ude_offboard.control.params import VehicleParams
from ude_offboard.control.vec import ZERO3, Vec3
from ude_offboard.errors import ConfigError


@dataclass(frozen=True)
class TrueVehicles:
    """The vehicles as they are (floats, or arrays of shape (N,) per entry)."""

    mass_kg: Real
    inertia_kg_m2: Vec3  # diagonal, FRD
    com_offset_frd_m: Vec3 = ZERO3
    motor_time_constant_s: Real = 0.0
    thrust_scale: Real = 1.0
    drag_linear_n_s_m: Real = 0.0
    drag_quadratic_n_s2_m2: Real = 0.0
    wind_mean_ned_m_s: Vec3 = ZERO3
    gust_std_m_s: Vec3 = ZERO3
    gust_time_constant_s: float = 1.0
    force_ned_n: Vec3 = ZERO3  # constant d_xi
    torque_frd_nm: Vec3 = ZERO3  # constant d_q
    step_torque_frd_nm: Vec3 = ZERO3  # d_q added from step_time_s on
    step_time_s: float = float("inf")


class Fleet:
    """`step(dt_s, thrust_n, torque_frd_nm)` advances every vehicle one control period."""

    def __init__(self, nominal: VehicleParams, true: TrueVehicles, pos_ned_m: Vec3,
                 vel_ned_m_s: Vec3, q_wxyz: qm.Quat, omega_frd_rad_s: Vec3,
                 physics_dt_s: float = 0.001) -> None:
        self.true = true
        self.mixer = Mixer(nominal)  # the rotor limits are the airframe's own
        g = nominal.gravity_m_s2
        self.deriv = make_derivative(true.mass_kg, diag(true.inertia_kg_m2), g)
        self.mass = MassProperties(true.mass_kg, diag(true.inertia_kg_m2),
                                   true.com_offset_frd_m)
        q = qm.normalize(q_wxyz)
        self.flat: Flat = (*pos_ned_m, *vel_ned_m_s, *q, *omega_frd_rad_s)  # type: ignore[assignment]
        hover = 0.25 * true.mass_kg * g / true.thrust_scale  # in the air at hover
        self.rotors = (hover, hover, hover, hover)
        self.physics_dt_s = physics_dt_s
        self.gust: Vec3 = ZERO3
        self.t_s = 0.0
        self.thrust_n: Real = 4.0 * hover * true.thrust_scale
        self.saturated: Real = False  # the mixer's priority acted this period

    def start_gusts(self, normals: Vec3) -> None:
        """The gusts' stationary start: sigma times a standard normal per axis."""
        s = self.true.gust_std_m_s
        self.gust = (s[0] * normals[0], s[1] * normals[1], s[2] * normals[2])

    def wind_ned_m_s(self) -> Vec3:
        m, g = self.true.wind_mean_ned_m_s, self.gust
        return (m[0] + g[0], m[1] + g[1], m[2] + g[2])

    def step(self, dt_s: float, thrust_n: Real, torque_frd_nm: Vec3,
             gust_normals: Vec3 | None = None) -> None:
        tv = self.true
        cmd, sat = self.mixer.mix(thrust_n, torque_frd_nm)
        self.saturated = sat.roll_pitch | sat.thrust | sat.yaw
        n = max(1, round(dt_s / self.physics_dt_s))
        h = dt_s / n
        lag = motor_lag_factor(h, tv.motor_time_constant_s)
        wind = self.wind_ned_m_s()
        f_const, t_const = tv.force_ned_n, tv.torque_frd_nm
        rotors, flat, deriv, scale = self.rotors, self.flat, self.deriv, tv.thrust_scale
        thrust = self.thrust_n
        for i in range(n):
            t = self.t_s + i * h
            rotors = motor_lag_step(rotors, cmd, lag)
            thrust, tau = self.mixer.unmix((scale * rotors[0], scale * rotors[1],
                                            scale * rotors[2], scale * rotors[3]))
            drag = drag_force(tv, (flat[3], flat[4], flat[5]), wind)
            com = self.mass.thrust_torque(thrust)
            step = 1.0 if t >= tv.step_time_s else 0.0
            st = tv.step_torque_frd_nm
            flat = rk4_flat(deriv, flat, h, thrust, drag[0] + f_const[0], drag[1] + f_const[1],
                            drag[2] + f_const[2],
                            tau[0] + com[0] + t_const[0] + step * st[0],
                            tau[1] + com[1] + t_const[1] + step * st[1],
                            tau[2] + com[2] + t_const[2] + step * st[2])
        self.rotors, self.flat, self.thrust_n = rotors, flat, thrust
        self.t_s += dt_s
        if gust_normals is not None:
            a, b = gust_coefficients(dt_s, tv.gust_time_constant_s)
            self.gust = gust_step(self.gust, tv.gust_std_m_s, a, b, gust_normals)

    @property
    def pos_ned_m(self) -> Vec3:
        s = self.flat
        return (s[0], s[1], s[2])

    @property
    def vel_ned_m_s(self) -> Vec3:
        s = self.flat
        return (s[3], s[4], s[5])

    @property
    def q_wxyz(self) -> qm.Quat:
        s = self.flat
        return (s[6], s[7], s[8], s[9])

    @property
    def omega_frd_rad_s(self) -> Vec3:
        s = self.flat
        return (s[10], s[11], s[12])


def px4_stack(nominal: VehicleParams) -> Px4AttitudeStack:
    """PX4 v1.16's attitude and rate loops with their default parameters, as the autopilot
    flies them on `nominal` (autopilot_params.px4_loop_specs); they fly a batch as they fly
    one vehicle (px4_attitude.py, px4_rate.py). ConfigError for a vehicle that flies loops
    of its own (the Mambo: autopilot_params.OWN_LOOPS)."""
    if loops_of(nominal) != LOOPS_PX4:
        raise ConfigError("campaign.output", "'actuator' for this vehicle (it flies its own "
                          "onboard loops, not PX4's)", nominal.name)
    params = {k: float(s.default) for k, s in px4_loop_specs(nominal).items()}
    return Px4AttitudeStack(nominal, params)
