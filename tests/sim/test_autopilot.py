"""The PX4-like autopilot state machine and controllers, in process (no sockets): modes
and custom_mode, arming rules, the offboard entry and loss rules, type_mask semantics,
setpoint rejection, parameters, the attitude loop and the autopilot's own flight modes."""

from __future__ import annotations

import math

import pytest

from sim_vehicle import autopilot as ap
from sim_vehicle import autopilot_params as app
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.plant import Plant
from sim_vehicle.scenario import InitialState, Scenario
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm

V = bundled_params().vehicle
HOVER = V.hover_thrust_n / V.thrust_max_n
DT = 0.005
AIR = Scenario(initial=InitialState(pos_ned_m=(0.0, 0.0, -1.0), motors_at_hover=True))


class Rig:
    """Autopilot + Plant stepped together at the control rate."""

    def __init__(self, scenario: Scenario | None = None, **params: float) -> None:
        self.plant = Plant(V, scenario or Scenario())
        self.ap = Autopilot(V, params)
        if not self.plant.landed and not self.plant.held:
            self.ap.start_in_air()
        self.k = 0
        self.max_descent = 0.0

    @property
    def t(self) -> float:
        return self.k * DT

    def step(self, n: int = 1, setpoint=None) -> None:
        for _ in range(n):
            if setpoint is not None:
                setpoint(self)
            out = self.ap.update(self.t, DT, self.plant.sensors(), self.plant.landed,
                                 self.plant.held)
            self.plant.step(DT, out.thrust_n, out.torque_frd_nm)
            self.max_descent = max(self.max_descent, self.plant.truth.vel_ned_m_s[2])
            self.k += 1

    def hover_sp(self, q=qm.IDENTITY, thrust: float = HOVER) -> None:
        assert self.ap.on_attitude_target(self.t, 7, q, (0.0, 0.0, 0.0), thrust).accepted

    def stream(self, seconds: float, q=qm.IDENTITY, thrust: float = HOVER) -> None:
        self.step(round(seconds / DT), setpoint=lambda r: r.hover_sp(q, thrust))


def test_custom_mode_encoding_matches_px4():
    assert ap.custom_mode(ap.MAIN_OFFBOARD) == 393216
    assert ap.custom_mode(ap.MAIN_AUTO, ap.SUB_LOITER) == 50593792
    assert ap.custom_mode(ap.MAIN_AUTO, ap.SUB_LAND) == (4 << 16) | (6 << 24)
    for (main, sub) in ap.MODE_NAMES:
        assert ap.decode_custom_mode(ap.custom_mode(main, sub)) == (main, sub)


def test_boots_disarmed_in_hold_on_the_ground():
    r = Rig()
    r.step(10)
    assert not r.ap.armed and r.ap.mode_name == "AUTO.LOITER" and r.ap.landed
    assert r.ap.landed_state == ap.LANDED_ON_GROUND


def test_disarm_in_air_refused_unless_forced():
    r = Rig(AIR)
    r.step(20)
    assert r.ap.armed and not r.ap.landed
    assert r.ap.arm(r.t, False) == ap.DENIED
    assert r.ap.armed
    assert r.ap.arm(r.t, False, force=True) == ap.ACCEPTED
    assert not r.ap.armed


def test_offboard_on_ground_accepted_but_arming_needs_the_signal():
    r = Rig()
    r.step(4)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED  # measured on PX4 v1.16
    assert r.ap.mode_name == "OFFBOARD"
    assert r.ap.arm(r.t, True) == ap.TEMPORARILY_REJECTED
    r.hover_sp(thrust=0.0)  # one setpoint is enough (v1.16)
    assert r.ap.arm(r.t, True) == ap.ACCEPTED
    # ... and without more the loss failsafe follows about COM_OF_LOSS_T later.
    r.step(round(1.1 / DT))
    assert r.ap.failsafe


def test_offboard_in_air_needs_a_stream_of_one_second_above_2hz():
    # PX4's documented rule, now the option SIM_OF_STREAM_T > 0 (the default is v1.16's).
    r = Rig(AIR, SIM_OF_STREAM_T=1.0)
    r.step(10)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.TEMPORARILY_REJECTED
    r.stream(0.5)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.TEMPORARILY_REJECTED
    r.stream(0.55)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
    assert r.ap.custom_mode == 393216


def test_offboard_in_air_slow_stream_refused():
    r = Rig(AIR, SIM_OF_STREAM_T=1.0)
    for _ in range(4):  # 1 Hz for 3 s: the signal is present but the stream is < 2 Hz
        r.hover_sp()
        r.step(200)
    r.hover_sp()
    assert r.ap.offboard_signal(r.t)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.TEMPORARILY_REJECTED


def test_offboard_in_air_v116_rule_by_param():
    r = Rig(AIR, SIM_OF_STREAM_T=0.0)
    r.step(4)
    r.hover_sp()
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED


def test_offboard_in_air_default_is_v116_one_setpoint_within_the_loss_time():
    """MAVSDK's set_attitude() then start(): one setpoint, at once, is enough on v1.16; so
    is one 0.9 s old (within COM_OF_LOSS_T); none, or one older than it, is not."""
    r = Rig(AIR)
    assert r.ap.params["SIM_OF_STREAM_T"] == 0.0
    r.step(4)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.TEMPORARILY_REJECTED
    r.hover_sp()
    r.step(round(0.9 / DT))
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
    r2 = Rig(AIR, COM_OBL_RC_ACT=5)
    r2.hover_sp()
    r2.step(round(1.1 / DT))
    assert r2.ap.set_mode(r2.t, ap.MAIN_OFFBOARD, 0) == ap.TEMPORARILY_REJECTED


def _offboard_in_air(**params) -> Rig:
    r = Rig(AIR, **params)
    r.stream(1.05)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
    r.stream(0.5)
    return r


@pytest.mark.parametrize("loss_t", [0.3, 1.0])
@pytest.mark.parametrize("action,mode", [(4, "AUTO.LAND"), (5, "AUTO.LOITER"), (7, None)])
def test_offboard_loss_trips_within_one_period(loss_t, action, mode):
    r = _offboard_in_air(COM_OF_LOSS_T=loss_t, COM_OBL_RC_ACT=action)
    last_sp = r.t
    r.hover_sp()
    tripped = None
    for _ in range(round((loss_t + 0.2) / DT)):
        r.step()
        if r.ap.failsafe or not r.ap.armed:
            tripped = r.ap.t_s
            break
    assert tripped is not None
    assert loss_t < tripped - last_sp <= loss_t + DT + 1e-9
    if mode is None:
        assert not r.ap.armed
    else:
        assert r.ap.mode_name == mode and r.ap.armed


def test_offboard_loss_land_touches_down_gently_and_disarms():
    r = _offboard_in_air()
    r.step(round(1.2 / DT))
    assert r.ap.failsafe and r.ap.mode_name == "AUTO.LAND"
    r.max_descent = 0.0
    for _ in range(round(8.0 / DT)):
        r.step()
        if r.ap.landed:
            break
    assert r.ap.landed
    td = r.plant.touchdown
    assert td is not None and td.speed_m_s < 1.0
    assert r.max_descent < 1.0
    r.step(round(2.1 / DT))
    assert not r.ap.armed  # COM_DISARM_LAND


def test_offboard_resumes_when_setpoints_return():
    r = _offboard_in_air(COM_OBL_RC_ACT=5)
    r.step(round(1.1 / DT))
    assert r.ap.failsafe and r.ap.mode_name == "AUTO.LOITER"
    r.hover_sp()
    r.step()
    assert not r.ap.failsafe and r.ap.mode_name == "OFFBOARD"


def test_mode_change_during_failsafe_clears_it():
    r = _offboard_in_air(COM_OBL_RC_ACT=5)
    r.step(round(1.1 / DT))
    assert r.ap.failsafe
    assert r.ap.set_mode(r.t, ap.MAIN_POSCTL, 0) == ap.ACCEPTED
    r.hover_sp()
    r.step()
    assert r.ap.mode_name == "POSCTL" and not r.ap.failsafe


def test_manual_modes_and_mission_refused_without_rc_or_mission():
    r = Rig()
    for main, sub in ((ap.MAIN_MANUAL, 0), (ap.MAIN_STABILIZED, 0), (ap.MAIN_ACRO, 0),
                      (ap.MAIN_AUTO, ap.SUB_MISSION)):
        assert r.ap.set_mode(0.0, main, sub) == ap.TEMPORARILY_REJECTED
    assert r.ap.set_mode(0.0, 9, 0) == ap.DENIED


# ---- setpoints ---------------------------------------------------------------------------
NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("kw,reason", [
    ({"q": (NAN, 0.0, 0.0, 0.0)}, "non-finite"),
    ({"q": (1.0, INF, 0.0, 0.0)}, "non-finite"),
    ({"q": (1.01, 0.0, 0.0, 0.0)}, "norm"),
    ({"q": (0.0, 0.0, 0.0, 0.0)}, "norm"),
    ({"thrust": NAN}, "non-finite"),
    ({"thrust": 1.2}, "range"),
    ({"thrust": -0.1}, "range"),
    ({"rates": (NAN, 0.0, 0.0), "mask": 0}, "non-finite"),
    ({"mask": 32, "thrust_body": (0.0, 0.0, 0.5)}, "range"),
    ({"mask": 32, "thrust_body": (0.0, NAN, -0.5)}, "non-finite"),
    ({"mask": 128 | 1}, "no attitude"),
])
def test_bad_attitude_setpoints_rejected_and_counted(kw, reason):
    a = Autopilot(V)
    before = (a.sp_q, a.sp_thrust_norm, a.last_sp_t)
    res = a.on_attitude_target(0.0, kw.get("mask", 7), kw.get("q", qm.IDENTITY),
                               kw.get("rates", (0.0, 0.0, 0.0)), kw.get("thrust", 0.5),
                               kw.get("thrust_body"))
    assert not res.accepted and reason in res.reason
    assert a.setpoints_rejected == 1 and a.setpoints_accepted == 0
    assert (a.sp_q, a.sp_thrust_norm, a.last_sp_t) == before


def test_quaternion_norm_tolerance_and_normalization():
    a = Autopilot(V)
    q = (1.0 + 5e-4, 0.0, 0.0, 0.0)
    assert a.on_attitude_target(0.0, 7, q, (0, 0, 0), 0.5).accepted
    assert a.sp_q == (1.0, 0.0, 0.0, 0.0)
    assert not a.on_attitude_target(0.0, 7, (1.002, 0, 0, 0), (0, 0, 0), 0.5).accepted


def test_type_mask_semantics():
    a = Autopilot(V)
    q = qm.from_euler_zyx(0.1, 0.0, 0.0)
    # Attitude has priority; rates are feed-forward (masked ones zero).
    assert a.on_attitude_target(0.0, 4, q, (0.5, -0.5, 9.0), 0.4).accepted
    assert a.sp_kind == "attitude" and a.sp_rates == (0.5, -0.5, 0.0)
    # Ignore attitude, rates flown alone.
    assert a.on_attitude_target(0.0, 128, (NAN,) * 4, (0.1, 0.2, 0.3), 0.4).accepted
    assert a.sp_kind == "rates" and a.sp_rates == (0.1, 0.2, 0.3)
    # Ignore throttle: the previous thrust stays.
    assert a.on_attitude_target(0.0, 7 | 64, q, (0, 0, 0), NAN).accepted
    assert a.sp_thrust_norm == 0.4
    # thrust_body: negative-up normalized z.
    assert a.on_attitude_target(0.0, 7 | 32, q, (0, 0, 0), NAN, (0.0, 0.0, -0.6)).accepted
    assert a.sp_thrust_norm == pytest.approx(0.6)
    # Ignored rates may be NaN (MAVSDK sends them so).
    assert a.on_attitude_target(0.0, 7, q, (NAN, NAN, NAN), 0.5).accepted


def test_actuator_setpoint_applied_directly_in_offboard():
    r = Rig(AIR)
    for _ in range(220):
        assert r.ap.on_actuator_target(r.t, 0, (0.1, -0.2, 0.3, 0.5, 0, 0, 0, 0)).accepted
        r.step()
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
    out = r.ap.update(r.t, DT, r.plant.sensors(), False)
    tm = V.torque_max_nm
    assert out.direct and out.thrust_n == pytest.approx(0.5 * V.thrust_max_n)
    assert out.torque_frd_nm == pytest.approx((0.1 * tm[0], -0.2 * tm[1], 0.3 * tm[2]))
    for bad in ((1.5, 0, 0, 0.5), (0, 0, 0, 1.1), (NAN, 0, 0, 0.5)):
        assert not r.ap.on_actuator_target(r.t, 0, (*bad, 0, 0, 0, 0)).accepted
    assert not r.ap.on_actuator_target(r.t, 1, (0.0,) * 8).accepted


# ---- parameters --------------------------------------------------------------------------
def test_params_set_validate_and_encode():
    a = Autopilot(V)
    assert a.params["COM_OF_LOSS_T"] == 1.0
    assert a.params["MPC_THR_HOVER"] == pytest.approx(HOVER, abs=1e-4)
    assert a.set_param("COM_OF_LOSS_T", 0.5) and a.params["COM_OF_LOSS_T"] == 0.5
    assert not a.set_param("COM_OF_LOSS_T", NAN)
    assert not a.set_param("COM_OBL_RC_ACT", 3)  # Return: not implemented, refused
    assert not a.set_param("NO_SUCH", 1.0)
    assert a.set_param("COM_OBL_RC_ACT", 7)
    wire = app.param_to_wire(app.PARAM_INT32, 7)
    assert app.param_from_wire(app.PARAM_INT32, wire) == 7.0
    assert app.param_from_wire(app.PARAM_INT32, 5.0) == 5.0  # plain float from naive clients
    with pytest.raises(ValueError):
        Autopilot(V, {"COM_OBL_RC_ACT": 2})


# ---- controllers -------------------------------------------------------------------------
@pytest.mark.parametrize("euler_deg,settle_s,err_deg", [
    ((15.0, -10.0, 0.0), 0.25, 0.5),  # tilt: the fast reduced-attitude part
    ((0.0, 0.0, 20.0), 0.6, 2.5),  # yaw: weighted down (MC_YAW_WEIGHT), as in PX4
])
def test_attitude_loop_tracks_a_step(euler_deg, settle_s, err_deg):
    r = Rig(AIR)
    r.stream(1.05)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
    q = qm.from_euler_zyx(*(math.radians(a) for a in euler_deg))
    thrust = HOVER / qm.rotate(q, (0.0, 0.0, 1.0))[2]
    errs = []
    for _ in range(round(1.0 / DT)):
        r.step(setpoint=lambda rr: rr.hover_sp(q, thrust))
        errs.append(math.degrees(qm.angle_between(r.plant.truth.q_wxyz, q)))
    assert max(errs[round(settle_s / DT):]) < err_deg
    assert errs[-1] < 0.3
    assert max(errs) <= errs[0] + 0.5  # no overshoot beyond the initial error


def test_attitude_loop_rejects_a_constant_torque():
    sc = Scenario(initial=AIR.initial)
    r = Rig(sc)
    r.stream(1.05)
    r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0)
    errs = []
    for _ in range(round(2.0 / DT)):
        r.hover_sp()
        out = r.ap.update(r.t, DT, r.plant.sensors(), r.plant.landed)
        tq = (out.torque_frd_nm[0] + 0.002, out.torque_frd_nm[1] - 0.002, out.torque_frd_nm[2])
        r.plant.step(DT, out.thrust_n, tq)
        r.k += 1
        errs.append(math.degrees(qm.angle_between(r.plant.truth.q_wxyz, qm.IDENTITY)))
    assert max(errs) < 5.0
    assert errs[-1] < 0.2  # the rate integral removes the offset


def test_feed_forward_rates_reduce_tracking_error():
    def run(ff: bool) -> float:
        r = Rig(AIR)
        r.stream(1.05)
        r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0)
        amp, w = math.radians(10.0), 2 * math.pi * 1.0
        e2 = []
        for _ in range(round(2.0 / DT)):
            t = r.t
            q = qm.from_euler_zyx(amp * math.sin(w * t), 0.0, 0.0)
            rate = amp * w * math.cos(w * t) if ff else 0.0
            assert r.ap.on_attitude_target(t, 0 if ff else 7, q, (rate, 0.0, 0.0), HOVER).accepted
            r.step()
            e2.append(qm.angle_between(r.plant.truth.q_wxyz, q) ** 2)
        return math.sqrt(sum(e2[100:]) / len(e2[100:]))

    with_ff, without = run(True), run(False)
    assert with_ff < 0.5 * without
    assert math.degrees(with_ff) < 1.0


def test_takeoff_hold_land_autodisarm():
    r = Rig()
    r.step(4)
    assert r.ap.arm(r.t, True) == ap.ACCEPTED
    assert r.ap.takeoff(r.t, None) == ap.ACCEPTED
    r.step(round(4.0 / DT))
    z_target = -r.ap.params["MIS_TAKEOFF_ALT"]
    assert r.ap.mode_name == "AUTO.LOITER" and not r.ap.landed
    assert r.plant.truth.pos_ned_m[2] == pytest.approx(z_target, abs=0.1)
    r.step(round(2.0 / DT))
    p = r.plant.truth.pos_ned_m
    assert abs(p[2] - z_target) < 0.05 and math.hypot(p[0], p[1]) < 0.05
    assert r.ap.land(r.t) == ap.ACCEPTED
    r.max_descent = 0.0
    r.step(round(4.0 / DT))
    assert r.ap.landed and r.max_descent < 1.0
    r.step(round(2.1 / DT))
    assert not r.ap.armed


def test_preflight_auto_disarm():
    r = Rig(COM_DISARM_PRFLT=1.0)
    r.step(2)
    r.ap.arm(r.t, True)
    r.step(round(0.9 / DT))
    assert r.ap.armed
    r.step(round(0.2 / DT))
    assert not r.ap.armed


def test_events_report_mode_changes_and_failsafes():
    r = _offboard_in_air()
    r.ap.events.drain()
    r.step(round(1.1 / DT))
    texts = [t for _, t in r.ap.events.drain()]
    assert any("Failsafe" in t for t in texts) and any("AUTO.LAND" in t for t in texts)


@pytest.mark.parametrize("dist_nm", [0.0, 0.002])
def test_onboard_attitude_ude_option(dist_nm):
    """SIM_ATT_CTRL = 1: the paper's UDE tracks a consistent reference (q_m, omega_m), as the
    companion's reference model (14) sends it, and estimates and rejects a constant torque
    (its error dynamics are the paper's C1, C2: slow by design, 1/s)."""
    r = Rig(AIR, SIM_ATT_CTRL=1)
    r.stream(1.05)
    assert r.ap.set_mode(r.t, ap.MAIN_OFFBOARD, 0) == ap.ACCEPTED
    amp, w = math.radians(10.0), 2 * math.pi * 0.5
    errs = []
    for _ in range(round(4.0 / DT)):
        t = r.t
        q = qm.from_euler_zyx(amp * math.sin(w * t), 0.0, 0.0)
        rates = (amp * w * math.cos(w * t), 0.0, 0.0)
        assert r.ap.on_attitude_target(t, 0, q, rates, HOVER).accepted
        out = r.ap.update(t, DT, r.plant.sensors(), r.plant.landed)
        tq = (out.torque_frd_nm[0] + dist_nm, out.torque_frd_nm[1], out.torque_frd_nm[2])
        r.plant.step(DT, out.thrust_n, tq)
        r.k += 1
        errs.append(math.degrees(qm.angle_between(r.plant.truth.q_wxyz, q)))
    ude = r.ap._ude
    assert ude is not None
    assert errs[-1] < 0.5
    if dist_nm == 0.0:
        assert max(errs[round(1.0 / DT):]) < 1.0
    else:
        assert ude.d_q_hat[0] == pytest.approx(dist_nm, rel=0.25)
