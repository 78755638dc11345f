"""The offboard session's command queue: one COMMAND_LONG in flight, resent until answered.

MAVLink clients resend an unanswered command every `retry_s` (PX4 and MAVSDK use 0.5 s) with
the confirmation counter raised; TEMPORARILY_REJECTED is retried the same way; ACCEPTED and
IN_PROGRESS wait (up to `confirm_timeout_s`) for the HEARTBEAT to show the change, because
PX4 accepts a mode switch before it has made it. No I/O: the session sends what `service`
returns and acts on what `on_ack` and `service` report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from ude_offboard.link.connection import mavlink
from ude_offboard.link.profiles import CommandSpec

RESULT_NAMES = {k: v.name.removeprefix("MAV_RESULT_")
                for k, v in mavlink.enums["MAV_RESULT"].items()}


class CommandKind(StrEnum):
    INTERVAL = "interval"  # SET_MESSAGE_INTERVAL: done once ACCEPTED (or arriving at rate)
    MODE = "mode"  # the offboard mode: done once the HEARTBEAT shows it
    ARM = "arm"  # arming: done once the HEARTBEAT shows it
    LAND = "land"  # the clean stop's land command: done once ACCEPTED
    REQUEST = "request"  # REQUEST_MESSAGE: done once the message arrives


class AckOutcome(StrEnum):
    WAITING = "waiting"  # accepted or in progress: the HEARTBEAT is to confirm it
    DONE = "done"  # accepted, and nothing more to wait for
    RETRY = "retry"  # temporarily rejected: resent after retry_s
    FAILED = "failed"  # denied, unsupported, failed, cancelled


@dataclass
class PendingCommand:
    spec: CommandSpec
    kind: CommandKind
    message: str = ""  # for INTERVAL: the message name
    attempts: int = 0
    sent_s: float = -math.inf
    accepted_s: float | None = None  # ACCEPTED or IN_PROGRESS: waiting for confirmation
    last_result: int | None = None
    last_answer: int | None = None  # the latest MAV_RESULT of any attempt

@dataclass(frozen=True)
class Ack:
    command: PendingCommand
    result_name: str
    outcome: AckOutcome
    new_result: bool  # not a repeat of the previous answer (PX4 acks some commands twice)


@dataclass(frozen=True)
class Service:
    """What one `service` call did: a frame to send, or a command that gave up."""

    sent: Any = None
    first_attempt: bool = False
    failed: PendingCommand | None = None
    why: str = ""


class CommandQueue:
    def __init__(self, retry_s: float, max_attempts: int, confirm_timeout_s: float,
                 source_system: int, source_component: int) -> None:
        self.retry_s = retry_s
        self.max_attempts = max_attempts
        self.confirm_timeout_s = confirm_timeout_s
        self.source = (source_system, source_component)
        self.pending: PendingCommand | None = None
        self._queue: list[PendingCommand] = []

    @property
    def busy(self) -> bool:
        return self.pending is not None or bool(self._queue)

    def push(self, spec: CommandSpec, kind: CommandKind, message: str = "") -> None:
        self._queue.append(PendingCommand(spec, kind, message))

    def clear(self) -> None:
        self._queue.clear()
        self.pending = None

    def finish(self, kind: CommandKind | None = None) -> PendingCommand | None:
        """The pending command is done (of `kind`, if given); the next one goes out next."""
        p = self.pending
        if p is None or (kind is not None and p.kind != kind):
            return None
        self.pending = None
        return p

    def on_ack(self, msg: Any, now_s: float) -> Ack | None:
        """A COMMAND_ACK; None when it is not for the pending command or not addressed to us."""
        p = self.pending
        if p is None or msg.command != p.spec.command:
            return None
        ts, tc = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        if (ts and ts != self.source[0]) or (tc and tc != self.source[1]):
            return None
        result = int(msg.result)
        new = result != p.last_result
        p.last_result = p.last_answer = result
        name = RESULT_NAMES.get(result, str(result))
        if result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
            if p.accepted_s is None:  # no resend while confirming, up to confirm_timeout_s
                p.accepted_s = now_s
            done = result == mavlink.MAV_RESULT_ACCEPTED and p.kind in (CommandKind.INTERVAL,
                                                                       CommandKind.LAND)
            outcome = AckOutcome.DONE if done else AckOutcome.WAITING
        elif result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
            p.sent_s = now_s  # retry after retry_s, if attempts remain
            outcome = AckOutcome.RETRY
        else:
            outcome = AckOutcome.FAILED
            self.pending = None
        return Ack(p, name, outcome, new)

    def service(self, now_s: float, target: tuple[int, int]) -> Service:
        """Send the next command, or resend the pending one when it is due."""
        p = self.pending
        if p is None:
            if not self._queue:
                return Service()
            p = self.pending = self._queue.pop(0)
        if p.accepted_s is not None:
            if now_s - p.accepted_s < self.confirm_timeout_s:
                return Service()
            due = True  # accepted but never confirmed: unanswered
        else:
            due = now_s - p.sent_s >= self.retry_s
        if not due:
            return Service()
        if p.attempts >= self.max_attempts:
            self.pending = None
            if p.accepted_s is not None:
                why = "accepted but not confirmed"
            elif p.last_answer is not None:  # the vehicle's own answer, e.g. TEMPORARILY_REJECTED
                why = RESULT_NAMES.get(p.last_answer, str(p.last_answer))
            else:
                why = "unanswered"
            return Service(failed=p, why=why)
        p.attempts += 1
        p.sent_s = now_s
        p.accepted_s = None
        p.last_result = None
        msg = mavlink.MAVLink_command_long_message(
            target[0], target[1], p.spec.command, p.attempts - 1, *p.spec.params)
        return Service(sent=msg, first_attempt=p.attempts == 1)
