"""A measurement the arm's physics cannot produce, in a run: a link fault, never a position.

The whole tick loop (a calibration's) drives the real FRI driver against the emulated KRC
over loopback UDP, and the simulated pad feels what the arm does. In contact, one measurement
is altered on its way to the driver (joint 2 reads 0.3 rad off, as in the review's
reproduction): the run ends in a safe stop that names the link, the set-point stays where it
was, the pad's force stays under the cap, and the recording has the packet and the stop.
"""

from __future__ import annotations

import dataclasses
import struct
import sys
import time

import numpy as np
import pytest

from tactcal.devices import ControlMode
from tactcal.drivers.fri import wire
from tactcal.drivers.fri.driver import robot_from_url
from tactcal.drivers.fri.krc_emulator import EmulatedKrc
from tactcal.drivers.sim import SimSensor
from tactcal.errors import SafetyStop
from tactcal.recording import NullRecorder
from tactcal.registry import DeviceContext
from tactcal.run.primitives import Hold, TeachIn
from tactcal.run.procedure import Calibration
from tactcal.sim.world import SimWorld

CYCLE = 0.005
GENEROUS = (60, 90, 95)  # as in test_fri_driver: a loaded machine's timing decides nothing


class LiveSensor(SimSensor):
    """The simulated pad, stamped in the FRI driver's clock (a real sensor's reader would)."""

    def latest(self):
        return dataclasses.replace(super().latest(), host_time=time.monotonic())


class Events(NullRecorder):
    def __init__(self) -> None:
        self.events: list[tuple[str, str, dict | None]] = []
        self.commands: list[np.ndarray] = []

    def tick(self, state, frame, q_cmd, phase) -> None:
        if q_cmd is not None:
            self.commands.append(np.array(q_cmd, float))

    def event(self, host_time: float, kind: str, text: str, data: dict | None = None) -> None:
        self.events.append((kind, text, data))


@pytest.fixture(autouse=True)
def _short_switch_interval():
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    yield
    sys.setswitchinterval(old)


def test_a_glitched_packet_in_contact_stops_the_run_without_moving_the_arm(profiles) -> None:
    rp, sp, pp = profiles
    world = SimWorld(rp, sp, seed=1, noise="realistic")
    krc = EmulatedKrc(world, CYCLE, ("127.0.0.1", 0), quality_misses=GENEROUS)
    robot = robot_from_url("fri://127.0.0.1:0?krc=127.0.0.1&missed=100&handshake_timeout=20",
                           DeviceContext(rp, sp, None))
    krc.remote = robot.address
    rec = Events()
    cal = Calibration(robot, LiveSensor(world, sp), rp, sp, pp, recorder=rec)
    # the world's true force and the set-point the KRC holds, every cycle after the glitch
    after: list[tuple[float, np.ndarray]] = []
    glitched: list[int] = []
    # the glitch comes once the servo holds the contact (a steady force for 25 cycles), not
    # after a fixed count: the longer the wait, the more a slow tick can lose the contact first
    held_cycles, forces_before = [0], []
    send, step = krc._sendto, world.step

    def stepped(dt: float) -> None:
        step(dt)
        if glitched:
            after.append((world.contact_force(), world.commanded_q()))
        elif world.mode is ControlMode.POSITION:
            forces_before.append(world.contact_force())
            held_cycles[0] = held_cycles[0] + 1 if forces_before[-1] > 0.5 else 0

    def altered(data: bytes) -> None:
        if (not glitched and len(data) == wire.MSR_SIZE and world.mode is ControlMode.POSITION
                and held_cycles[0] >= 25):
            buf = bytearray(data)
            v = struct.unpack_from("<f", buf, 216 + 4)[0]  # msrJntPos[1]: joint 2
            struct.pack_into("<f", buf, 216 + 4, v + 0.3)
            glitched.append(wire.header_fields(buf)[0])
            with world.lock:
                after.append((world.contact_force(), world.commanded_q()))
            data = bytes(buf)
        send(data)

    krc._sendto, world.step = altered, stepped
    krc.start()
    try:
        cal._open()
        with pytest.raises(SafetyStop) as info:
            def sequence() -> None:
                cal._set_mode(ControlMode.GRAVITY)
                cal._run(TeachIn(pp.teach_in.timeout_s))
                cal._set_mode(ControlMode.POSITION)
                cal._run(Hold(20.0))  # in contact until the glitch

            cal._execute(sequence)
        assert glitched, (f"the glitch was never sent: {info.value} (forces in position "
                          f"control: {np.round(forces_before[::10], 2).tolist()})")
        msg = str(info.value)
        assert msg.startswith("link fault: joint 2 jumped 0.3"), msg
        assert "holds its last set-point" in msg and "arm is held where it is" not in msg
        forces = np.array([f for f, _ in after])
        held = np.array([q for _, q in after])
        # the set-point the KRC holds moves less than 1 mrad after the glitch
        assert np.abs(held - held[0]).max() < 1e-3
        assert forces.max() <= pp.servo.max_force_n, forces.max()
        assert krc.stats()["state"] == "monitor" and krc.stats()["errors"] == []
        # the recording: the packet that caused the stop (with its phantom joint), then
        # every answer of the hold, each with the pad's force
        stops = [(text, d) for kind, text, d in rec.events if kind == "stop_cycle"]
        assert stops[0][0] == "fault"
        assert stops[0][1]["q"][1] - held[0][1] == pytest.approx(0.3, abs=0.01)
        assert len(stops) > 10 and {t for t, _ in stops[1:]} == {"hold"}
        assert all(d["force_n"] <= pp.servo.max_force_n for _, d in stops)
        assert [k for k, *_ in rec.events].count("fault") == 1
    finally:
        robot.close()
        krc.stop()
