"""The ArduPilot profile's own rules, against a scripted vehicle with fake time: the setpoint
parameters checked (and set) before arming, the arming delay waited out before the mission,
and a fail-stop that lands (ArduPilot only hovers when the stream stops)."""

from __future__ import annotations

import pytest
from linkfakes import FakeVehicle, Harness

from ude_offboard.config import bundled_params
from ude_offboard.link.connection import mavlink
from ude_offboard.link.profiles import ARDUPILOT, PX4
from ude_offboard.link.session import OffboardSession, SessionConfig, SessionState

VEHICLE = bundled_params().vehicle
S = SessionState
CMD_ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
CMD_LAND = mavlink.MAV_CMD_NAV_LAND


def make(vehicle: FakeVehicle, profile=ARDUPILOT, **cfg) -> Harness:
    return Harness(OffboardSession(profile, VEHICLE, SessionConfig(**cfg)), vehicle)


def texts(h: Harness, kind: str) -> list[str]:
    return [e.text for e in h.session.events if e.kind == kind]


@pytest.mark.parametrize(("params", "named"), [
    ({"GUID_OPTIONS": 0.0, "ATC_ANGLE_BOOST": 0.0}, "GUID_OPTIONS = 0"),
    ({"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 1.0}, "ATC_ANGLE_BOOST = 1"),
])
def test_a_parameter_that_changes_the_setpoint_refuses_before_arming(params, named):
    v = FakeVehicle(flavour="ardupilot", params=params)
    h = make(v)
    assert h.run_until(lambda: h.session.done, 5.0)
    assert h.session.state is S.FAILSTOP
    assert named in (h.session.failure or "") and "--set-params" in h.session.failure
    assert h.sent_of("COMMAND_LONG", CMD_ARM) == [] and not v.armed
    assert h.sent_of("SET_ATTITUDE_TARGET") == []  # refused in CONFIGURE, before any stream


def test_set_params_fixes_them_and_waits_for_the_echo():
    v = FakeVehicle(flavour="ardupilot", params={"GUID_OPTIONS": 1.0, "ATC_ANGLE_BOOST": 1.0})
    h = make(v, set_params=True)
    assert h.run_until(lambda: h.session.active, 10.0), h.session.failure
    assert v.params == {"GUID_OPTIONS": 9.0, "ATC_ANGLE_BOOST": 0.0}  # other bits kept
    sets = h.sent_of("PARAM_SET")
    arm_t = h.sent_of("COMMAND_LONG", CMD_ARM)[0][0]
    assert len(sets) == 2 and all(t < arm_t for t, _ in sets)
    assert any("GUID_OPTIONS 1 -> 9" in t for t in texts(h, "vehicle"))


def test_a_set_the_vehicle_does_not_take_refuses():
    v = FakeVehicle(flavour="ardupilot", params={"GUID_OPTIONS": 0.0, "ATC_ANGLE_BOOST": 0.0},
                    take_sets=False)
    h = make(v, set_params=True)
    assert h.run_until(lambda: h.session.done, 10.0)
    assert "not taken" in (h.session.failure or "") and not v.armed


def test_no_parameter_answer_refuses():
    v = FakeVehicle(flavour="ardupilot", answer_params=False)
    h = make(v)
    assert h.run_until(lambda: h.session.done, 10.0)
    assert "no PARAM_VALUE" in (h.session.failure or "")
    assert len(h.sent_of("PARAM_REQUEST_READ")) >= h.session.config.max_attempts


def test_px4_reads_no_parameters():
    h = make(FakeVehicle(), profile=PX4)
    assert h.run_until(lambda: h.session.active, 10.0)
    assert h.sent_of("PARAM_REQUEST_READ") == []


@pytest.mark.parametrize("delay_s", [None, 0.0, 3.0])
def test_the_mission_starts_after_the_arming_delay(delay_s):
    v = FakeVehicle(flavour="ardupilot")
    h = make(v, arming_delay_s=delay_s)
    armed_t: list[int] = []

    def armed_now() -> bool:
        if v.armed and not armed_t:
            armed_t.append(v.t_ms)
        return h.session.active
    assert h.run_until(armed_now, 10.0)
    waited_s = (v.t_ms - armed_t[0]) * 1e-3
    expected = ARDUPILOT.arming_delay_s if delay_s is None else delay_s
    # From the arm's ACK; the HEARTBEAT (1 Hz) still has to confirm the arm itself.
    assert expected <= waited_s <= max(expected, 1.0) + 0.1
    # Throughout the delay the stream was the idle setpoint: zero thrust.
    assert all(m.thrust == 0.0 for _, m in h.sent_of("SET_ATTITUDE_TARGET"))


def test_a_failstop_lands_on_ardupilot_and_only_stops_on_px4():
    for profile, lands in ((ARDUPILOT, True), (PX4, False)):
        v = FakeVehicle(flavour=profile.name)
        h = make(v, profile=profile)
        assert h.run_until(lambda h=h: h.session.active, 10.0)
        h.telemetry_on = False
        assert h.run_until(lambda h=h: h.session.done, 10.0)
        assert "telemetry stale" in (h.session.failure or "")
        land = h.sent_of("COMMAND_LONG", CMD_LAND)
        assert bool(land) is lands
        if lands:
            assert h.session.state is S.STOPPED and not v.armed
            assert h.session.landing.disarm_seen
        else:
            assert h.session.state is S.FAILSTOP and v.armed
