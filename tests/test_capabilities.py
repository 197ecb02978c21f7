"""Optional device capabilities are declared (tactcal.devices), and commands reach devices only
through the registry."""

from __future__ import annotations

import re
from pathlib import Path

from tactcal.devices import ListensOn, ReportsStats, robot_stats
from tactcal.profile import load_robot, load_sensor
from tactcal.registry import DeviceContext, open_robot
from tactcal.sim.world import SimWorld

ROOT = Path(__file__).resolve().parent.parent
RP, SP = load_robot("lwr4plus"), load_sensor("myrmex16")


def test_the_fri_driver_declares_the_port_it_took():
    robot = open_robot("fri://127.0.0.1:0?krc=127.0.0.1", DeviceContext(RP, SP))
    try:
        assert isinstance(robot, ListensOn) and isinstance(robot, ReportsStats)
        host, port = robot.address
        assert host == "127.0.0.1" and port > 0
        assert robot_stats(robot)["url_bind"] == f"127.0.0.1:{port}"
    finally:
        robot.close()
    sim = open_robot("sim://", DeviceContext(RP, SP, world=SimWorld(RP, SP, seed=0)))
    assert not isinstance(sim, ListensOn)


def test_commands_open_devices_through_the_registry_only():
    bad = []
    for path in sorted((ROOT / "tactcal" / "commands").glob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            # a driver's own factory, or a private member of a device object
            if re.search(r"\b(robot|sensor)_from_url\b|\b(robot|sensor)\._[a-z]", line):
                bad.append(f"{path.name}:{n}: {line.strip()}")
    assert not bad, bad


def test_the_emulated_sensor_reads_the_world_at_frame_instants_under_its_lock():
    from tactcal.drivers.agni.emulator import (
        EmulatedSensor,
        SharedSource,
        StillPattern,
        TimedSource,
    )

    world = SimWorld(RP, SP, seed=0)
    assert isinstance(world, TimedSource) and isinstance(world, SharedSource)
    emu = EmulatedSensor(world, profile=SP)
    try:
        assert emu._read_at is not None and emu._lock is world.lock
    finally:
        emu.stop()
    still = StillPattern(SP)
    assert not isinstance(still, TimedSource) and not isinstance(still, SharedSource)
