"""The session over real loopback UDP: against a scripted pymavlink vehicle in this thread, and
against sim_vehicle's SimVehicle in lockstep (reaches ACTIVE, detects a mode drop)."""

from __future__ import annotations

import time

import pytest
from linkfakes import PX4_POSCTL, FakeVehicle

from ude_offboard.config import bundled_params
from ude_offboard.link import Link, OffboardSession, SessionConfig, SessionState, mavlink
from ude_offboard.link.profiles import PX4

VEHICLE = bundled_params().vehicle


class Companion:
    """What the runner does each iteration, minus the controller (idle setpoints)."""

    def __init__(self, link: Link, session: OffboardSession) -> None:
        self.link = link
        self.session = session
        self.samples = 0
        self.frames: list[tuple[str, int, bytes]] = []
        link.hook = lambda d, t, raw, msg: self.frames.append((d, t, raw))

    def step(self, timeout_s: float = 0.005) -> None:
        s = self.session
        msgs = self.link.recv(timeout_s)
        now = time.monotonic()
        sample = None
        for m in msgs:
            sample = s.on_message(m, now) or sample
        if sample is not None:
            self.samples += 1
            for out in s.setpoint(s.idle_command(sample), sample, now):
                self.link.send(out)
        for out in s.tick(now):
            self.link.send(out)

    def run_until(self, pred, max_s: float, between=None) -> bool:
        end = time.monotonic() + max_s
        while time.monotonic() < end:
            if pred():
                return True
            self.step()
            if between is not None:
                between()
        return pred()


def test_session_over_udp_against_scripted_vehicle():
    with Link("udpin:127.0.0.1:0") as clink:
        port = clink.local_address[1]
        with Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1) as vlink:
            v = FakeVehicle()
            session = OffboardSession(PX4, VEHICLE, SessionConfig(stale_s=0.5))
            comp = Companion(clink, session)
            clock = {"tick": time.monotonic(), "hb": 0.0}

            def vehicle_side():
                now = time.monotonic()
                v.failsafe(now)
                for m in vlink.recv(0.0):
                    for reply in v.handle(m, now):
                        vlink.send(reply)
                if now >= clock["hb"]:
                    vlink.send(v.heartbeat())
                    clock["hb"] = now + 1.0
                while clock["tick"] <= now:  # 200 Hz telemetry on the wall clock
                    for m in v.telemetry():
                        vlink.send(m)
                    clock["tick"] += v.dt_s

            assert comp.run_until(lambda: session.active, 8.0, vehicle_side), \
                (session.state, session.failure)
            assert v.armed and v.in_offboard and v.setpoints
            n = len(v.setpoints)
            comp.run_until(lambda: len(v.setpoints) > n + 20, 2.0, vehicle_side)
            assert len(v.setpoints) > n + 20

            v.custom_mode = PX4_POSCTL  # mode drop, seen on the next HEARTBEAT
            assert comp.run_until(lambda: session.done, 2.0, vehicle_side)
            assert session.failure == "mode drop: POSCTL"
            assert [e.text for e in session.events if e.kind == "mode_drop"]

    # every frame went through the hook with its exact bytes, MAVLink 2
    assert {d for d, _, _ in comp.frames} == {"rx", "tx"}
    assert all(raw[0] == 0xFD for _, _, raw in comp.frames)
    c = clink.counters
    assert c.rx_frames == sum(d == "rx" for d, _, _ in comp.frames)
    assert c.tx_frames == sum(d == "tx" for d, _, _ in comp.frames)


def _sim_vehicle_available() -> bool:
    try:
        from sim_vehicle.endpoint import SimVehicle  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not _sim_vehicle_available(), reason="sim_vehicle.endpoint not importable")
@pytest.mark.parametrize("output", ["attitude", "actuator"])
def test_session_reaches_active_against_sim_vehicle_lockstep(output):
    from sim_vehicle.endpoint import SimVehicle

    with Link("udpin:127.0.0.1:0") as clink:
        port = clink.local_address[1]
        sim = SimVehicle(connect=f"udpout:127.0.0.1:{port}", lockstep=True, seed=0,
                         lockstep_timeout_s=0.05)
        with sim:
            session = OffboardSession(PX4, sim.vehicle, SessionConfig(output=output))
            comp = Companion(clink, session)
            assert comp.run_until(lambda: session.active, 15.0), \
                (session.state, session.failure, session.events)
            snap = sim.snapshot()
            assert snap.armed and snap.mode == "OFFBOARD"
            t_active = snap.t_s
            # in lockstep each idle setpoint advances the vehicle one period
            comp.run_until(lambda: sim.snapshot().t_s > t_active + 0.5, 5.0)
            assert session.active and sim.snapshot().t_s > t_active + 0.5

            # mode drop: a ground station switches the vehicle to Hold
            with Link(f"udpout:127.0.0.1:{sim.local_address[1]}", source_system=255,
                      source_component=190) as gcs:
                gcs.send(mavlink.MAVLink_command_long_message(
                    1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, 0, 0, 0, 0))
                assert comp.run_until(lambda: session.done, 5.0), session.state
            assert session.state is SessionState.FAILSTOP
            assert session.failure.startswith("mode drop")
            drops = [e.text for e in session.events if e.kind == "mode_drop"]
            assert drops and "AUTO.LOITER" in drops[0]
            stop_out = session.stop(time.monotonic())
            assert stop_out == []  # fail-stopped: nothing more is sent


@pytest.mark.skipif(not _sim_vehicle_available(), reason="sim_vehicle.endpoint not importable")
def test_clean_stop_lands_sim_vehicle():
    from sim_vehicle.endpoint import SimVehicle

    with Link("udpin:127.0.0.1:0") as clink:
        sim = SimVehicle(connect=f"udpout:127.0.0.1:{clink.local_address[1]}", lockstep=True,
                         seed=0, lockstep_timeout_s=0.05)
        with sim:
            session = OffboardSession(PX4, sim.vehicle, SessionConfig())
            comp = Companion(clink, session)
            assert comp.run_until(lambda: session.active, 15.0), (session.state, session.failure)
            for out in session.stop(time.monotonic()):
                clink.send(out)
            assert comp.run_until(lambda: session.done, 5.0), session.state
            assert session.state is SessionState.STOPPED and session.failure is None
            assert sim.wait_until(lambda s: s.mode == "AUTO.LAND" or not s.armed, 5.0)
            sent = len([f for f in comp.frames if f[0] == "tx"])
            comp.run_until(lambda: False, 0.3)
            assert len([f for f in comp.frames if f[0] == "tx"]) == sent  # nothing after STOPPED
