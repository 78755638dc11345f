"""Bad input: >= 100000 random and mutated datagrams (bit flips, truncation, wrong CRC,
wrong lengths, unknown ids, junk around frames) plus NaN, infinite, non-unit and
out-of-range setpoints. The vehicle keeps flying, keeps sending every tick's telemetry,
and its counters account for every rejected item exactly."""

from __future__ import annotations

import itertools
import math
import random
import select
import struct
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

N_DATAGRAMS = 100_000
BATCH = 100
AIR = "configs/scenarios/hover_air.toml"


def _valid_frames(rng: random.Random) -> list[bytes]:
    """A corpus of valid frames to mutate (harmless if one slipped through unmutated)."""
    frames = []
    for sysid, compid in ((1, 191), (255, 190), (1, 195)):
        mav = mavlink2.MAVLink(None, sysid, compid)
        for _ in range(20):
            q = [rng.uniform(-1, 1) for _ in range(4)]
            frames.append(mavlink2.MAVLink_set_attitude_target_message(
                0, 1, 1, rng.choice((0, 7, 128)), q, 0.1, 0.2, 0.3,
                rng.random()).pack(mav))
            frames.append(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav))
            frames.append(mavlink2.MAVLink_command_long_message(
                1, 1, 400, 0, 0.0, 0, 0, 0, 0, 0, 0).pack(mav))
            frames.append(mavlink2.MAVLink_param_request_read_message(
                1, 1, b"COM_OF_LOSS_T", -1).pack(mav))
            frames.append(mavlink2.MAVLink_set_actuator_control_target_message(
                0, 0, 1, 1, [rng.uniform(-1, 1) for _ in range(8)]).pack(mav))
        mav1 = mavlink2.MAVLink(None, sysid, compid)
        mav1.WIRE_PROTOCOL_VERSION = "1.0"
        frames.append(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(
            mav1, force_mavlink1=True))
    return frames


def _mutate(rng: random.Random, frames: list[bytes]) -> bytes:
    f = bytearray(rng.choice(frames))
    kind = rng.randrange(9)
    if kind == 0:  # bit flips
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(f))
            f[i] ^= 1 << rng.randrange(8)
    elif kind == 1:  # truncation
        f = f[:rng.randrange(len(f))]
    elif kind == 2:  # wrong CRC
        f[-1] ^= rng.randint(1, 255)
    elif kind == 3:  # wrong length byte
        f[1] = (f[1] + rng.randint(1, 255)) % 256
    elif kind == 4:  # random bytes
        f = bytearray(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))
    elif kind == 5:  # junk before a valid frame
        f = bytearray(rng.getrandbits(8) for _ in range(rng.randint(1, 20))) + f
    elif kind == 6:  # junk after a valid frame
        f = f + bytearray(rng.getrandbits(8) for _ in range(rng.randint(1, 20)))
    elif kind == 7:  # unknown message id (MAVLink 2 header bytes 7..9)
        if f[0] == 0xFD:
            f[7], f[8], f[9] = 0xF0, 0xFF, 0x00
        else:
            f[0] = 0x00
    else:  # two frames glued, the second one corrupted
        g = bytearray(rng.choice(frames))
        g[rng.randrange(len(g))] ^= 0xFF
        f = f + g
    return bytes(f)


def _oracle_is_malformed(parser, data: bytes) -> bool:
    """The same rule the vehicle applies, with an independent parser instance."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
    parser.have_prefix_error = False
    try:
        msgs = parser.parse_buffer(data)
        leftover = parser.buf_len()
    except Exception:
        return True
    return (not msgs or bool(leftover)
            or any(isinstance(m, mavlink2.MAVLink_unknown) for m in msgs))


def _drain_stamps(sock, stamps: list[int]) -> None:
    """Collect ATTITUDE_QUATERNION time_boot_ms straight from the frames (fast path: the
    vehicle's own frames are MAVLink 2, unsigned, several per datagram)."""
    while select.select([sock], [], [], 0.0)[0]:
        data = sock.recv(65535)
        i = 0
        while i + 12 <= len(data) and data[i] == 0xFD:
            n = data[i + 1]
            if data[i + 7] == 31 and data[i + 8] == 0 and data[i + 9] == 0:
                stamps.append(struct.unpack_from("<I", data, i + 10)[0])
            i += 12 + n


def _wait_consumed(sim, n: int, sock, stamps: list[int], timeout_s: float = 20.0) -> None:
    end = time.monotonic() + timeout_s
    while sim.counters()["rx_datagrams"] < n:
        _drain_stamps(sock, stamps)
        assert time.monotonic() < end, f"vehicle consumed {sim.counters()['rx_datagrams']}/{n}"
        time.sleep(0.0005)


@pytest.mark.slow
def test_fuzzed_datagrams_and_bad_setpoints(sim_factory, companion_factory):
    c = companion_factory()
    sim = sim_factory(f"udpout:127.0.0.1:{c.port}", scenario=AIR)
    assert c.next_tick() is not None
    c.record = False
    start = sim.snapshot()
    assert start.armed and start.mode == "AUTO.LOITER"
    rng = random.Random(20261213)
    frames = _valid_frames(rng)
    oracle = mavlink2.MAVLink(None)
    base = sim.counters()
    stamps: list[int] = []
    sent = skipped = 0
    while sent < N_DATAGRAMS:
        for _ in range(BATCH):
            d = _mutate(rng, frames)
            if not _oracle_is_malformed(oracle, d):
                skipped += 1  # a mutation that happens to be valid: not garbage, not sent
                continue
            c.send_raw(d)
            sent += 1
        _wait_consumed(sim, base["rx_datagrams"] + sent, c.sock, stamps)

    # Bad setpoints as valid frames: each must be rejected, counted, never applied.
    nan, inf = math.nan, math.inf
    bad = [
        dict(q=(nan, 0, 0, 0)), dict(q=(1, inf, 0, 0)), dict(q=(1.01, 0, 0, 0)),
        dict(q=(0, 0, 0, 0)), dict(q=(0.5, 0.5, 0.5, 0.4)), dict(thrust=nan),
        dict(thrust=inf), dict(thrust=-inf), dict(thrust=1.5), dict(thrust=-0.2),
        dict(rates=(nan, 0, 0), type_mask=0), dict(rates=(0, 0, inf), type_mask=0),
        dict(type_mask=7 | 32, thrust_body=(0.0, 0.0, 0.3)),
        dict(type_mask=7 | 32, thrust_body=(nan, 0.0, -0.5)),
    ]
    n_bad = 0
    for _ in range(50):
        for kw in bad:
            kw = {"thrust": 0.5, **kw}
            c.setpoint(**kw)
            n_bad += 1
        c.send(mavlink2.MAVLink_set_actuator_control_target_message(
            0, 0, 1, 1, [nan, 0, 0, 0.5, 0, 0, 0, 0]))
        c.send(mavlink2.MAVLink_set_actuator_control_target_message(
            0, 0, 1, 1, [0, 2.0, 0, 0.5, 0, 0, 0, 0]))
        n_bad += 2
        _wait_consumed(sim, base["rx_datagrams"] + sent + n_bad, c.sock, stamps)
    s_end = sim.run_for(0.1)
    _drain_stamps(c.sock, stamps)

    k = sim.counters()
    assert sim.running and sim.error is None
    assert k["rx_datagrams"] - base["rx_datagrams"] == sent + n_bad
    assert k["rx_malformed"] - base["rx_malformed"] == sent
    assert k["setpoints_rejected"] - base["setpoints_rejected"] == n_bad
    assert k["setpoints_accepted"] == base["setpoints_accepted"]
    assert k["rx_frames"] - base["rx_frames"] == n_bad
    assert k["rx_handler_errors"] == 0
    assert sent >= N_DATAGRAMS and skipped < N_DATAGRAMS // 100
    # Still flying where it was, in the same mode (nothing bad was applied).
    assert s_end.armed and s_end.mode == "AUTO.LOITER" and not s_end.landed
    assert math.dist(s_end.pos_ned_m, start.pos_ned_m) < 0.05
    # Telemetry every tick: consecutive ATTITUDE_QUATERNION stamps 5 ms apart, no gap.
    assert len(stamps) > 100
    assert all(b - a == 5 for a, b in itertools.pairwise(stamps))
    # Rejections reported in STATUSTEXT, rate-limited (at most one per vehicle second).
    assert k["statustext_suppressed"] >= n_bad - (s_end.t_s + 1.0)
