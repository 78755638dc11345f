"""Offboard setpoints from the wire into the autopilot, and the signal that ends a lockstep
tick.

SET_ATTITUDE_TARGET (with its MAVLink 2 extension `thrust_body`, which pymavlink's
definition lacks) and SET_ACTUATOR_CONTROL_TARGET go to the autopilot, which accepts or
rejects them by PX4's rules (autopilot.py). Rejections are reported in STATUSTEXT at most
once per vehicle second, with the count since the last one. An accepted setpoint ends the
lockstep wait (`advanced`) unless it is a copy of one that already did (the same non-zero
time stamp: a duplicating router, a resend), so copies keep offboard alive but cannot run
the vehicle ahead of its companion (docs/design.md §10).
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import autopilot as ap
from sim_vehicle.autopilot import Autopilot, SetpointResult
from sim_vehicle.telemetry import statustext
from sim_vehicle.wire import for_us

Message = mavlink2.MAVLink_message
# SET_ATTITUDE_TARGET's payload as pymavlink defines it: up to thrust_body (excluded).
SAT_BASE_LEN = mavlink2.MAVLink_set_attitude_target_message.unpacker.size
REJECT_TEXT_INTERVAL_S = 1.0


def thrust_body(m: Message) -> tuple[float, float, float]:
    """SET_ATTITUDE_TARGET.thrust_body: pymavlink's field where its definition has it, else
    the three floats after the base payload of the frame pymavlink checked; zero when the
    sender trimmed them (MAVLink 2 drops trailing zero bytes)."""
    tb = getattr(m, "thrust_body", None)
    if tb is not None:
        return tuple(tb)
    buf = m.get_msgbuf()
    if len(buf) < mavlink2.HEADER_LEN_V2 or buf[0] != mavlink2.PROTOCOL_MARKER_V2:
        return (0.0, 0.0, 0.0)
    start = mavlink2.HEADER_LEN_V2
    payload = bytes(buf[start:start + buf[1]]).ljust(SAT_BASE_LEN + 12, b"\0")
    return struct.unpack_from("<3f", payload, SAT_BASE_LEN)


class SetpointIntake:
    """Hands setpoints to the autopilot and counts them in `counters`."""

    def __init__(self, autopilot: Autopilot, counters: dict[str, int],
                 send: Callable[[Message], None]) -> None:
        self._ap = autopilot
        self._counters = counters
        self._send = send
        self.advanced = False  # an accepted setpoint that ends the tick arrived
        self._advanced_stamps: deque[int] = deque(maxlen=8)  # stamps that advanced a tick
        self._last_reject_text_t = -1e9
        self._rejects_since_text = 0

    def handlers(self) -> dict[int, Callable[[Message, int], None]]:
        """SET_ACTUATOR_CONTROL_TARGET only where the flight stack still takes it: PX4 >=
        1.14 ignores it entirely, no reply and no offboard signal (docs/px4-compat.md §5),
        so it is then counted in `rx_ignored` as any message without a handler."""
        out = {mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self.on_attitude_target,
               mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self.on_position_target}
        if self._ap.stack.accepts_actuator_target:
            out[mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET] = self.on_actuator_target
        return out

    def on_attitude_target(self, m: Message, t_us: int) -> None:
        if not for_us(m, self._counters):
            return
        t_s = t_us * 1e-6
        mask = m.type_mask
        r = self._ap.on_attitude_target(
            t_s, mask, tuple(m.q), (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate),
            m.thrust, thrust_body(m) if mask & ap.TM_THRUST_BODY else None)
        self._result(r, m.time_boot_ms, t_s)

    def on_position_target(self, m: Message, t_us: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (PX4's loops' position controller, px4_position.py)."""
        if not for_us(m, self._counters):
            return
        t_s = t_us * 1e-6
        r = self._ap.on_position_target(t_s, m.coordinate_frame, m.type_mask, (m.x, m.y, m.z),
                                        (m.vx, m.vy, m.vz), (m.afx, m.afy, m.afz), m.yaw,
                                        m.yaw_rate)
        self._result(r, m.time_boot_ms, t_s)

    def on_actuator_target(self, m: Message, t_us: int) -> None:
        if not for_us(m, self._counters):
            return
        t_s = t_us * 1e-6
        r = self._ap.on_actuator_target(t_s, m.group_mlx, tuple(m.controls))
        self._result(r, m.time_usec // 1000, t_s)

    def _result(self, r: SetpointResult, stamp_ms: int, t_s: float) -> None:
        c = self._counters
        if r.accepted:
            c["setpoints_accepted"] += 1
            if stamp_ms == 0 or stamp_ms not in self._advanced_stamps:
                self.advanced = True
                if stamp_ms:
                    self._advanced_stamps.append(stamp_ms)
            else:
                c["setpoints_repeated"] += 1
            return
        c["setpoints_rejected"] += 1
        self._rejects_since_text += 1
        if t_s - self._last_reject_text_t >= REJECT_TEXT_INTERVAL_S:
            self._send(statustext(ap.SEV_WARNING, f"Offboard setpoint rejected: {r.reason} "
                                                  f"({self._rejects_since_text})"))
            self._last_reject_text_t = t_s
            self._rejects_since_text = 0
        else:
            c["statustext_suppressed"] += 1
