"""MAVProxy (non-interactive, as a router between the vehicle and a pymavlink client)
recognizes the simulated vehicle as a PX4 quadrotor, follows its mode and arming state,
and routes commands and setpoints to it and the answers back."""

from __future__ import annotations

import shutil
import subprocess
import threading
import time
from collections.abc import Callable

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MAVPROXY = shutil.which("mavproxy.py")


class _Output:
    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._t.start()

    def _read(self, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self.lines.append(line.rstrip())

    def wait_for(self, text: str, timeout_s: float = 10.0,
                 every_poll: Callable[[], object] | None = None) -> bool:
        """Wait for a line holding `text`; `every_poll` runs at each look (e.g. a setpoint,
        so the vehicle's offboard-loss failsafe does not trip on a busy machine)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(text in line for line in self.lines):
                return True
            if every_poll is not None:
                every_poll()
            time.sleep(0.05)
        return False


def _stream_until_ack(c, cmd: int, *params: float, timeout_s: float = 5.0):
    """Realtime: send the command, keep streaming setpoints at ~50 Hz until its ack."""
    c.command(cmd, *params)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        c.setpoint(thrust=0.0)
        for m in c.poll(0.02):
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return m
    return None


@pytest.mark.slow
@pytest.mark.skipif(MAVPROXY is None, reason="mavproxy.py not installed")
def test_mavproxy_routes_and_sees_mode_and_arming(sim_factory, companion_factory, udp_port,
                                                   tmp_path):
    c = companion_factory(sysid=1, compid=191)  # the client behind MAVProxy
    proc = subprocess.Popen(
        [MAVPROXY, f"--master=udpin:127.0.0.1:{udp_port}", f"--out=udpout:127.0.0.1:{c.port}",
         "--daemon", "--no-state", "--default-modules=", "--source-system=255"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
        cwd=tmp_path)
    try:
        out = _Output(proc)
        sim = sim_factory(f"udpout:127.0.0.1:{udp_port}")
        assert out.wait_for("Detected vehicle 1:1", 20.0), out.lines
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
                    and m.get_srcComponent() == 1, 10.0, stream=None)
        assert hb is not None, "no HEARTBEAT routed through MAVProxy"
        assert hb.type == mavlink2.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4
        assert out.wait_for("Mode LOITER"), out.lines  # PX4 AUTO.LOITER (Hold)

        ack = _stream_until_ack(c, 176, 1.0, 6.0, 0.0)
        assert ack is not None and ack.result == 0
        assert (ack.target_system, ack.target_component) == (1, 191)
        ack = _stream_until_ack(c, 400, 1.0)
        assert ack is not None and ack.result == 0
        # Armed in OFFBOARD: the setpoint stream goes on while MAVProxy reports it.
        def streaming() -> None:
            c.setpoint(thrust=0.0)

        assert out.wait_for("ARMED", every_poll=streaming), out.lines
        assert out.wait_for("OFFBOARD", every_poll=streaming), out.lines
        s = sim.snapshot()
        assert s.armed and s.mode == "OFFBOARD"

        ack = _stream_until_ack(c, 400, 0.0)
        assert ack is not None and ack.result == 0
        assert out.wait_for("DISARMED"), out.lines
        assert sim.counters()["rx_malformed"] == 0
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        if proc.stdout is not None:
            proc.stdout.close()
