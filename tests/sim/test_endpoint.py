"""The MAVLink endpoint over loopback UDP, driven by a pymavlink companion (lockstep where
possible): identity, per-tick telemetry, acks to the sender, modes/arming/offboard rules
on the wire, the loss failsafe and landing, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, params."""

from __future__ import annotations

import itertools
import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.endpoint import SimVehicle
from sim_vehicle.transport import parse_connect
from ude_offboard.config import bundled_params

V = bundled_params().vehicle
HOVER = V.hover_thrust_n / V.thrust_max_n
AIR = "configs/scenarios/hover_air.toml"
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3
OFFBOARD_MODE = 6 << 16


def test_parse_connect():
    assert parse_connect("udpout:127.0.0.1:14540").kind == "udpout"
    assert parse_connect("udpin:0.0.0.0:14550").port == 14550
    assert parse_connect("udp:127.0.0.1:5").kind == "udpin"
    for bad in ("tcp:1.2.3.4:5", "udpout:host", "udpout:h:x", "udpout:h:70000"):
        with pytest.raises(ValueError):
            parse_connect(bad)


def test_heartbeat_identity_and_armed_flag(lockstep_pair):
    _sim, c = lockstep_pair()
    hb = c.wait_type("HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == mavlink2.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == (4 << 16) | (3 << 24) and hb.system_status == 3
    ack = c.command_and_ack(400, 1.0)
    assert ack.result == ACCEPTED
    hb = c.wait_type("HEARTBEAT")
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == 4


def test_tick_telemetry_same_stamp_attitude_last(lockstep_pair):
    _sim, c = lockstep_pair()
    c.messages.clear()
    c.fly(40)
    per_tick: list[list] = [[]]
    for m in c.messages:
        per_tick[-1].append(m)
        if m.get_type() == "ATTITUDE_QUATERNION":
            per_tick.append([])
    stamps = []
    for group in per_tick[1:-1]:
        names = [m.get_type() for m in group]
        assert names[-3:] == ["HIGHRES_IMU", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION"]
        imu, lpos, att = group[-3:]
        assert imu.time_usec == att.time_boot_ms * 1000 == lpos.time_boot_ms * 1000
        stamps.append(att.time_boot_ms)
    assert all(b - a == 5 for a, b in itertools.pairwise(stamps))
    imu = c.last["HIGHRES_IMU"]
    assert imu.zacc == pytest.approx(-9.81, abs=0.05)  # at rest: specific force up


def test_acks_go_to_each_sender_and_unknown_is_unsupported(lockstep_pair):
    sim, c = lockstep_pair()
    gcs = mavlink2.MAVLink(None, 255, 190)
    sdk = mavlink2.MAVLink(None, 1, 195)  # MAVSDK's companion identity: our own sysid
    for mav, (s, comp) in ((gcs, (255, 190)), (sdk, (1, 195))):
        ack = c.command_and_ack(520, 1.0, mav=mav)
        assert ack.result == ACCEPTED
        assert (ack.target_system, ack.target_component) == (s, comp)
    ack = c.command_and_ack(31999)
    assert ack.result == UNSUPPORTED and ack.target_component == 191
    assert sim.counters()["commands_unsupported"] == 1


def test_command_for_another_system_is_ignored(lockstep_pair):
    sim, c = lockstep_pair()
    assert c.command_and_ack(400, 1.0, target=(2, 1), timeout_ticks=20) is None
    assert c.command_and_ack(400, 1.0, target=(1, 100), timeout_ticks=20) is None
    assert not sim.snapshot().armed and sim.counters()["rx_not_for_us"] == 2
    assert c.command_and_ack(400, 1.0, target=(0, 0)).result == ACCEPTED


def test_command_int_is_answered(lockstep_pair):
    _sim, c = lockstep_pair()
    c.next_tick()
    c.send(mavlink2.MAVLink_command_int_message(1, 1, 0, 31999, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    ack = c.wait_type("COMMAND_ACK")
    assert ack.command == 31999 and ack.result == UNSUPPORTED


def test_offboard_on_ground_then_arm_needs_setpoints(lockstep_pair):
    _sim, c = lockstep_pair()
    ack = c.command_and_ack(176, 1.0, 6.0, 0.0, stream=False)
    assert ack.result == ACCEPTED  # PX4 v1.16: accepted on the ground with no stream
    assert c.command_and_ack(400, 1.0, stream=False).result == TEMP_REJECTED
    c.fly(1, thrust=0.0)  # one setpoint is enough to arm (v1.16)
    assert c.command_and_ack(400, 1.0, thrust=0.0).result == ACCEPTED
    c.fly(20, thrust=0.0)
    hb = c.wait_type("HEARTBEAT", 10.0)
    assert hb.custom_mode == OFFBOARD_MODE and hb.base_mode & 128


def test_offboard_in_air_refused_without_stream_then_accepted(lockstep_pair):
    sim, c = lockstep_pair(scenario=AIR)
    assert c.command_and_ack(176, 1.0, 6.0, 0.0, stream=False).result == TEMP_REJECTED
    c.fly(round(1.05 * 200))
    assert c.command_and_ack(176, 1.0, 6.0, 0.0).result == ACCEPTED
    c.fly(10)
    assert sim.snapshot().mode == "OFFBOARD"


def test_offboard_loss_failsafe_timing_and_gentle_landing(lockstep_pair):
    log: list = []
    sim, c = lockstep_pair(scenario=AIR, lockstep_timeout_s=0.001,
                           on_tick=lambda s: log.append(s))
    c.fly(round(1.05 * 200))
    assert c.command_and_ack(176, 1.0, 6.0, 0.0).result == ACCEPTED
    c.fly(100)
    c.record = False
    # Stop streaming: the vehicle advances on its lockstep timeout.
    s = sim.wait_until(lambda s: not s.armed, 60.0)
    assert s is not None, sim.status_line()
    t_sp = sim.autopilot.last_sp_t  # vehicle time the last setpoint was received
    trip = next(x for x in log if x.t_s > t_sp and (x.failsafe or x.mode != "OFFBOARD"))
    t_trip = trip.t_s - 0.005  # decided in the update at the start of the tick it shows after
    assert 1.0 < t_trip - t_sp <= 1.0 + 0.005 + 1e-9
    assert trip.mode == "AUTO.LAND"
    after = [x for x in log if x.t_s >= trip.t_s]
    assert max(x.vel_ned_m_s[2] for x in after) < 1.0
    td = sim.plant.touchdown
    assert td is not None and td.speed_m_s < 1.0
    assert sim.counters()["lockstep_timeouts"] > 100


def test_a_land_command_answers_the_tick_in_place_of_a_setpoint(lockstep_pair):
    # A companion ends its flight by answering a tick with LAND, not a setpoint: the
    # autopilot flies from then on, and the tick must not wait out the lockstep timeout.
    sim, c = lockstep_pair(scenario=AIR, lockstep_timeout_s=5.0)
    c.fly(round(1.05 * 200))
    assert c.command_and_ack(176, 1.0, 6.0, 0.0).result == ACCEPTED
    c.fly(10)
    assert c.next_tick() is not None
    t0 = time.monotonic()
    c.command(21)  # MAV_CMD_NAV_LAND, and no setpoint
    assert c.next_tick(4.0) is not None
    assert time.monotonic() - t0 < 2.0
    assert sim.snapshot().mode == "AUTO.LAND"
    assert sim.counters()["lockstep_timeouts"] == 0


def test_dead_companion_still_advances(sim_factory, companion_factory):
    c = companion_factory()
    sim = sim_factory(f"udpout:127.0.0.1:{c.port}", lockstep=True, lockstep_timeout_s=0.002)
    s = sim.run_for(0.1)
    assert s.tick >= 20 and sim.counters()["lockstep_timeouts"] >= 20


def _count(c, name: str, ticks: int) -> int:
    """How many `name` messages the vehicle stamped within `ticks` consecutive ticks."""
    c.messages.clear()
    got = c.fly(ticks + 20)
    t0 = got[10].time_boot_ms
    t1 = t0 + ticks * 5

    def stamp_ms(m) -> int:
        return m.time_usec // 1000 if name == "HIGHRES_IMU" else m.time_boot_ms

    return sum(1 for m in c.messages if m.get_type() == name and t0 <= stamp_ms(m) < t1)


def test_set_message_interval_and_get(lockstep_pair):
    _sim, c = lockstep_pair()
    assert _count(c, "ATTITUDE_TARGET", 200) == 50
    assert _count(c, "LOCAL_POSITION_NED", 200) == 200
    ack = c.command_and_ack(511, 32.0, 20000.0)
    assert ack.result == ACCEPTED
    assert _count(c, "LOCAL_POSITION_NED", 200) == 50
    assert c.command_and_ack(511, 83.0, -1.0).result == ACCEPTED
    assert _count(c, "ATTITUDE_TARGET", 200) == 0
    assert c.command_and_ack(511, 83.0, 0.0).result == ACCEPTED  # back to the default
    assert _count(c, "ATTITUDE_TARGET", 200) == 50
    c.messages.clear()
    assert c.command_and_ack(510, 32.0).result == ACCEPTED
    mi = next(m for m in c.messages if m.get_type() == "MESSAGE_INTERVAL")
    assert (mi.message_id, mi.interval_us) == (32, 20000)
    assert c.command_and_ack(511, 12345.0, 1000.0).result == UNSUPPORTED


def _requested(c, name: str, *params: float):
    c.last.pop(name, None)
    ack = c.command_and_ack(*params)
    assert ack.result == ACCEPTED
    return c.last.get(name) or c.wait_type(name)


def test_px4_telemetry_profile_and_interval_request(lockstep_pair):
    _sim, c = lockstep_pair(telemetry="px4")
    assert _count(c, "ATTITUDE_QUATERNION", 200) == 50
    assert _count(c, "HIGHRES_IMU", 200) == 50
    assert _count(c, "LOCAL_POSITION_NED", 400) == 60
    assert c.command_and_ack(511, 32.0, 5000.0).result == ACCEPTED
    assert _count(c, "LOCAL_POSITION_NED", 200) == 200
    assert c.command_and_ack(511, 32.0, 0.0).result == ACCEPTED  # default = this profile's
    assert _count(c, "LOCAL_POSITION_NED", 400) == 60


def test_request_message(lockstep_pair):
    _sim, c = lockstep_pair()
    av = _requested(c, "AUTOPILOT_VERSION", 512, 148.0)
    assert av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert av.flight_sw_version >> 24 == 1
    assert _requested(c, "HOME_POSITION", 512, 242.0).latitude == round(47.397742e7)
    assert _requested(c, "EXTENDED_SYS_STATE", 512, 245.0).landed_state == 1
    assert _requested(c, "AUTOPILOT_VERSION", 520, 1.0) is not None
    assert c.command_and_ack(512, 9999.0).result == UNSUPPORTED


def test_sys_status_health_bits(lockstep_pair):
    _sim, c = lockstep_pair()
    st = c.wait_type("SYS_STATUS")
    for bit in (0x1, 0x2, 0x4, 0x20, 0x10000000):
        assert st.onboard_control_sensors_present & bit
        assert st.onboard_control_sensors_enabled & bit
        assert st.onboard_control_sensors_health & bit
    g = c.wait_type("GLOBAL_POSITION_INT")
    assert g.lat == round(47.397742e7) and g.relative_alt == 0


def _param(c, name: str):
    return c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name)


def test_param_protocol(lockstep_pair):
    sim, c = lockstep_pair()
    c.next_tick()
    c.messages.clear()
    c.send(mavlink2.MAVLink_param_request_list_message(1, 1))
    c.fly(5)
    values = [m for m in c.messages if m.get_type() == "PARAM_VALUE"]
    names = {m.param_id for m in values}
    assert {"COM_OF_LOSS_T", "MIS_TAKEOFF_ALT", "COM_OBL_RC_ACT", "MPC_THR_HOVER"} <= names
    assert all(m.param_count == len(values) for m in values)
    assert sorted(m.param_index for m in values) == list(range(len(values)))
    c.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"MPC_THR_HOVER", -1))
    assert _param(c, "MPC_THR_HOVER").param_value == pytest.approx(HOVER, abs=1e-4)
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.5, 9))
    assert _param(c, "COM_OF_LOSS_T").param_value == 0.5
    assert sim.get_param("COM_OF_LOSS_T") == 0.5
    bits = struct.unpack("<f", struct.pack("<i", 5))[0]  # PX4 bytewise int encoding
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", bits, 6))
    pv = _param(c, "COM_OBL_RC_ACT")
    assert pv.param_type == 6 and struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 5
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", float("nan"), 9))
    assert _param(c, "COM_OF_LOSS_T").param_value == 0.5  # refused: the old value comes back


def test_takeoff_with_nan_params_uses_mis_takeoff_alt(lockstep_pair):
    sim, c = lockstep_pair(params={"MIS_TAKEOFF_ALT": 0.6})
    assert c.command_and_ack(400, 1.0).result == ACCEPTED
    nan = math.nan
    assert c.command_and_ack(22, nan, nan, nan, nan, nan, nan, nan).result == ACCEPTED
    c.fly(round(3.0 * 200))
    s = sim.snapshot()
    assert s.mode == "AUTO.LOITER" and abs(s.pos_ned_m[2] + 0.6) < 0.05
    ess = c.wait_type("EXTENDED_SYS_STATE")
    assert ess.landed_state == 2
    assert c.command_and_ack(400, 0.0).result == DENIED  # in the air
    assert c.command_and_ack(21).result == ACCEPTED
    c.fly(round(3.0 * 200))
    assert sim.snapshot().landed


def test_statustext_on_mode_change_and_rejection(lockstep_pair):
    _sim, c = lockstep_pair()
    c.messages.clear()
    c.command_and_ack(176, 1.0, 4.0, 6.0)
    c.next_tick()
    c.setpoint(q=(2.0, 0.0, 0.0, 0.0), thrust=0.5)
    c.fly(5)
    texts = [m.text for m in c.messages if m.get_type() == "STATUSTEXT"]
    assert any("AUTO.LAND" in t for t in texts)
    assert any("rejected" in t for t in texts)


def test_simvehicle_validates_arguments():
    with pytest.raises(ValueError):
        SimVehicle("udpout:127.0.0.1:1", rate_hz=0.0)
    with pytest.raises(ValueError):
        SimVehicle("nonsense")
    with pytest.raises(ValueError):
        SimVehicle("udpout:127.0.0.1:1", params={"COM_OBL_RC_ACT": 99})


def test_udpin_replies_to_peers(sim_factory, companion_factory, udp_port):
    sim_factory(f"udpin:127.0.0.1:{udp_port}", lockstep=True)
    c = companion_factory()
    c.vehicle_addr = ("127.0.0.1", udp_port)
    c.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    assert c.next_tick() is not None


def test_thrust_body_extension_on_the_wire(lockstep_pair):
    sim, c = lockstep_pair()
    c.next_tick()
    c.setpoint(thrust=float("nan"), type_mask=7 | 32, thrust_body=(0.0, 0.0, -0.42))
    c.next_tick()
    assert sim.autopilot.sp_thrust_norm == pytest.approx(0.42, abs=1e-6)
    assert sim.counters()["setpoints_rejected"] == 0
    c.next_tick()
    c.setpoint(thrust=0.3, type_mask=7 | 32, thrust_body=(0.0, 0.0, 0.5))  # pointing down
    c.fly(2)
    assert sim.counters()["setpoints_rejected"] == 1


def test_fast_packed_tick_frames_equal_pymavlink():
    sim = SimVehicle("udpout:127.0.0.1:9", scenario=AIR)
    try:
        for mid, build in ((31, sim._attitude_quaternion), (32, sim._local_position)):
            seq = sim._mav.seq
            sim._send_tick_message(mid)
            fast = sim._tx.pop()
            sim._mav.seq = seq
            assert fast == build().pack(sim._mav)
    finally:
        sim.stop()


def test_fast_setpoint_path_matches_general_path(companion_factory):
    import random

    rng = random.Random(5)
    fast = SimVehicle("udpout:127.0.0.1:9", scenario=AIR)
    slow = SimVehicle("udpout:127.0.0.1:9", scenario=AIR)
    c = companion_factory()
    frames = []
    c.send_raw = frames.append  # capture what the companion would send
    try:
        for _ in range(300):
            q = [rng.uniform(-1, 1) for _ in range(4)]
            if rng.random() < 0.5:
                n = math.sqrt(sum(x * x for x in q))
                q = [x / n for x in q]
            kw = dict(q=q, thrust=rng.choice((0.0, 0.5, 1.2, math.nan)),
                      type_mask=rng.choice((0, 7, 7 | 32, 128, 128 | 1, 64 | 7)),
                      rates=(rng.uniform(-2, 2), 0.0, math.inf if rng.random() < 0.1 else 0.0),
                      target=rng.choice(((1, 1), (0, 0), (2, 1), (1, 5))))
            if rng.random() < 0.4:
                kw["thrust_body"] = (0.0, 0.0, rng.uniform(-1.2, 0.2))
            c.vehicle_addr = ("127.0.0.1", 9)
            c.setpoint(**kw)
        for f in frames:
            fast.handle_datagram(f)
            parser = mavlink2.MAVLink(None)
            (m,) = parser.parse_buffer(f)
            slow._counters["rx_datagrams"] += 1
            slow._counters["rx_frames"] += 1
            slow._handle(m)
            slow._flush_events()
            slow._flush()
            a, b = fast.autopilot, slow.autopilot
            assert (a.sp_kind, a.sp_q, a.sp_rates, a.sp_thrust_norm, a.last_sp_t) == \
                (b.sp_kind, b.sp_q, b.sp_rates, b.sp_thrust_norm, b.last_sp_t)
        assert fast.counters() == slow.counters()
        assert fast.counters()["setpoints_accepted"] > 20
        assert fast.counters()["setpoints_rejected"] > 20
    finally:
        fast.stop()
        slow.stop()


def test_cli_runs_for_a_duration_and_rejects_bad_arguments(udp_port):
    import subprocess
    import sys

    ok = subprocess.run(
        [sys.executable, "-m", "sim_vehicle", "--connect", f"udpout:127.0.0.1:{udp_port}",
         "--scenario", AIR, "--lockstep", "--lockstep-timeout", "0.0005", "--duration", "0.2",
         "--param", "COM_OF_LOSS_T=0.5"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    last = ok.stdout.strip().splitlines()[-1]
    assert "AUTO.LOITER" in last and "ARMED" in last
    bad = subprocess.run([sys.executable, "-m", "sim_vehicle", "--connect", "tcp:x:1"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "udpout" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "sim_vehicle", "--param", "NOPE=1"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
