"""Cascade: modes, invalid input handling, state snapshot, controller selection."""

import json
import math

import pytest

from ude_offboard.config import bundled_params
from ude_offboard.control import Cascade, Measurement, Reference
from ude_offboard.control import quaternion as qm

NAN = float("nan")


def fresh():
    return Cascade(bundled_params())


def test_first_step_hover():
    c = fresh()
    cmd = c.update(0.005, Measurement(pos_ned_m=(0, 0, -1)), Reference(pos_ned_m=(0, 0, -1)))
    assert cmd.valid and cmd.thrust_n == pytest.approx(0.063 * 9.81)
    assert cmd.torque_frd_nm == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert cmd.q_m_wxyz == pytest.approx(qm.IDENTITY)


@pytest.mark.parametrize("meas, ref, dt", [
    (Measurement(pos_ned_m=(NAN, 0, 0)), Reference(), 0.005),
    (Measurement(q_wxyz=(1, 0, math.inf, 0)), Reference(), 0.005),
    (Measurement(q_wxyz=(0, 0, 0, 0)), Reference(), 0.005),
    (Measurement(), Reference(vel_ned_m_s=(0, NAN, 0)), 0.005),
    (Measurement(), Reference(yaw_rad=math.inf), 0.005),
    (Measurement(), Reference(attitude_wxyz=(NAN, 0, 0, 0)), 0.005),
    (Measurement(), Reference(attitude_wxyz=(0, 0, 0, 0)), 0.005),
    (Measurement(), Reference(attitude_wxyz=(1, 0, 0, 0), thrust_n=NAN), 0.005),
    (Measurement(), Reference(), 0.0),
    (Measurement(), Reference(), -0.005),
    (Measurement(), Reference(), NAN),
    (Measurement(), Reference(), math.inf),
    (Measurement(), Reference(), "x"),
])
def test_invalid_inputs_never_raise_and_hold_state(meas, ref, dt):
    c = fresh()
    good = c.update(0.005, Measurement(pos_ned_m=(0, 0, -1)), Reference(pos_ned_m=(0, 0, -0.9)))
    before = c.state
    cmd = c.update(dt, meas, ref)
    assert not cmd.valid and "invalid" in cmd.saturated
    assert cmd.thrust_n == good.thrust_n and cmd.torque_frd_nm == good.torque_frd_nm
    after = c.state
    assert not after.valid and after.reason
    assert after.q_m_wxyz == before.q_m_wxyz and after.d_xi_hat_ned_n == before.d_xi_hat_ned_n
    assert c.update(0.005, Measurement(pos_ned_m=(0, 0, -1)), Reference()).valid


def test_long_dt_is_clamped():
    c = fresh()
    c.update(0.005, Measurement(), Reference())
    cmd = c.update(5.0, Measurement(), Reference())
    assert cmd.valid and "dt_clamped" in cmd.saturated and c.state.dt_clamped


def test_state_snapshot_is_json_and_complete():
    c = fresh()
    c.update(0.005, Measurement(pos_ned_m=(0.1, 0, -1)), Reference(pos_ned_m=(0, 0, -1)))
    d = c.state.as_dict()
    json.dumps(d)
    for key in ("pos_err_ned_m", "vel_err_ned_m_s", "d_xi_hat_ned_n", "d_q_hat_frd_nm", "q_r_wxyz",
                "q_m_wxyz", "omega_m_frd_rad_s", "thrust_n", "torque_frd_nm", "tilt_limited",
                "thrust_limited", "torque_saturated", "mode", "controller", "valid"):
        assert key in d
    assert d["pos_err_ned_m"] == pytest.approx([-0.1, 0.0, 0.0])
    assert d["mode"] == "position" and d["valid"] is True


def test_attitude_only_mode_bypasses_position_and_restarts_the_reference_model():
    c = fresh()
    q_meas = qm.from_euler_zyx(2.0, 0.5, -1.0)
    w = (3.0, -2.0, 1.0)
    cmd = c.update(0.005, Measurement(q_wxyz=q_meas, omega_frd_rad_s=w),
                   Reference(attitude_wxyz=qm.IDENTITY))
    assert cmd.valid and c.state.mode == "attitude"
    assert cmd.thrust_n == pytest.approx(0.063 * 9.81)  # thrust_n None -> m g
    assert cmd.q_m_wxyz == pytest.approx(q_meas) and cmd.omega_m_frd_rad_s == w
    cmd = c.update(0.005, Measurement(q_wxyz=q_meas, omega_frd_rad_s=w),
                   Reference(attitude_wxyz=qm.IDENTITY, thrust_n=5.0))
    assert cmd.thrust_n == c.params.position.thrust_max_n and "thrust" in cmd.saturated
    # back to position mode, then attitude-only again: the reference model restarts
    c.update(0.005, Measurement(), Reference())
    q2 = qm.from_euler_zyx(-0.3, 0.2, 0.1)
    cmd = c.update(0.005, Measurement(q_wxyz=q2), Reference(attitude_wxyz=qm.IDENTITY))
    assert cmd.q_m_wxyz == pytest.approx(q2)


def test_torque_saturation_is_reported():
    c = fresh()
    q = qm.from_axis_angle((1.0, 0.0, 0.0), 2.5)
    c.update(0.005, Measurement(q_wxyz=q), Reference(attitude_wxyz=qm.IDENTITY))
    cmd = None
    for _ in range(20):
        cmd = c.update(0.005, Measurement(q_wxyz=q), Reference(attitude_wxyz=qm.IDENTITY))
    assert "torque_x" in cmd.saturated and c.state.torque_saturated[0]
    assert abs(cmd.torque_frd_nm[0]) == pytest.approx(c.params.vehicle.torque_max_nm[0])


def test_hybrid_controller_is_wired():
    from ude_offboard.control.hybrid import HybridAttitude, HybridPosition

    p = bundled_params(controller="hybrid")
    c = Cascade(p)
    assert isinstance(c.hybrid_position, HybridPosition)
    assert isinstance(c.hybrid_attitude, HybridAttitude)
    cmd = c.update(0.005, Measurement(pos_ned_m=(0, 0, -1)), Reference(pos_ned_m=(0, 0, -1)))
    assert cmd.valid and cmd.thrust_n == pytest.approx(0.063 * 9.81)
    s = c.state.as_dict()
    json.dumps(s)
    assert s["controller"] == "hybrid" and s["hybrid_h"] in (1.0, -1.0)


def test_absurd_and_wrong_inputs_never_raise():
    c = fresh()
    huge = Measurement(pos_ned_m=(1e308, -1e308, 1e308), vel_ned_m_s=(1e308, 1e308, 1e308))
    cmd = c.update(0.005, huge, Reference())
    assert not cmd.valid
    assert c.update(0.005, Measurement(), Reference()).valid  # recovers on good data
    assert not c.update(0.005, None, Reference()).valid  # type: ignore[arg-type]
    assert not c.update(0.005, Measurement(), "level").valid  # type: ignore[arg-type]
