"""The vehicle's answers to ground stations and companions: commands, parameters, the
mission count, time sync, ping and the deprecated SET_MODE, as PX4 gives them
(docs/px4-compat.md).

- COMMAND_LONG and COMMAND_INT for this vehicle: each gets a COMMAND_ACK to its sender,
  UNSUPPORTED for a command the vehicle does not know and FAILED for one whose fields no
  check foresaw; a command that asks for a message (SET/GET_MESSAGE_INTERVAL,
  REQUEST_MESSAGE, ...) gets it after the ack. Every parameter the vehicle uses is
  range-checked: a mode, message id or arm flag that is not a whole number in its range,
  an infinite take-off altitude or an interval that is neither -1, 0 nor a positive
  int32 is DENIED with a STATUSTEXT, never truncated into another value (4.9 is not
  AUTO.LAND). Where PX4 gives a value a meaning it is kept: NAV_TAKEOFF's NaN altitude means
  MIS_TAKEOFF_ALT, its param7 is AMSL (docs/px4-compat.md §3).
- PARAM_REQUEST_LIST / _READ / PARAM_SET: the PARAM protocol over the autopilot's
  parameter set, integers encoded bytewise (PX4) or cast to float (ArduPilot); a PARAM_SET
  out of the parameter's range, or of a safety parameter while armed, is refused: it
  answers with the unchanged value and a STATUSTEXT (docs/px4-compat.md §8).
- MISSION_REQUEST_LIST: no mission (count 0). TIMESYNC and PING requests are answered;
  SET_MODE switches modes as DO_SET_MODE does, without an ack (it has no command to
  acknowledge); HEARTBEAT needs nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle import autopilot as ap
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.autopilot_params import param_from_wire, param_to_wire
from sim_vehicle.telemetry import ORIGIN_ALT_M, Streams, Telemetry
from sim_vehicle.wire import for_us

Message = mavlink2.MAVLink_message
Params = tuple[float, float, float, float, float, float, float]
Answer = tuple[int, Message | None]  # MAV_RESULT, and the message to send after the ack
MAX_TAKEOFF_ALT_M = 100.0  # NAV_TAKEOFF above this (relative to the origin) is DENIED
MAX_MSG_ID = (1 << 24) - 1  # MAVLink 2 message ids are 24 bits
MAX_INTERVAL_US = (1 << 31) - 1  # MESSAGE_INTERVAL.interval_us is an int32
WARN_INTERVAL_S = 1.0  # a refusal's STATUSTEXT: at most one per vehicle second


def _whole(x: float, lo: int, hi: int) -> int | None:
    """`x` as an int if it is a whole number in lo..hi, else None (a float field carrying an
    integer is exact up to 2^24)."""
    if not math.isfinite(x) or x != int(x) or not lo <= x <= hi:
        return None
    return int(x)


def _param_id(m: Message) -> str:
    name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
    return name.rstrip("\x00")


class GcsProtocol:
    """Answers messages at vehicle time `t_us`; `send` queues a reply, `flush_events` sends
    the autopilot's pending STATUSTEXTs (right after a command's ack and answer)."""

    def __init__(self, autopilot: Autopilot, telemetry: Telemetry, streams: Streams,
                 counters: dict[str, int], send: Callable[[Message], None],
                 flush_events: Callable[[], None]) -> None:
        self._ap = autopilot
        self._telemetry = telemetry
        self._streams = streams
        self._counters = counters
        self._send = send
        self._flush_events = flush_events
        self._param_names = sorted(autopilot.specs)
        self._last_warn_t = -math.inf
        self._warns_held = 0

    def handlers(self) -> dict[int, Callable[[Message, int], None]]:
        return {
            mavlink2.MAVLINK_MSG_ID_COMMAND_LONG: self.on_command_long,
            mavlink2.MAVLINK_MSG_ID_COMMAND_INT: self.on_command_int,
            mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self.on_param_request_list,
            mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self.on_param_request_read,
            mavlink2.MAVLINK_MSG_ID_PARAM_SET: self.on_param_set,
            mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self.on_mission_request_list,
            mavlink2.MAVLINK_MSG_ID_TIMESYNC: self.on_timesync,
            mavlink2.MAVLINK_MSG_ID_PING: self.on_ping,
            mavlink2.MAVLINK_MSG_ID_SET_MODE: self.on_set_mode,
            mavlink2.MAVLINK_MSG_ID_HEARTBEAT: self.on_heartbeat,
        }

    def on_command_long(self, m: Message, t_us: int) -> None:
        if for_us(m, self._counters):
            p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
            self._command_answered(m, m.command, p, t_us)

    def on_command_int(self, m: Message, t_us: int) -> None:
        if for_us(m, self._counters):
            p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
            self._command_answered(m, m.command, p, t_us)

    def _ack(self, m: Message, command: int, result: int) -> None:
        self._send(mavlink2.MAVLink_command_ack_message(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def _command_answered(self, m: Message, cmd: int, p: Params, t_us: int) -> None:
        """Every command gets its COMMAND_ACK, even one whose fields no check foresaw."""
        try:
            self._command(m, cmd, p, t_us)
        except Exception:
            self._counters["rx_handler_errors"] += 1
            self._ack(m, cmd, ap.FAILED)

    def _command(self, m: Message, cmd: int, p: Params, t_us: int) -> None:
        self._counters["commands"] += 1
        answer = self._answer(cmd, p, t_us)
        if answer is None:
            self._counters["commands_unsupported"] += 1
            answer = (ap.UNSUPPORTED, None)
        result, after = answer
        if result == ap.DENIED:
            self._counters["commands_denied"] += 1
        self._ack(m, cmd, result)
        if after is not None:
            self._send(after)
        self._flush_events()

    def _answer(self, cmd: int, p: Params, t_us: int) -> Answer | None:
        """The result of command `cmd`, and what to send after its ack; None for a command
        the vehicle does not know."""
        a = self._ap
        t = t_us * 1e-6
        if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                return self._deny(cmd, f"param1 {p[0]:g} is neither 0 nor 1")
            return a.arm(t, p[0] == 1.0, force=p[1] == ap.FORCE_DISARM_MAGIC), None
        if cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            base, main, sub = _whole(p[0], 0, 255), _whole(p[1], 0, 255), _whole(p[2], 0, 255)
            if base is None or main is None or sub is None:
                return self._deny(cmd, f"mode {p[0]:g} {p[1]:g} {p[2]:g} not whole numbers")
            if not base & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return self._deny(cmd, "no custom mode flag")
            return a.set_mode(t, main, sub), None
        if cmd == mavlink2.MAV_CMD_NAV_TAKEOFF:
            rel = None if math.isnan(p[6]) else p[6] - ORIGIN_ALT_M  # NaN: MIS_TAKEOFF_ALT
            if rel is not None and not 0.0 < rel <= MAX_TAKEOFF_ALT_M:
                # below the origin, beyond any sane indoor flight, or infinite
                return self._deny(cmd, f"altitude {p[6]:g} m AMSL out of range")
            return a.takeoff(t, rel), None
        if cmd == mavlink2.MAV_CMD_NAV_LAND:
            return a.land(t), None
        if cmd == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return a.return_to_launch(t), None
        if cmd == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(p[0], p[1], t_us)
        if cmd == mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = _whole(p[0], 0, MAX_MSG_ID)
            if mid is None:
                return self._deny(cmd, f"message id {p[0]:g}")
            if not self._streams.known(mid):
                return ap.UNSUPPORTED, None
            return ap.ACCEPTED, self._streams.interval_message(mid)
        if cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            mid = _whole(p[0], 0, MAX_MSG_ID)
            if mid is None:
                return self._deny(cmd, f"message id {p[0]:g}")
            msg = self._telemetry.message(mid, t_us)
            return (ap.UNSUPPORTED, None) if msg is None else (ap.ACCEPTED, msg)
        if cmd == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return ap.ACCEPTED, self._telemetry.autopilot_version(t_us)
        if cmd == mavlink2.MAV_CMD_GET_HOME_POSITION:
            return ap.ACCEPTED, self._telemetry.home_position(t_us)
        return None

    def _deny(self, cmd: int, why: str) -> Answer:
        """DENIED, with a STATUSTEXT after the ack saying which value was refused."""
        self.warn(f"Command {cmd} denied: {why}")
        return ap.DENIED, None

    def warn(self, text: str) -> None:
        """A refusal's STATUSTEXT, at most one per vehicle second with the count held back
        since the last: a flood of bad commands must not become a flood of text."""
        t = self._ap.t_s
        if t - self._last_warn_t >= WARN_INTERVAL_S:
            n, self._warns_held, self._last_warn_t = self._warns_held, 0, t
            self._ap.events.add(ap.SEV_WARNING, f"{text} (+{n})" if n else text)
        else:
            self._warns_held += 1
            self._counters["statustext_suppressed"] += 1

    def _set_interval(self, msg_id: float, interval_us: float, t_us: int) -> Answer:
        mid = _whole(msg_id, 0, MAX_MSG_ID)
        if mid is None:
            return self._deny(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, f"message id {msg_id:g}")
        if not self._streams.known(mid):
            return ap.UNSUPPORTED, None
        if not (interval_us in (-1.0, 0.0) or 0.0 < interval_us <= MAX_INTERVAL_US):
            return self._deny(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                              f"interval {interval_us:g} us")
        self._streams.set_interval(mid, interval_us, t_us)
        return ap.ACCEPTED, self._streams.interval_message(mid)

    def _param_value(self, name: str) -> Message:
        a = self._ap
        spec = a.specs[name]
        return mavlink2.MAVLink_param_value_message(
            name.encode(), param_to_wire(spec.kind, a.params[name], a.stack.param_bytewise),
            spec.kind,
            len(self._param_names), self._param_names.index(name))

    def on_param_request_list(self, m: Message, t_us: int) -> None:
        if for_us(m, self._counters):
            for name in self._param_names:
                self._send(self._param_value(name))

    def on_param_request_read(self, m: Message, t_us: int) -> None:
        if not for_us(m, self._counters):
            return
        name = _param_id(m)
        if m.param_index >= 0:
            if m.param_index >= len(self._param_names):
                return
            name = self._param_names[m.param_index]
        if name in self._ap.specs:
            self._send(self._param_value(name))

    def on_param_set(self, m: Message, t_us: int) -> None:
        if not for_us(m, self._counters):
            return
        name = _param_id(m)
        spec = self._ap.specs.get(name)
        if spec is None:
            return
        value = param_from_wire(spec.kind, m.param_value, self._ap.stack.param_bytewise)
        if self._ap.set_param(name, value):
            self._counters["params_set"] += 1
            if name == "SIM_TLM_MAX_HZ":
                self._streams.set_max_hz(value)
        else:
            self._counters["params_refused"] += 1
            why = "refused while armed" if spec.armed_locked and self._ap.armed and \
                spec.accepts(value) else f"value {value:g} rejected"
            self.warn(f"Param {name}: {why}")
        self._send(self._param_value(name))  # the (possibly unchanged) current value

    def on_mission_request_list(self, m: Message, t_us: int) -> None:
        if for_us(m, self._counters):
            self._send(mavlink2.MAVLink_mission_count_message(
                m.get_srcSystem(), m.get_srcComponent(), 0, getattr(m, "mission_type", 0)))

    def on_timesync(self, m: Message, t_us: int) -> None:
        if m.tc1 != 0 or not for_us(m, self._counters, component=False):
            return  # an answer (tc1 set), or a request for another system
        fields = {"tc1": t_us * 1000, "ts1": m.ts1}
        cls = mavlink2.MAVLink_timesync_message
        if "target_system" in cls.fieldnames:  # newer definitions address the answer
            fields.update(target_system=m.get_srcSystem(), target_component=m.get_srcComponent())
        self._send(cls(**fields))

    def on_ping(self, m: Message, t_us: int) -> None:
        # A request has target 0/0; the answer echoes time_usec and seq to the sender.
        if m.target_system == 0 and m.target_component == 0:
            self._send(mavlink2.MAVLink_ping_message(m.time_usec, m.seq, m.get_srcSystem(),
                                                     m.get_srcComponent()))

    def on_set_mode(self, m: Message, t_us: int) -> None:
        # The deprecated SET_MODE (legacy ground stations): PX4 treats it as DO_SET_MODE.
        if not for_us(m, self._counters, component=False):
            return
        if m.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._counters["commands"] += 1
            if self._ap.set_custom_mode(t_us * 1e-6, m.custom_mode) \
                    == ap.DENIED:  # no ack to carry it: counted
                self._counters["commands_denied"] += 1

    def on_heartbeat(self, m: Message, t_us: int) -> None:
        """A peer's heartbeat: nothing to answer (handled, so not counted as ignored)."""
