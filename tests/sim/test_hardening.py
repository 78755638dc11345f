"""Hostile values the simulated vehicle refuses (docs/px4-compat.md §3, §5, §8): body rates
beyond any physical bound, command parameters that are not what they must be (never
truncated into another value), parameters out of their range or, for the safety ones,
while armed; and every number of the sim-vehicle CLI."""

from __future__ import annotations

import math
import struct
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.autopilot import RATE_ABS_MAX, Autopilot
from sim_vehicle.autopilot_params import PARAM_INT32, param_specs
from ude_offboard.config import bundled_params
from ude_offboard.control import quaternion as qm

V = bundled_params().vehicle
HOVER = V.hover_thrust_n / V.thrust_max_n
AIR = "configs/scenarios/hover_air.toml"
ACCEPTED, DENIED = 0, 2
LOITER = (4 << 16) | (3 << 24)


@pytest.mark.parametrize("rates,mask,ok", [
    ((RATE_ABS_MAX, 0.0, 0.0), 0, True),
    ((RATE_ABS_MAX * 1.01, 0.0, 0.0), 0, False),
    ((0.0, -1e6, 0.0), 0, False),
    ((0.0, 0.0, 1e30), 0, False),
    ((0.0, 0.0, 1e30), 4, True),  # an ignored rate may be anything
    ((1e9, 0.0, 0.0), 128, False),  # rates flown alone
])
def test_body_rates_beyond_the_bound_are_refused(rates, mask, ok):
    a = Autopilot(V)
    r = a.on_attitude_target(0.0, mask, qm.IDENTITY, rates, 0.5)
    assert r.accepted == ok
    if not ok:
        assert "body rate" in r.reason and a.last_sp_t is None and a.setpoints_rejected == 1


def test_absurd_rates_on_the_wire_counted_and_reported(lockstep_pair):
    sim, c = lockstep_pair()
    c.next_tick()
    c.messages.clear()
    c.setpoint(type_mask=0, rates=(250.0, 0.0, 0.0), thrust=HOVER)
    c.fly(3)
    assert sim.counters()["setpoints_rejected"] == 1
    assert any("body rate" in m.text for m in c.messages if m.get_type() == "STATUSTEXT")


@pytest.mark.parametrize("p", [
    (1.0, 1.5, 0.0), (1.0, 4.9, 0.0), (1.0, 6.7, 0.0),  # would truncate to MANUAL/AUTO/OFFB.
    (1.0, 4.0, 6.5), (1.5, 4.0, 6.0), (1.0, 256.0, 0.0), (1.0, -4.0, 6.0), (0.0, 4.0, 6.0),
    (1.0, math.nan, 0.0), (1.0, 4.0, math.inf)])
def test_non_integer_mode_numbers_are_denied(lockstep_pair, p):
    sim, c = lockstep_pair()
    c.messages.clear()
    ack = c.command_and_ack(176, *p)
    assert ack.result == DENIED
    c.fly(2)
    assert sim.snapshot().custom_mode == LOITER  # unchanged: 4.9 is not AUTO.LAND
    assert sim.counters()["commands_denied"] == 1
    assert any("denied" in m.text for m in c.messages if m.get_type() == "STATUSTEXT")


@pytest.mark.parametrize("cmd,params", [
    (400, (0.5,)), (400, (math.nan,)), (400, (-1.0,)),
    (22, (0, 0, 0, 0, 0, 0, math.inf)), (22, (0, 0, 0, 0, 0, 0, -math.inf)),
    (511, (32.5, 5000.0)), (511, (32.0, -5.0)), (511, (32.0, 1e12)), (511, (32.0, math.nan)),
    (511, (math.inf, 5000.0)), (510, (31.5,)), (512, (148.5,)), (512, (-148.0,)),
])
def test_command_parameters_out_of_range_are_denied(lockstep_pair, cmd, params):
    sim, c = lockstep_pair()
    assert c.command_and_ack(cmd, *params).result == DENIED
    s = sim.snapshot()
    assert not s.armed and s.custom_mode == LOITER
    assert sim.counters()["rx_handler_errors"] == 0


def test_px4_meanings_are_kept(lockstep_pair):
    """-1 turns a stream off and 0 restores it; NAV_TAKEOFF's NaN altitude means
    MIS_TAKEOFF_ALT (test_endpoint.py) and its param7 is AMSL."""
    sim, c = lockstep_pair()
    assert c.command_and_ack(511, 83.0, -1.0).result == ACCEPTED
    assert c.command_and_ack(511, 83.0, 0.0).result == ACCEPTED
    assert c.command_and_ack(400, 1.0).result == ACCEPTED
    assert c.command_and_ack(22, math.nan, 0, 0, math.nan, math.nan, math.nan, 488.5).result \
        == ACCEPTED
    assert sim.autopilot.takeoff_z == pytest.approx(-0.5)


def test_refusal_texts_are_rate_limited(lockstep_pair):
    """A flood of bad commands is not a flood of STATUSTEXT (at most one a vehicle second)."""
    sim, c = lockstep_pair()
    c.next_tick()
    c.messages.clear()
    for _ in range(50):
        c.command(176, 1.0, 4.9, 0.0)
    c.fly(20)
    acks = [m for m in c.messages if m.get_type() == "COMMAND_ACK"]
    texts = [m for m in c.messages if m.get_type() == "STATUSTEXT"]
    assert len(acks) == 50 and all(a.result == DENIED for a in acks)
    assert len(texts) == 1 and sim.counters()["statustext_suppressed"] == 49


def _param_value(c, name: str):
    return c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name)


def _wire(kind: int, value: float) -> float:
    if kind == PARAM_INT32 and math.isfinite(value) and value == int(value):
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return value


def _decoded(kind: int, value: float) -> float:
    return float(struct.unpack("<i", struct.pack("<f", value))[0]) if kind == PARAM_INT32 \
        else value


def test_every_parameter_is_limited_to_its_range(lockstep_pair):
    sim, c = lockstep_pair()
    specs = sim.autopilot.specs  # every parameter the vehicle has, the loops' included
    refused = 0
    for name, spec in specs.items():
        before = sim.get_param(name)
        bad = [spec.lo - 1.0, spec.hi + 1.0, math.nan, math.inf]
        if spec.kind == PARAM_INT32:
            bad.append(spec.lo + 0.5)
        for value in bad:
            c.send(mavlink2.MAVLink_param_set_message(1, 1, name.encode(),
                                                      _wire(spec.kind, value), spec.kind))
            pv = _param_value(c, name)
            assert _decoded(spec.kind, pv.param_value) == pytest.approx(before), (name, value)
            refused += 1
        assert sim.get_param(name) == before
    assert sim.counters()["params_refused"] == refused


def test_safety_parameters_refused_while_armed(lockstep_pair):
    sim, c = lockstep_pair(scenario=AIR)  # starts armed, in the air
    assert sim.snapshot().armed
    c.messages.clear()
    for name, value in (("COM_OF_LOSS_T", 5.0), ("COM_OBL_RC_ACT", 5), ("SIM_OF_STREAM_T", 1.0),
                        ("COM_DISARM_LAND", -1.0), ("SIM_ATT_CTRL", 1)):
        kind = param_specs(V)[name].kind
        before = sim.get_param(name)
        c.send(mavlink2.MAVLink_param_set_message(1, 1, name.encode(), _wire(kind, value),
                                                  kind))
        assert _decoded(kind, _param_value(c, name).param_value) == pytest.approx(before)
        assert sim.get_param(name) == before
        assert not sim.set_param(name, value)  # the API is held to it too
    # Not a safety parameter: taken while armed (MAVSDK sets MIS_TAKEOFF_ALT so).
    c.send(mavlink2.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 1.5, 9))
    assert _param_value(c, "MIS_TAKEOFF_ALT").param_value == 1.5
    c.fly(3)
    assert any("refused while armed" in m.text for m in c.messages
               if m.get_type() == "STATUSTEXT")


@pytest.mark.parametrize("args", [
    ["--duration", "nan"], ["--duration", "inf"], ["--duration", "-1"], ["--rate", "nan"],
    ["--rate", "inf"], ["--rate", "0"], ["--lockstep-timeout", "nan"],
    ["--lockstep-timeout", "0"], ["--seed", "nan"], ["--param", "COM_OF_LOSS_T=nan"],
    ["--param", "COM_OF_LOSS_T=1e400"], ["--param", "COM_OBL_RC_ACT=4.5"],
    ["--px4-version", "1.16", "--stack", "mambo"], ["--stack", "px4", "--px4-version", "9"],
])
def test_cli_numbers_give_one_line_and_exit_2(args, udp_port):
    r = subprocess.run([sys.executable, "-m", "sim_vehicle", "--connect",
                        f"udpout:127.0.0.1:{udp_port}", *args],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (args, r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
