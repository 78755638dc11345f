"""Fuzz both ends of a flight: the simulated vehicle's socket and the companion's Link and
session, while the companion flies a lockstep hover against the bundled vehicle.

    python benchmarks/fuzz.py [--count N] [--seed S] [--unsigned] [--json]

The vehicle and the companion talk through a relay on loopback that forwards every genuine
datagram both ways; from the same socket (the address both ends have locked to or send to)
the fuzzer sends N datagrams to the vehicle, then N to the companion, each one of:

- random bytes (0-300 of them);
- a truncated frame (a genuine one, or one built for the purpose);
- a frame with 1-4 bits flipped;
- a valid frame with hostile values, correctly signed when the flight is: to the vehicle,
  setpoints with NaN, non-unit quaternions, thrust outside 0..1, body rates of 1e6 rad/s,
  commands with modes 4.9 or 300, arm flags 0.5, infinite take-off altitudes, intervals of
  1e12 us, parameters outside their range or safety parameters while armed; to the
  companion, telemetry with NaN, infinite or far-future fields and quaternions of norm 0.3;
- signed junk: a replay of a genuine frame, a hostile frame signed with the wrong key, with
  a flipped signature byte, or with a random signature block.

Random, truncated and bit-flipped datagrams that happen to be valid (CRC and, when signed,
signature) are not sent: they would be traffic, not junk. The fuzzer keeps at most a few
hundred datagrams in flight, so the kernel drops none.

Per endpoint the table gives: datagrams sent and received; frames dropped by the framing
(CRC, length, unknown id), by the signature check (unsigned, wrongly signed, replayed) or
refused for their values (setpoints, commands, parameters; at the companion, telemetry the
codec or the session would not use); crashes (exceptions escaping, loops or threads dead),
exceptions caught inside the vehicle's handlers, hostile values applied (a setpoint, mode,
arm state or parameter the vehicle took from hostile values; a control step the companion
ran on hostile telemetry), the growth of the process's resident memory over the phase (after
a warm-up), and the rate. Targets: 0 crashes, 0 hostile values applied, RSS growth < 5 MB
at N = 1,000,000 per endpoint.

What ends a phase early is reported, not counted as a crash: a fail-stop of the companion's
session is its designed, safe reaction (streaming stops; the vehicle's failsafe acts). Two
are known, both in the companion: its Link parses the datagrams as one byte stream, so a
truncated junk datagram spoils the genuine one after it, whose first frame is the vehicle's
HEARTBEAT; at hundreds of thousands of junk datagrams three HEARTBEATs in a row are lost
and the session fail-stops ("no vehicle HEARTBEAT for 3 s"). And against the lockstep
vehicle the session clock is the vehicle's time as the frames state it, so a telemetry
stamp a few seconds ahead (under the 5 s leap bound) from the vehicle's ids moves it on:
the fuzzer leaves such plausible stamps out (its hostile stamps are far ahead or behind).
Unsigned, a replay of the companion's own TIMESYNC request makes the vehicle answer with an
old ts1, which the session takes for a long round trip and fail-stops on; so unsigned
flights get no replays (with signing they are refused as replays).

`run_fuzz()` is the same for the test suite (tests/sim/test_fuzz.py).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import random
import resource
import socket
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.endpoint import SimVehicle
from sim_vehicle.signing import signing_timestamp
from ude_offboard.config import resolve_params
from ude_offboard.flight import FlightSpec, fly
from ude_offboard.flight.simulated import LOCKSTEP_STALE_S, scenario

KEY = hashlib.sha256(b"ude-offboard fuzz key").digest()
WRONG_KEY = hashlib.sha256(b"not the key").digest()
FUZZ_ID = (255, 190)  # the fuzzer's identity toward the vehicle: a ground station's
VEHICLE_ID = (1, 1)
HOSTILE_LINK_ID = 9  # correctly signed hostile frames go out on a stream of their own
# Datagrams sent but not yet read by the endpoint, at most: what its socket's receive buffer
# holds without the kernel dropping any (the vehicle asks for 2 MB, mavutil's default is
# about 200 kB; a small datagram takes about 1 kB of it).
IN_FLIGHT = {"vehicle": 256, "companion": 64}
WARMUP = 5000  # datagrams before the RSS baseline (allocator and caches settle)
LOCKSTEP_TIMEOUT_S = 0.02  # a tick the fuzz cost the companion is not a 0.5 s stall
NAN, INF = math.nan, math.inf


@dataclass
class Row:
    endpoint: str
    sent: int = 0
    received: int = 0
    dropped_framing: int = 0
    dropped_signature: int = 0
    refused_values: int = 0
    skipped_valid: int = 0  # random mutations that were valid frames: not sent
    crashes: int = 0
    handler_errors: int = 0
    hostile_applied: int = 0
    rss_growth_mb: float = 0.0
    seconds: float = 0.0

    @property
    def rate(self) -> float:
        return self.sent / self.seconds if self.seconds > 0 else 0.0


def rss_mb() -> float:
    """The process's resident memory now (Linux /proc), else its peak (getrusage)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def split_frames(data: bytes) -> list[bytes]:
    """The MAVLink 2 frames of a datagram (as the vehicle and PX4 pack them)."""
    out, i = [], 0
    while i + 12 <= len(data) and data[i] == mavlink2.PROTOCOL_MARKER_V2:
        n = 12 + data[i + 1] + (13 if data[i + 2] & mavlink2.MAVLINK_IFLAG_SIGNED else 0)
        out.append(data[i:i + n])
        i += n
    return out


class Oracle:
    """Would `data` be taken as whole valid frames (CRC and, with a key, the signature;
    timestamps aside)? The vehicle's own rule, on a parser of its own."""

    def __init__(self, key: bytes | None) -> None:
        self.mav = mavlink2.MAVLink(None)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.allow_unsigned_callback = \
                lambda _m, mid: mid == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS
            self.mav.check_signature = lambda buf, _s, _c: hashlib.sha256(
                key + bytes(buf[:-6])).digest()[:6] == bytes(buf[-6:])

    def valid(self, data: bytes) -> bool:
        m = self.mav
        m.buf, m.buf_index, m.have_prefix_error = bytearray(), 0, False
        m.expected_length = mavlink2.HEADER_LEN_V1 + 2
        try:
            msgs = m.parse_buffer(data)
            left = m.buf_len()
        except Exception:
            return False
        return bool(msgs) and not left and not any(
            isinstance(x, mavlink2.MAVLink_unknown) for x in msgs)


def _packer(key: bytes | None, ident: tuple[int, int], link_id: int = 0) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, *ident)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing_timestamp(time.time() + 1.0)
    return mav


def hostile_to_vehicle(rng: random.Random) -> mavlink2.MAVLink_message:
    """A valid message whose values the vehicle must refuse (it flies armed in OFFBOARD)."""
    m2 = mavlink2
    k = rng.randrange(7)
    if k == 0:
        q, thrust, rates, mask = rng.choice((
            ((NAN, 0, 0, 0), 0.5, (0, 0, 0), 7), ((2.0, 0, 0, 0), 0.5, (0, 0, 0), 7),
            ((0, 0, 0, 0), 0.5, (0, 0, 0), 7), ((1, 0, 0, 0), 5.0, (0, 0, 0), 7),
            ((1, 0, 0, 0), -1.0, (0, 0, 0), 7), ((1, 0, 0, 0), NAN, (0, 0, 0), 7),
            ((1, 0, 0, 0), 0.5, (1e6, 0, 0), 0), ((1, 0, 0, 0), 0.5, (0, -INF, 0), 0),
            ((1, 0, 0, 0), 0.5, (0, 0, 0), 128 | 1), ((1, INF, 0, 0), 0.5, (0, 0, 0), 7)))
        return m2.MAVLink_set_attitude_target_message(
            rng.getrandbits(32), 1, 1, mask, q, *rates, thrust)
    if k == 1:
        c = [0.0] * 8
        c[rng.randrange(4)] = rng.choice((NAN, INF, 3.0, -2.0))
        return m2.MAVLink_set_actuator_control_target_message(
            rng.getrandbits(63), rng.choice((0, 0, 7)), 1, 1, c)
    if k in (2, 3):
        cmd, p = rng.choice((
            (176, (1, 4.9, 0)), (176, (1, 6.7, 0)), (176, (1.5, 4, 6)), (176, (1, 300, 0)),
            (176, (1, NAN, 0)), (176, (1, 4, 6.5)), (400, (0.5,)), (400, (NAN,)),
            (400, (2.0,)), (22, (0, 0, 0, 0, 0, 0, INF)), (22, (0, 0, 0, 0, 0, 0, 1e30)),
            (22, (0, 0, 0, 0, 0, 0, -5.0)), (511, (32.5, 5000)), (511, (32, -7)),
            (511, (32, 1e12)), (511, (NAN, 5000)), (512, (148.5,)), (512, (1e9,)),
            (510, (INF,))))
        p = (*p, *([0.0] * (7 - len(p))))
        return m2.MAVLink_command_long_message(1, 1, cmd, rng.randrange(256), *p)
    if k == 4:
        name, value, kind = rng.choice((
            (b"COM_OF_LOSS_T", 1e9, 9), (b"COM_OF_LOSS_T", NAN, 9), (b"COM_OF_LOSS_T", 5.0, 9),
            (b"COM_OBL_RC_ACT", 4.5, 6), (b"COM_OBL_RC_ACT", 99.0, 6),
            (b"MIS_TAKEOFF_ALT", 1e6, 9), (b"SIM_OF_STREAM_T", -1.0, 9),
            (b"SIM_ATT_CTRL", 1.0, 6), (b"MPC_THR_HOVER", INF, 9)))
        return m2.MAVLink_param_set_message(1, 1, name, value, kind)
    if k == 5:
        main = rng.choice((0, 255, 77))
        return m2.MAVLink_set_mode_message(1, m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                           (main << 16) | (rng.randrange(256) << 24))
    return m2.MAVLink_set_attitude_target_message(
        rng.getrandbits(32), 1, 1, 0, (1, 0, 0, 0), rng.uniform(101, 1e9), 0, 0, 0.5)


def hostile_to_companion(rng: random.Random, t_ms: int) -> mavlink2.MAVLink_message:
    """Telemetry whose values the companion must not fly on (`t_ms`: about the vehicle's
    time now, so that only the values make it hostile)."""
    m2 = mavlink2
    k = rng.randrange(6)
    far = 4_000_000_000
    if k == 0:
        q = rng.choice(((NAN, 0, 0, 0), (0.3, 0, 0, 0), (1, INF, 0, 0), (0, 0, 0, 0)))
        return m2.MAVLink_attitude_quaternion_message(t_ms + 5 * rng.randrange(3), *q,
                                                      0, 0, 0, (0, 0, 0, 0))
    if k == 1:  # far ahead or behind (a stamp a few seconds ahead: see the module docstring)
        return m2.MAVLink_attitude_quaternion_message(
            rng.choice((far, 1, max(1, t_ms - 3000))), 1, 0, 0, 0, 0, 0, 0, (0, 0, 0, 0))
    if k == 2:
        return m2.MAVLink_attitude_quaternion_message(t_ms, 1, 0, 0, 0,
                                                      rng.choice((NAN, INF)), 0, 0, (0,) * 4)
    if k == 3:
        x = rng.choice((NAN, INF, -INF))
        return m2.MAVLink_local_position_ned_message(
            rng.choice((t_ms, far)), x, 0.0, -1.0, 0.0, 0.0, x)
    if k == 4:
        return m2.MAVLink_local_position_ned_message(far, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
    a = rng.choice((NAN, INF))
    return m2.MAVLink_highres_imu_message(
        rng.choice((t_ms * 1000, 1 << 62)), a, 0, a, 0, 0, 0, 0, 0, 0, 1000, 0, 0, 25, 0x1FFF, 0)


class Relay:
    """vehicle <-> companion on loopback, forwarding every genuine datagram unchanged and
    keeping the last genuine frames of each direction (the corpus of mutations and replays).
    The fuzzer sends from this relay's socket."""

    def __init__(self, companion_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.companion = ("127.0.0.1", companion_port)
        self.vehicle: tuple[str, int] | None = None
        self.to_vehicle = self.to_companion = 0  # genuine datagrams forwarded
        self.from_vehicle: deque[bytes] = deque(maxlen=300)
        self.from_companion: deque[bytes] = deque(maxlen=300)
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="fuzz-relay", daemon=True)
        self._t.start()

    @property
    def alive(self) -> bool:
        return self._t.is_alive()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    data, addr = self.sock.recvfrom(65536)
                except TimeoutError:
                    continue
                if addr == self.companion:
                    if self.vehicle is not None:
                        self.sock.sendto(data, self.vehicle)
                        self.to_vehicle += 1
                    self.from_companion.extend(split_frames(data))
                    continue
                self.vehicle = addr
                self.sock.sendto(data, self.companion)
                self.to_companion += 1
                self.from_vehicle.extend(split_frames(data))
        except BaseException as e:  # a dead relay is a crash of the harness: reported
            self.error = e

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.sock.close()


class Fuzzer:
    """Makes the fuzz datagrams for one endpoint, deterministically from `seed`."""

    def __init__(self, seed: int, key: bytes | None, to_vehicle: bool, corpus: deque[bytes],
                 vehicle_time_ms: Callable[[], int]) -> None:
        self.rng = random.Random(seed)
        self.key = key
        self.to_vehicle = to_vehicle
        self.corpus = corpus
        self.t_ms = vehicle_time_ms
        ident = FUZZ_ID if to_vehicle else VEHICLE_ID
        self.plain = _packer(None, ident)
        self.hostile = _packer(key, ident, HOSTILE_LINK_ID)  # correctly signed, if signing
        self.wrong = _packer(WRONG_KEY if key else None, ident, HOSTILE_LINK_ID + 1)
        self.oracle = Oracle(key)
        self.skipped = 0

    def _hostile_msg(self) -> mavlink2.MAVLink_message:
        if self.to_vehicle:
            return hostile_to_vehicle(self.rng)
        return hostile_to_companion(self.rng, self.t_ms())

    def _base(self) -> bytes:
        rng = self.rng
        if self.corpus and rng.random() < 0.7:
            return bytes(rng.choice(self.corpus))
        return bytes(self._hostile_msg().pack(self.hostile))

    def next(self) -> bytes:
        rng = self.rng
        kind = rng.randrange(5)
        if kind == 3:  # valid, hostile values
            return bytes(self._hostile_msg().pack(self.hostile))
        if kind == 4:  # signed junk
            return self._signed_junk()
        for _ in range(100):
            if kind == 0:
                d = rng.randbytes(rng.randrange(301))
            elif kind == 1:
                b = self._base()
                d = b[:rng.randrange(len(b))]
            else:
                d = bytearray(self._base())
                for _ in range(rng.randint(1, 4)):
                    i = rng.randrange(len(d))
                    d[i] ^= 1 << rng.randrange(8)
                d = bytes(d)
            if not self.oracle.valid(d):
                return d
            self.skipped += 1
        return b""

    def _signed_junk(self) -> bytes:
        rng = self.rng
        v = rng.randrange(4)
        if v == 0 and self.corpus and self.key:  # an exact replay of a genuine frame
            # (signed flights only: unsigned, a replay is valid traffic, not junk)
            return bytes(rng.choice(self.corpus))
        if v <= 1:  # the wrong key (no key at all when the flight is unsigned)
            return bytes(self._hostile_msg().pack(self.wrong))
        f = bytearray(self._hostile_msg().pack(self.hostile if self.key else self.wrong))
        if not f[2] & mavlink2.MAVLINK_IFLAG_SIGNED:  # unsigned flight: make it look signed
            f[2] |= mavlink2.MAVLINK_IFLAG_SIGNED
            f += bytes(13)
        if v == 2:
            f[-1 - rng.randrange(6)] ^= 1 << rng.randrange(8)
        else:
            f[-13:] = rng.randbytes(13)
        return bytes(f)


class VehicleWatch:
    """The vehicle's hostile-applied oracle: wraps the autopilot's entry points (on this
    instance only) and checks what they took."""

    def __init__(self, sim: SimVehicle) -> None:
        self.sim = sim
        self.applied = 0
        self.notes: list[str] = []
        a = sim.autopilot
        self._params = dict(a.params)
        self.armed_phase = False
        for name in ("on_attitude_target", "on_actuator_target", "set_mode", "arm", "takeoff",
                     "set_param"):
            setattr(a, name, self._wrap(name, getattr(a, name)))

    def _bad(self, what: str) -> None:
        self.applied += 1
        if len(self.notes) < 10:
            self.notes.append(what)

    def _wrap(self, name: str, fn: Callable) -> Callable:
        def wrapped(*args, **kw):
            r = fn(*args, **kw)
            if self.armed_phase:
                self._check(name, args, r)
            return r
        return wrapped

    def _check(self, name: str, args: tuple, r: object) -> None:
        a = self.sim.autopilot
        if name == "on_attitude_target" and r.accepted:
            q, rates, th = a.sp_q, a.sp_rates, a.sp_thrust_norm
            vals = (*q, *rates, th)
            if (not all(map(math.isfinite, vals)) or abs(math.hypot(*q) - 1.0) > 1e-3
                    or max(map(abs, rates)) > 100.0 or not 0.0 <= th <= 1.0):
                self._bad(f"attitude setpoint {q} {rates} {th}")
        elif name == "on_actuator_target" and r.accepted:
            c = a.sp_controls
            if not all(map(math.isfinite, c)) or max(map(abs, c[:3])) > 1 or not 0 <= c[3] <= 1:
                self._bad(f"actuator setpoint {c}")
        elif name == "set_mode" and r == 0 and tuple(args[1:3]) != (6, 0):
            self._bad(f"mode {args[1:3]}")
        elif name == "arm" and r == 0 and not args[1]:
            self._bad("disarmed")
        elif name == "takeoff" and r == 0:
            self._bad("take-off")
        elif name == "set_param" and r:
            self._bad(f"parameter {args[0]} = {args[1]}")


class CompanionWatch:
    """The companion's hostile-applied oracle: every tick its control step runs on must be
    finite, unit-quaternion and not ahead of the vehicle's clock."""

    def __init__(self, runner: object, sim: SimVehicle) -> None:
        self.sim = sim
        self.applied = 0
        self.notes: list[str] = []
        step = runner._step

        def wrapped(sample, msg, now) -> None:
            if sample.new_tick:
                self._check(sample)
            step(sample, msg, now)

        runner._step = wrapped

    def _check(self, sample) -> None:
        m = sample.meas
        vals = (*m.pos_ned_m, *m.vel_ned_m_s, *m.q_wxyz, *m.omega_frd_rad_s, sample.t_s)
        bad = (not all(map(math.isfinite, vals)) or abs(math.hypot(*m.q_wxyz) - 1.0) > 0.1
               or max(map(abs, m.pos_ned_m)) > 1e3 or sample.t_s > self.sim.t_us * 1e-6 + 1.0)
        if bad:
            self.applied += 1
            if len(self.notes) < 10:
                self.notes.append(f"t={sample.t_s} {m}")


def runner_done(link) -> bool:
    return bool(link.hook.__self__.session.done)


def _dead(sim: SimVehicle) -> bool:
    """The vehicle's loop died (an exception), or stopped without being stopped."""
    return sim.error is not None or (not sim.running and not sim.stopping())


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _phase(name: str, count: int, fuzzer: Fuzzer, send: Callable[[bytes], None],
           consumed: Callable[[], int], forwarded: Callable[[], int],
           alive: Callable[[], bool]) -> tuple[int, float, float]:
    """Send `count` datagrams, at most IN_FLIGHT unread; (sent, seconds, RSS growth MB).
    Stops early, without an error, if the endpoint stops (`alive()` false)."""
    sent = 0
    base_read, base_fwd = consumed(), forwarded()
    t0 = time.perf_counter()
    rss0 = rss_mb()
    warm = min(WARMUP, count // 10)
    deadline = time.monotonic() + 120.0 + count * 1e-3
    while sent < count:
        if sent == warm:
            rss0 = rss_mb()
        d = fuzzer.next()
        if not d:
            continue
        while sent + (forwarded() - base_fwd) - (consumed() - base_read) > IN_FLIGHT[name]:
            if not alive():
                return sent, time.perf_counter() - t0, rss_mb() - rss0
            if time.monotonic() > deadline:
                raise RuntimeError(f"{name}: the endpoint stopped reading")
            time.sleep(0.0002)
        send(d)
        sent += 1
    t_sent = time.perf_counter() - t0
    last, since = -1, time.monotonic()  # let the endpoint read the rest (0.2 s unchanged)
    while alive() and time.monotonic() - since < 0.2:
        left = sent + (forwarded() - base_fwd) - (consumed() - base_read)
        if left <= 0:
            break
        if left != last:
            last, since = left, time.monotonic()
        time.sleep(0.005)
    return sent, t_sent, rss_mb() - rss0


def run_fuzz(count: int, seed: int = 1, signed: bool = True,
             status: Callable[[str], None] | None = None) -> tuple[list[Row], dict]:
    """Fly, fuzz the vehicle with `count` datagrams, then the companion; the two rows and a
    summary (the flight's verdict, notes on anything applied)."""
    status = status or (lambda _s: None)
    tmp = Path(tempfile.mkdtemp(prefix="ude-fuzz-"))
    key_file = None
    if signed:
        key_file = tmp / "key"
        key_file.write_text(KEY.hex())
    port = _free_port()
    relay = Relay(port)
    spec = FlightSpec(connect=f"udpin:127.0.0.1:{port}", mission="hover", duration_s=3600.0,
                      output="attitude", stale_s=LOCKSTEP_STALE_S,
                      signing_key_file=str(key_file) if key_file else None)
    params = resolve_params(None)
    stop = threading.Event()
    state: dict = {"rows": [], "errors": []}
    sims: list[SimVehicle] = []

    def drive(link) -> None:
        try:
            _drive(link)
        except BaseException as e:
            state["errors"].append(repr(e))
        finally:
            stop.set()

    def _drive(link) -> None:
        sim = sims[0]
        vwatch = VehicleWatch(sim)
        cwatch = CompanionWatch(link.hook.__self__, sim)
        if sim.wait_until(lambda s: s.armed and s.mode == "OFFBOARD" and s.t_s > 8.0,
                          120.0) is None:
            raise RuntimeError(f"the vehicle never flew in OFFBOARD: {sim.status_line()}")
        vwatch.armed_phase = True
        params_before = dict(sim.autopilot.params)

        # Phase 1: the vehicle.
        status("fuzzing the vehicle ...")
        k0, fwd0 = sim.counters(), relay.to_vehicle
        fz = Fuzzer(seed, KEY if signed else None, True, relay.from_companion,
                    lambda: sim.t_us // 1000)
        vehicle_addr = sim.local_address
        sent, secs, rss = _phase(
            "vehicle", count, fz, lambda d: relay.sock.sendto(d, vehicle_addr),
            lambda: sim.counters()["rx_datagrams"], lambda: relay.to_vehicle,
            lambda: sim.running)
        k1 = sim.counters()
        d = {n: k1[n] - k0[n] for n in k1}
        changed = [n for n, v in sim.autopilot.params.items() if v != params_before[n]]
        row = Row("vehicle (SimVehicle socket)", sent=sent,
                  received=d["rx_datagrams"] - (relay.to_vehicle - fwd0),
                  skipped_valid=fz.skipped, seconds=secs, rss_growth_mb=rss)
        row.dropped_framing = d["rx_malformed"]
        row.dropped_signature = d["rx_unsigned"] + d["rx_bad_signature"] + d["rx_replayed"]
        row.refused_values = (d["setpoints_rejected"] + d["commands_denied"]
                              + d["params_refused"] + d["rx_ignored"] + d["rx_not_for_us"])
        row.handler_errors = d["rx_handler_errors"]
        row.crashes = int(_dead(sim))
        row.hostile_applied = vwatch.applied + len(changed)
        state["rows"].append(row)
        state["vehicle_notes"] = vwatch.notes + [f"parameter {n} changed" for n in changed]
        state["vehicle_counters"] = d
        if runner_done(link):
            state["failure"] = link.hook.__self__.session.failure
            state["companion_stopped_early"] = True
            return

        # Phase 2: the companion.
        status("fuzzing the companion ...")
        got = [0]
        recv = link._recv_datagram

        def counted():
            data, addr = recv()
            if data:
                got[0] += 1
            return data, addr

        link._recv_datagram = counted
        runner = link.hook.__self__
        c0, s0 = link.counters, dict(link.signing_counters)
        a0 = (runner.session.assembler.rejected, runner.result.unusable_samples,
              runner.session.ignored_messages)
        fz = Fuzzer(seed + 1, KEY if signed else None, False, relay.from_vehicle,
                    lambda: sim.t_us // 1000)
        base_fwd = relay.to_companion
        sent, secs, rss = _phase(
            "companion", count, fz, lambda d: relay.sock.sendto(d, relay.companion),
            lambda: got[0], lambda: relay.to_companion,
            lambda: sim.running and not runner.session.done)
        c1, s1 = link.counters, dict(link.signing_counters)
        a1 = (runner.session.assembler.rejected, runner.result.unusable_samples,
              runner.session.ignored_messages)
        row = Row("companion (Link + OffboardSession)", sent=sent,
                  received=got[0] - (relay.to_companion - base_fwd), skipped_valid=fz.skipped,
                  seconds=secs, rss_growth_mb=rss)
        row.dropped_framing = c1.rx_bad - c0.rx_bad
        row.dropped_signature = s1["rejected"] - s0["rejected"]
        row.refused_values = sum(b - a for a, b in zip(a0, a1, strict=True))
        row.crashes = int(_dead(sim))  # a fail-stop is not a crash: in the summary
        row.hostile_applied = cwatch.applied
        state["rows"].append(row)
        state["companion_notes"] = cwatch.notes
        state["failure"] = runner.session.failure
        state["companion_stopped_early"] = sent < count

    def on_open(link) -> None:
        sim = SimVehicle(f"udpout:127.0.0.1:{relay.port}", scenario=scenario("hover"),
                         vehicle=params.vehicle, lockstep=True, seed=seed,
                         lockstep_timeout_s=LOCKSTEP_TIMEOUT_S, signing_key=KEY if signed
                         else None)
        sim.start()
        sims.append(sim)
        threading.Thread(target=drive, args=(link,), name="fuzz-driver", daemon=True).start()

    res = None
    try:
        res = fly(spec, params, on_link_open=on_open, session_clock="vehicle", stop_event=stop)
    except BaseException as e:  # an exception escaping the companion's loop: a crash
        state["fly_error"] = repr(e)
    finally:
        for sim in sims:
            sim.stop()
        relay.close()
    rows = state["rows"]
    if len(rows) == 2:
        rows[1].crashes += int("fly_error" in state or relay.error is not None)
    if sims and sims[0].error is not None and rows:
        rows[0].crashes = max(rows[0].crashes, 1)
    summary = {
        "signed": signed, "count": count, "seed": seed,
        "verdict": res.verdict.line() if res is not None and res.verdict else None,
        "flight_passed": bool(res is not None and res.passed),
        "errors": state["errors"] + ([repr(relay.error)] if relay.error else [])
        + ([state["fly_error"]] if "fly_error" in state else []),
        "fail_stop": state.get("failure"),
        "companion_stopped_early": state.get("companion_stopped_early", True),
        "vehicle_notes": state.get("vehicle_notes", []),
        "companion_notes": state.get("companion_notes", []),
    }
    return rows, summary


def table(rows: list[Row]) -> str:
    head = ["endpoint", "sent", "received", "dropped: framing", "dropped: signature",
            "refused: values", "crashes", "handler errors", "hostile applied", "RSS growth",
            "rate"]
    body = [[r.endpoint, f"{r.sent}", f"{r.received}", f"{r.dropped_framing}",
             f"{r.dropped_signature}", f"{r.refused_values}", f"{r.crashes}",
             f"{r.handler_errors}", f"{r.hostile_applied}", f"{r.rss_growth_mb:+.1f} MB",
             f"{r.rate:,.0f}/s"] for r in rows]
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(len(head))]
    line = " | ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))
    out = [line, "-" * len(line)]
    out += [" | ".join(c.ljust(w) for c, w in zip(b, widths, strict=True)) for b in body]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=100_000, help="datagrams per endpoint")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--unsigned", action="store_true", help="fly without MAVLink 2 signing")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.count < 1:
        ap.error("--count: expected >= 1")
    t0 = time.perf_counter()
    rows, summary = run_fuzz(a.count, a.seed, not a.unsigned,
                             status=lambda s: print(s, file=sys.stderr, flush=True))
    wall = time.perf_counter() - t0
    if a.json:
        print(json.dumps({"rows": [{**asdict(r), "rate": r.rate} for r in rows],
                          "summary": summary, "wall_s": wall}, indent=2))
    else:
        print(f"fuzz: {a.count} datagrams per endpoint, seed {a.seed}, "
              f"{'signed' if not a.unsigned else 'unsigned'} flight, {wall:.1f} s wall")
        print(table(rows))
        print(f"flight: {summary['verdict']}; fail-stop: {summary['fail_stop']}")
        for key in ("errors", "vehicle_notes", "companion_notes"):
            for note in summary[key]:
                print(f"  {key}: {note}")
        for r in rows:
            if r.rate > 0:
                print(f"  {r.endpoint}: 1,000,000 datagrams would take "
                      f"{1e6 / r.rate / 60:.1f} min at this rate")
    ok = all(r.crashes == 0 and r.hostile_applied == 0 for r in rows) and len(rows) == 2 \
        and not summary["errors"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
