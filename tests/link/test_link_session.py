"""OffboardSession driven by a scripted vehicle with fake time: one test per rule."""

from __future__ import annotations

import itertools
import math

import pytest
from linkfakes import (
    AP_GUIDED_NOGPS,
    PX4_OFFBOARD,
    PX4_POSCTL,
    FakeVehicle,
    Harness,
    Wire,
)

from ude_offboard.config import bundled_params
from ude_offboard.control.types import Command
from ude_offboard.errors import ConfigError
from ude_offboard.link.connection import mavlink
from ude_offboard.link.profiles import ARDUPILOT, PX4
from ude_offboard.link.session import (
    EV_MODE_DROP,
    EV_STATUSTEXT,
    EV_TELEMETRY,
    OffboardSession,
    SessionConfig,
    SessionState,
)

VEHICLE = bundled_params().vehicle
S = SessionState
CMD_MODE = mavlink.MAV_CMD_DO_SET_MODE
CMD_ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
CMD_REQUEST = mavlink.MAV_CMD_REQUEST_MESSAGE
CMD_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
CONFIGURE_COMMANDS = (CMD_INTERVAL, CMD_REQUEST)  # the version request and the rates
CMD_LAND = mavlink.MAV_CMD_NAV_LAND


def make(profile=PX4, vehicle: FakeVehicle | None = None, **cfg) -> Harness:
    session = OffboardSession(profile, VEHICLE, SessionConfig(**cfg))
    return Harness(session, vehicle or FakeVehicle(flavour=profile.name))


def activate(h: Harness, max_s: float = 10.0) -> None:
    assert h.run_until(lambda: h.session.active, max_s), \
        (h.session.state, h.session.failure, h.session.events)


def states(h: Harness) -> list[str]:
    out = [str(S.WAIT_VEHICLE)]
    for e in h.session.events:
        if e.kind == "state":
            out.append(e.text.split(" -> ")[1])
    return out


def kinds(h: Harness, kind: str) -> list[str]:
    return [e.text for e in h.session.events if e.kind == kind]


def test_companion_heartbeat_every_second_from_the_start():
    h = make()
    h.heartbeat_on = h.telemetry_on = False  # no vehicle at all
    h.run(3.5)
    hbs = h.sent_of("HEARTBEAT")
    assert len(hbs) == 4
    times = [t for t, _ in hbs]
    assert [round(b - a, 3) for a, b in itertools.pairwise(times)] == [1.0] * 3
    m = hbs[0][1]
    assert m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert m.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 191)
    assert h.session.state is S.WAIT_VEHICLE
    assert [m for _, m in h.sent if m.get_type() != "HEARTBEAT"] == []


def test_waits_for_an_autopilot_heartbeat_from_component_1():
    h = make()
    s = h.session
    gcs = Wire(255, 190)
    gcs_hb = gcs(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS,
                                                   mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
    camera = Wire(1, 100)(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4, 3))
    for m in (gcs_hb, camera, *FakeVehicle().telemetry()):
        assert s.on_message(m, 0.0) is None  # telemetry before the vehicle is known: ignored
    assert s.state is S.WAIT_VEHICLE and s.vehicle_id is None
    s.on_message(FakeVehicle(sysid=42).heartbeat(), 0.1)
    assert s.vehicle_id == (42, 1) and s.state is S.CONFIGURE
    # messages from other systems are not the vehicle's
    assert s.on_message(FakeVehicle(sysid=7).telemetry()[-1], 0.2) is None


def test_target_system_selects_the_vehicle():
    h = make(target_system=3)
    s = h.session
    s.on_message(FakeVehicle(sysid=1).heartbeat(), 0.0)
    assert s.vehicle_id is None
    s.on_message(FakeVehicle(sysid=3).heartbeat(), 0.0)
    assert s.vehicle_id == (3, 1)


def test_profile_mismatch_is_reported():
    h = make(profile=PX4, vehicle=FakeVehicle(flavour="ardupilot"))
    h.run(0.01)
    assert any("expects autopilot 12" in t for t in kinds(h, "vehicle"))


def test_configure_requests_rates_one_at_a_time():
    h = make(rate_hz=200.0)
    h.run_until(lambda: h.session.state is S.PRESTREAM, 2.0)
    reqs = h.sent_of("COMMAND_LONG", CMD_INTERVAL)
    ids = [int(m.param1) for _, m in reqs]
    assert ids == [mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION]
    assert all(m.param2 == 5000 for _, m in reqs)  # 200 Hz in microseconds
    times = [t for t, _ in reqs]
    assert times == sorted(set(times))  # each after the previous ACK, never two at once
    assert all(m.target_system == 1 and m.target_component == 1 for _, m in reqs)


def test_unacked_rate_requests_resolve_when_telemetry_arrives_at_rate():
    h = make(vehicle=FakeVehicle(ack_intervals=False))
    assert h.run_until(lambda: h.session.state is S.PRESTREAM, 3.0)
    reqs = h.sent_of("COMMAND_LONG", CMD_INTERVAL)
    assert len(reqs) == 3  # no resends needed: 200 Hz telemetry answers the request
    assert len(kinds(h, "command")) >= 3
    assert sum("arriving at rate" in t for t in kinds(h, "command")) == 3


def test_unacked_rate_requests_are_resent_then_given_up_without_failing():
    v = FakeVehicle(ack_intervals=False, dt_s=0.02)  # 50 Hz telemetry, never at 200 Hz
    h = make(vehicle=v, max_attempts=3)
    h.run_until(lambda: h.session.state is S.PRESTREAM, 10.0)
    reqs = h.sent_of("COMMAND_LONG", CMD_INTERVAL)
    assert len(reqs) == 9  # 3 messages x 3 attempts
    first = [t for t, m in reqs if int(m.param1) == mavlink.MAVLINK_MSG_ID_HIGHRES_IMU]
    assert [round(b - a, 2) for a, b in itertools.pairwise(first)] == [0.5, 0.5]
    assert [m.confirmation for _, m in reqs[:3]] == [0, 1, 2]
    assert h.session.state is S.PRESTREAM  # telemetry flows, just slower
    h.run_until(lambda: h.session.state is S.REQUEST_MODE, 3.0)
    assert any("requested 200 Hz" in t for t in kinds(h, EV_TELEMETRY))


def test_prestream_at_least_one_second_before_the_mode_request():
    h = make()
    activate(h)
    first_sp = h.vehicle.setpoints[0][0]
    mode_t = h.sent_of("COMMAND_LONG", CMD_MODE)[0][0]
    assert mode_t - first_sp >= 1.0
    # the stream kept going at the tick rate through the handshake
    sp_times = [t for t, _ in h.vehicle.setpoints if t <= mode_t]
    assert max(b - a for a, b in itertools.pairwise(sp_times)) < 0.01
    assert states(h) == ["WAIT_VEHICLE", "CONFIGURE", "PRESTREAM", "REQUEST_MODE", "ARMING",
                         "ACTIVE"]


def test_prestream_counts_vehicle_time_too():
    # the vehicle clock runs at 0.6 of the wall rate: 1 s of wall time is not enough
    v = FakeVehicle(dt_s=0.005)
    h = make(vehicle=v)
    h.run_until(lambda: h.session.state is S.PRESTREAM, 2.0)
    orig = v.telemetry

    def slow_telemetry(**kw):
        out = orig(**kw)
        v.t_ms -= 2  # 5 ms wall, 2.5 ms vehicle on average
        return out
    v.telemetry = slow_telemetry
    start = h.now_s
    h.run_until(lambda: h.session.state is S.REQUEST_MODE, 4.0)
    assert h.now_s - start >= 1.0 / 0.6


def test_mode_then_arm_order_and_heartbeat_confirmation():
    h = make()
    activate(h)
    cmds = [(t, m.command) for t, m in h.sent_of("COMMAND_LONG")
            if m.command not in CONFIGURE_COMMANDS]
    assert [c for _, c in cmds] == [CMD_MODE, CMD_ARM]
    mode = h.sent_of("COMMAND_LONG", CMD_MODE)[0][1]
    assert (mode.param1, mode.param2, mode.param3) == (1.0, 6.0, 0.0)
    arm = h.sent_of("COMMAND_LONG", CMD_ARM)[0][1]
    assert arm.param1 == 1.0
    assert h.vehicle.armed and h.vehicle.custom_mode == PX4_OFFBOARD


def test_arm_then_mode_order():
    h = make(arm_order="arm_then_mode")
    activate(h)
    cmds = [m.command for _, m in h.sent_of("COMMAND_LONG") if m.command not in CONFIGURE_COMMANDS]
    assert cmds == [CMD_ARM, CMD_MODE]
    assert states(h)[-3:] == ["ARMING", "REQUEST_MODE", "ACTIVE"]


def test_ack_alone_does_not_confirm():
    # the vehicle says ACCEPTED but its HEARTBEAT never shows OFFBOARD
    v = FakeVehicle(apply_mode=False)
    h = make(vehicle=v, max_attempts=3, confirm_timeout_s=2.0)
    h.run_until(lambda: h.session.done, 20.0)
    s = h.session
    assert not any(st == "ACTIVE" for st in states(h))
    assert s.state is S.FAILSTOP and "not confirmed" in s.failure
    modes = h.sent_of("COMMAND_LONG", CMD_MODE)
    assert len(modes) == 3
    gaps = [round(b[0] - a[0], 2) for a, b in itertools.pairwise(modes)]
    assert all(g >= 2.0 for g in gaps)
    assert h.sent_of("COMMAND_LONG", CMD_ARM) == []


def test_unanswered_command_resent_every_half_second_then_failstop():
    v = FakeVehicle()
    h = make(vehicle=v, max_attempts=4)
    h.run_until(lambda: h.session.state is S.PRESTREAM, 2.0)
    v.ack = False
    v.apply_mode = False
    h.run_until(lambda: h.session.done, 10.0)
    modes = h.sent_of("COMMAND_LONG", CMD_MODE)
    assert len(modes) == 4
    assert [round(b[0] - a[0], 3) for a, b in itertools.pairwise(modes)] == [0.5] * 3
    assert h.session.state is S.FAILSTOP and "unanswered" in h.session.failure
    n = len(v.setpoints)
    h.run(1.0)
    assert len(v.setpoints) == n  # fail-stop: the stream stopped


def test_temporarily_rejected_is_retried():
    v = FakeVehicle(mode_result=mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
    h = make(vehicle=v)
    h.run_until(lambda: h.session.state is S.REQUEST_MODE, 3.0)
    h.run(0.8)
    v.mode_result = None  # the vehicle changes its mind
    activate(h)
    assert len(h.sent_of("COMMAND_LONG", CMD_MODE)) >= 2
    assert any("TEMPORARILY_REJECTED" in t for t in kinds(h, "command"))


@pytest.mark.parametrize("result", [mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED,
                                    mavlink.MAV_RESULT_FAILED])
def test_refused_arming_failstops(result):
    h = make(vehicle=FakeVehicle(arm_result=result))
    h.run_until(lambda: h.session.done, 10.0)
    assert h.session.state is S.FAILSTOP and h.session.failure.startswith("arm")
    assert len(h.sent_of("COMMAND_LONG", CMD_ARM)) == 1


def test_mode_drop_while_active_is_an_event_and_stops_the_stream():
    v = FakeVehicle()
    h = make(vehicle=v)
    activate(h)
    h.run(0.5)
    v.custom_mode = PX4_POSCTL  # pilot takes over
    h.run(1.5)
    s = h.session
    assert kinds(h, EV_MODE_DROP) == ["vehicle left OFFBOARD for POSCTL"]
    assert s.state is S.FAILSTOP and s.failure == "mode drop: POSCTL"
    last_sp = v.setpoints[-1][0]
    drop_t = next(e.t_s for e in s.events if e.kind == EV_MODE_DROP)
    assert last_sp < drop_t + 0.006


def test_disarm_while_active_failstops():
    v = FakeVehicle()
    h = make(vehicle=v)
    activate(h)
    v.armed = False
    h.run(1.1)
    assert h.session.state is S.FAILSTOP and "disarmed" in h.session.failure


def test_stale_telemetry_failstops_and_stream_never_resumes():
    v = FakeVehicle()
    h = make(vehicle=v, stale_s=0.1)
    activate(h)
    n = len(v.setpoints)
    h.telemetry_on = False
    h.run(0.1)
    assert h.session.state is S.ACTIVE  # within the budget
    h.run(0.02)
    assert h.session.state is S.FAILSTOP and "telemetry stale" in h.session.failure
    assert len(v.setpoints) == n  # nothing was sent without fresh telemetry
    h.telemetry_on = True
    h.run(1.0)
    assert len(v.setpoints) == n
    # with the stream gone the vehicle's own offboard-loss failsafe acts
    assert v.custom_mode == PX4_POSCTL


def test_stale_position_part_failstops():
    v = FakeVehicle()
    h = make(vehicle=v)
    activate(h)
    v.position_every = 10**9  # attitude keeps coming, position stops
    h.run(0.3)
    assert h.session.state is S.FAILSTOP and "telemetry stale" in h.session.failure


@pytest.mark.parametrize("bad", [Command(valid=False), Command(thrust_n=math.nan, valid=True)])
def test_invalid_command_failstops(bad):
    v = FakeVehicle()
    h = make(vehicle=v)
    activate(h)
    n = len(v.setpoints)
    h.command_fn = lambda session, sample: bad
    h.run(0.05)
    assert h.session.state is S.FAILSTOP and "invalid command" in h.session.failure
    assert len(v.setpoints) == n


def test_only_the_latest_tick_is_answered_once():
    h = make()
    activate(h)
    s = h.session
    v = h.vehicle
    now = h.now_s
    first = second = None
    for m in v.telemetry():
        first = s.on_message(m, now) or first
    for m in v.telemetry():
        second = s.on_message(m, now) or second
    cmd = s.idle_command(second)
    assert s.setpoint(cmd, first, now) == []       # an older tick: never answered
    out = s.setpoint(cmd, second, now)
    assert len(out) == 1 and out[0].time_boot_ms == second.time_boot_ms
    assert s.setpoint(cmd, second, now) == []      # the same tick twice: no
    assert s.setpoint(cmd, second, now + 0.2) == []  # stale by now


def test_setpoint_carries_vehicle_time_and_target():
    h = make(vehicle=FakeVehicle(sysid=5))
    activate(h)
    _t, sp = h.vehicle.setpoints[-1]
    assert sp.get_type() == "SET_ATTITUDE_TARGET"
    assert (sp.target_system, sp.target_component) == (5, 1)
    assert sp.time_boot_ms == h.vehicle.t_ms - 5


def test_actuator_output():
    h = make(output="actuator")
    activate(h)
    sp = h.vehicle.setpoints[-1][1]
    assert sp.get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    assert sp.time_usec % 1000 == 0 and sp.group_mlx == 0


def test_idle_command_keeps_heading_level_and_zero_thrust():
    h = make()
    h.run_until(lambda: h.session.state is S.PRESTREAM, 2.0)
    v = h.vehicle
    yaw = 2.5
    q = (math.cos(0.3) * math.cos(yaw / 2), math.sin(0.3) * math.cos(yaw / 2),
         0.0, math.cos(0.3) * math.sin(yaw / 2))  # roughly rolled, nose at 2.5 rad
    sample = None
    for m in v.telemetry(q=q):
        sample = h.session.on_message(m, h.now_s) or sample
    c = h.session.idle_command(sample)
    assert c.valid and c.thrust_n == 0.0 and c.torque_frd_nm == (0.0, 0.0, 0.0)
    w, x, y, z = c.q_m_wxyz
    assert x == 0.0 and y == 0.0 and math.atan2(2 * w * z, 1 - 2 * z * z) == \
        pytest.approx(math.atan2(math.sin(yaw), math.cos(yaw) * math.cos(0.0)), abs=0.2)


def test_stop_lands_and_stops_streaming():
    v = FakeVehicle()
    h = make(vehicle=v)
    activate(h)
    out = h.session.stop(h.now_s)
    assert [m.command for m in out] == [CMD_LAND]
    assert h.session.state is S.STOPPING
    n = len(v.setpoints)
    h.deliver(out)
    h.run_until(lambda: h.session.state is S.STOPPED, 2.0)
    assert h.session.state is S.STOPPED and h.session.failure is None
    h.run(0.5)
    assert len(v.setpoints) == n
    assert h.sent_of("HEARTBEAT")[-1][0] < h.now_s - 0.4  # no heartbeats once stopped


def test_a_landing_that_never_disarms_is_not_confirmed():
    """After LAND the session waits (bounded) for touchdown and disarm; a vehicle that stays
    armed ends the stop "not confirmed", which the flight's verdict counts as a failure."""
    v = FakeVehicle(land_duration_s=1e9)
    h = make(vehicle=v, land_timeout_s=2.0)
    activate(h)
    h.deliver(h.session.stop(h.now_s))
    h.run_until(lambda: h.session.state is S.STOPPED, 5.0)
    assert h.session.state is S.STOPPED
    assert not h.session.landing.disarm_seen
    assert "within 2 s" in (h.session.landing.unconfirmed or "")


def test_stop_resends_land_until_heartbeat_shows_it():
    v = FakeVehicle()
    h = make(vehicle=v)
    activate(h)
    v.ack = False
    h.deliver(h.session.stop(h.now_s))
    h.run_until(lambda: h.session.state is S.STOPPED, 5.0)
    assert h.session.state is S.STOPPED
    assert len(h.sent_of("COMMAND_LONG", CMD_LAND)) >= 2
    assert "vehicle in AUTO.LAND: waiting for touchdown and disarm" in [
        e.text for e in h.session.events if e.kind == "stop"]
    assert h.session.landing.disarm_seen and h.session.landing.unconfirmed is None


def test_stop_without_land_and_stop_before_arming():
    h = make(stop_action="none")
    activate(h)
    assert h.session.stop(h.now_s) == []
    assert h.session.state is S.STOPPED
    h2 = make()
    h2.run_until(lambda: h2.session.state is S.PRESTREAM, 2.0)
    assert h2.session.stop(h2.now_s) == []  # never armed: nothing to land
    assert h2.session.state is S.STOPPED


def test_vehicle_heartbeat_loss_failstops():
    h = make()
    activate(h)
    h.heartbeat_on = False
    h.run(3.2)
    assert h.session.state is S.FAILSTOP and "HEARTBEAT" in h.session.failure


def test_no_telemetry_in_configure_times_out():
    h = make(configure_timeout_s=2.0)
    h.telemetry_on = False
    h.run(2.1)
    assert h.session.state is S.FAILSTOP and "no usable telemetry" in h.session.failure


def test_statustext_becomes_an_event():
    h = make()
    h.run(0.01)
    text = h.vehicle.wire(mavlink.MAVLink_statustext_message(4, b"Offboard rejected"))
    h.session.on_message(text, h.now_s)
    assert kinds(h, EV_STATUSTEXT) == ["[4] Offboard rejected"]


def test_pop_events_returns_each_event_once():
    h = make()
    h.run(0.05)
    first = h.session.pop_events()
    assert first and h.session.pop_events() == []
    h.run_until(lambda: h.session.state is S.REQUEST_MODE, 3.0)
    assert h.session.pop_events()[0].t_s >= first[-1].t_s


def test_ardupilot_guided_nogps():
    v = FakeVehicle(flavour="ardupilot")
    h = make(profile=ARDUPILOT, vehicle=v)
    activate(h)
    mode = h.sent_of("COMMAND_LONG", CMD_MODE)[0][1]
    assert (mode.param1, mode.param2) == (1.0, 20.0)
    assert v.custom_mode == AP_GUIDED_NOGPS and v.armed
    assert h.session.vehicle_mode == "GUIDED_NOGPS"


def test_config_validation():
    with pytest.raises(ConfigError, match=r"session\.prestream_s"):
        SessionConfig(prestream_s=0.5)
    with pytest.raises(ConfigError, match=r"session\.output"):
        SessionConfig(output="rates")
    with pytest.raises(ConfigError, match=r"session\.arm_order"):
        SessionConfig(arm_order="whenever")
    with pytest.raises(ConfigError, match=r"session\.stale_s"):
        SessionConfig(stale_s=-1)
    with pytest.raises(ConfigError, match=r"session\.max_attempts"):
        SessionConfig(max_attempts=0)
    with pytest.raises(ConfigError, match=r"session\.output"):
        OffboardSession(ARDUPILOT, VEHICLE, SessionConfig(output="actuator"))


def test_air_start_skips_arming_and_idles_at_hover_thrust():
    v = FakeVehicle(armed=True)  # flying in POSCTL
    h = make(vehicle=v)
    activate(h)
    assert h.sent_of("COMMAND_LONG", CMD_ARM) == []
    assert states(h)[-2:] == ["REQUEST_MODE", "ACTIVE"]
    assert h.session.airborne
    thrusts = {round(m.thrust, 6) for _, m in v.setpoints}
    assert thrusts == {round(VEHICLE.hover_thrust_n / VEHICLE.thrust_max_n, 6)}


def test_landed_state_decides_idle_thrust():
    h = make()
    h.run_until(lambda: h.session.state is S.PRESTREAM, 2.0)
    s = h.session
    sample = None
    for m in h.vehicle.telemetry():
        sample = s.on_message(m, h.now_s) or sample
    assert s.vehicle_in_air is None and s.idle_command(sample).thrust_n == 0.0
    ess = h.vehicle.wire
    s.on_message(ess(mavlink.MAVLink_extended_sys_state_message(
        0, mavlink.MAV_LANDED_STATE_IN_AIR)), h.now_s)
    assert s.airborne and s.idle_command(sample).thrust_n == VEHICLE.hover_thrust_n
    s.on_message(ess(mavlink.MAVLink_extended_sys_state_message(
        0, mavlink.MAV_LANDED_STATE_ON_GROUND)), h.now_s)
    assert not s.airborne and s.idle_command(sample).thrust_n == 0.0


def test_euler_attitude_source():
    """A vehicle without ATTITUDE_QUATERNION: ticks complete on ATTITUDE (30) instead."""
    h = make(attitude_source="ATTITUDE")
    v = h.vehicle
    orig = v.telemetry

    def euler_telemetry(**kw):
        out = orig(**kw)
        aq = out.pop()
        out.append(v.wire(mavlink.MAVLink_attitude_message(aq.time_boot_ms, 0.0, 0.0, 0.5,
                                                           0.0, 0.0, 0.0)))
        return out
    v.telemetry = euler_telemetry
    activate(h)
    asked = {int(m.param1) for _, m in h.sent_of("COMMAND_LONG", CMD_INTERVAL)}
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE in asked
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION not in asked
    q = v.setpoints[-1][1].q
    assert 2 * math.atan2(q[3], q[0]) == pytest.approx(0.5, abs=1e-6)  # idle keeps the heading
    with pytest.raises(ConfigError, match=r"session\.attitude_source"):
        SessionConfig(attitude_source="GPS")


def test_in_progress_waits_without_resending():
    v = FakeVehicle(mode_result=mavlink.MAV_RESULT_IN_PROGRESS)
    h = make(vehicle=v)
    h.run_until(lambda: h.session.state is S.REQUEST_MODE, 3.0)
    h.run(2.0)
    assert len(h.sent_of("COMMAND_LONG", CMD_MODE)) == 1
    v.custom_mode = PX4_OFFBOARD  # the mode change completes
    v.mode_result = None
    activate(h)
    assert len(h.sent_of("COMMAND_LONG", CMD_MODE)) == 1
    assert any("IN_PROGRESS" in t for t in kinds(h, "command"))


def test_px4_from_1_14_refuses_the_actuator_path_before_arming():
    """PX4 v1.14 removed SET_ACTUATOR_CONTROL_TARGET: the session reads AUTOPILOT_VERSION and
    fail-stops before arming, saying why; 1.13 flies."""
    v = FakeVehicle(version=(1, 16, 0))
    h = make(vehicle=v, output="actuator")
    h.run_until(lambda: h.session.done, 10.0)
    assert h.session.state is S.FAILSTOP
    assert "ignores SET_ACTUATOR_CONTROL_TARGET" in h.session.failure
    assert "--output attitude" in h.session.failure
    assert not v.armed and not h.sent_of("COMMAND_LONG", CMD_ARM)
    old = make(vehicle=FakeVehicle(version=(1, 13, 3)), output="actuator")
    activate(old)
    assert old.session.vehicle_version == (1, 13, 3)


def test_a_rejected_arm_reports_the_vehicles_answer():
    v = FakeVehicle(arm_result=mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
    h = make(vehicle=v)
    h.run_until(lambda: h.session.done, 15.0)
    assert h.session.state is S.FAILSTOP and "TEMPORARILY_REJECTED" in h.session.failure
