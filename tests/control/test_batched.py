"""One implementation, two forms: N = 64 random vehicles flown as one batch (numpy arrays of
shape (N,)) and one at a time (floats) through the same Cascade and the same plant
(sim_vehicle.fleet) agree to 1e-9, for both controllers, in attitude-only recovery (large
angles, saturated torques and rotors, the hybrid's jumps) and in Lissajous tracking under
every uncertainty of a campaign (docs/design.md §14)."""

import numpy as np
import pytest

from ude_offboard.campaign.batch import fly_cases
from ude_offboard.campaign.cases import draw_cases
from ude_offboard.campaign.spec import spec_from_dict
from ude_offboard.config import bundled_params
from ude_offboard.control import Cascade, Measurement, Reference

N = 64

RECOVERY = {"campaign": {"name": "batched_recovery", "cases": N, "seed": 11, "duration_s": 1.5,
                         "mode": "recovery", "physics_hz": 400.0},
            "initial": {"attitude": "uniform", "body_rate_max_rad_s": 10.0},
            "uncertainty": {"mass_rel": 0.2, "inertia_rel": 0.2, "com_offset_max_m": 0.01,
                            "motor_time_constant_s": [0.005, 0.02],
                            "thrust_scale": [0.95, 1.05]}}
TRACKING = {"campaign": {"name": "batched_tracking", "cases": N, "seed": 12, "duration_s": 1.5,
                         "mode": "lissajous", "physics_hz": 400.0},
            "uncertainty": {"mass_rel": 0.2, "inertia_rel": 0.2, "com_offset_max_m": 0.01},
            "wind": {"mean_max_m_s": 2.0, "gust_std_m_s": [0.3, 0.3, 0.1],
                     "drag_linear_n_s_m": 0.008, "drag_quadratic_n_s2_m2": 0.006},
            "disturbance": {"force_max_n": 0.02, "torque_max_nm": 0.001,
                            "step_torque_max_nm": 0.002, "step_time_s": 0.7},
            "sensors": {"position_noise_m": 0.005, "velocity_noise_m_s": 0.01,
                        "gyro_noise_rad_s": 0.005, "attitude_noise_rad": 0.002}}


@pytest.mark.parametrize("doc", [RECOVERY, TRACKING], ids=["recovery", "tracking"])
@pytest.mark.parametrize("controller", ["ude", "hybrid"])
def test_batch_equals_one_at_a_time(doc, controller):
    spec = spec_from_dict(doc)
    params = bundled_params(controller=controller)
    cases = draw_cases(spec, params.vehicle, 0, N)
    batch = fly_cases(spec, params, cases)
    assert set(np.unique(batch["valid"])) == {True}
    for i in range(N):
        one = fly_cases(spec, params, cases.scalar(i), scalar=True)
        for key, column in batch.items():
            assert np.isclose(column[i], one[key][0], rtol=1e-9, atol=1e-9, equal_nan=True), \
                (controller, i, key, column[i], one[key][0])
    if spec.mode == "recovery":  # the batch went through the limits and branches
        assert np.nanmax(batch["t_level_s"]) > 0.2 and batch["saturated_frac"].max() > 0.0


def test_one_step_of_the_cascade_is_the_same_in_both_forms():
    """The command and the whole CascadeState of a batch are the floats' per element."""
    rng = np.random.default_rng(3)
    params = bundled_params()
    q = rng.standard_normal((4, N))
    q /= np.linalg.norm(q, axis=0)
    meas = Measurement(pos_ned_m=tuple(rng.normal(0, 0.3, (3, N))),
                       vel_ned_m_s=tuple(rng.normal(0, 0.5, (3, N))), q_wxyz=tuple(q),
                       omega_frd_rad_s=tuple(rng.normal(0, 3.0, (3, N))))
    ref = Reference(pos_ned_m=(0.0, 0.0, -1.0))
    batch = Cascade(params)
    cmds = [batch.update(0.005, meas, ref) for _ in range(3)]
    for i in range(N):
        one = Cascade(params)
        m = Measurement(*(tuple(float(c[i]) for c in getattr(meas, f)) for f in
                          ("pos_ned_m", "vel_ned_m_s", "q_wxyz", "omega_frd_rad_s")))
        for cmd in cmds:
            c1 = one.update(0.005, m, ref)
            assert c1.valid == bool(cmd.valid[i])
            assert c1.thrust_n == pytest.approx(cmd.thrust_n[i], rel=1e-12, abs=1e-15)
            for a, b in ((c1.torque_frd_nm, cmd.torque_frd_nm), (c1.q_m_wxyz, cmd.q_m_wxyz)):
                assert a == pytest.approx(tuple(x[i] for x in b), rel=1e-12, abs=1e-15)
