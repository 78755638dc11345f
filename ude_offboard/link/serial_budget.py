"""What a serial link must carry: the telemetry asked for at the control rate one way, the
setpoints the other (a UART is full duplex: each direction has the whole baud rate).

Per frame: MAVLink 2 framing (10 header + 2 CRC bytes, + 13 with signing) around the
message's full payload (MAVLink 2 trims trailing zeros, so this is the upper bound), and 10
bits per byte on the wire (start, 8 data, stop). The three telemetry messages at 200 Hz need
(63 + 28 + 48 + 3 x 12) x 200 x 10 = 350 kbit/s: ArduPilot's default 57600 baud carries them
at 32 Hz, 115200 at 65 Hz; 460800 or 921600 carry 200 Hz.
"""

from __future__ import annotations

from collections.abc import Sequence

from ude_offboard.link.connection import mavlink

FRAMING_BYTES = 12
SIGNATURE_BYTES = 13
BITS_PER_BYTE = 10  # 8N1
SETPOINT_MESSAGE = {"attitude": "SET_ATTITUDE_TARGET", "actuator": "SET_ACTUATOR_CONTROL_TARGET"}


def frame_bytes(message: str, signed: bool = False) -> int:
    """The largest MAVLink 2 frame of `message` (its name, e.g. "HIGHRES_IMU")."""
    cls = getattr(mavlink, f"MAVLink_{message.lower()}_message")
    return cls.unpacker.size + FRAMING_BYTES + (SIGNATURE_BYTES if signed else 0)


def needed_baud(messages: Sequence[str], rate_hz: float, signed: bool = False) -> float:
    """Bits per second the messages need at `rate_hz` each."""
    return sum(frame_bytes(m, signed) for m in messages) * rate_hz * BITS_PER_BYTE


def check_serial_budget(baud: int, telemetry: Sequence[str], output: str, rate_hz: float,
                        signed: bool) -> str | None:
    """Why `baud` cannot carry the flight's traffic at `rate_hz`, or None when it can."""
    down = needed_baud(telemetry, rate_hz, signed)
    up = needed_baud([SETPOINT_MESSAGE[str(output)]], rate_hz, signed)
    need = max(down, up)
    if need <= baud:
        return None
    per_tick = need / rate_hz
    return (f"{baud} baud carries {', '.join(telemetry)} at {baud / per_tick:.0f} Hz at most; "
            f"{rate_hz:g} Hz needs {need / 1e3:.0f} kbit/s (set the autopilot's serial port "
            "and the URL's baud to 460800 or 921600)")
