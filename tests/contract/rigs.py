"""The drivers the contract suite runs over, each as a rig: how to make it, and what it can do.

Adding a driver to the suite is one line in ROBOT_RIGS or SENSOR_RIGS. A family that declares an
emulator (tactcal.devices.Family.robot_emulator / sensor_emulator) needs no code of its own
here: :class:`EmulatedRobot` / :class:`EmulatedSensor` start it through the registry, over a
simulated world, and open the family's driver on the URL the emulator gives.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from _cell_process import CellProcess

from tactcal.devices import ControlMode, DeviceContext, EmulatorOptions
from tactcal.profile import load_robot, load_sensor
from tactcal.recording import STATE_EVENT, McapRecorder, state_record
from tactcal.registry import open_robot, open_sensor, start_emulator
from tactcal.sim.world import SimWorld


@dataclass
class RobotRig:
    """One robot driver under test. ``moves``: commands reach an arm (a replay has none);
    ``lose_link``: cut the link the way it is lost in a cell (None: an in-process driver has no
    link to lose)."""

    robot: object
    profile: object
    moves: bool = True
    lose_link: Callable[[], None] | None = None
    closers: list[Callable[[], None]] = field(default_factory=list)
    # a case this driver is known to fail now, and why (the case reports it as xfail)
    known: dict[str, str] = field(default_factory=dict)

    def close(self) -> None:
        for f in [self.robot.close, *self.closers]:
            f()


@dataclass
class SensorRig:
    """One sensor driver under test; ``world`` (if any) is what the pad feels."""

    sensor: object
    profile: object
    lose_link: Callable[[], None] | None = None
    closers: list[Callable[[], None]] = field(default_factory=list)

    def close(self) -> None:
        for f in [self.sensor.close, *self.closers]:
            f()


def _world(robot_profile: str = "lwr4plus", sensor_profile: str = "myrmex16"):
    """(world, robot profile, sensor profile). Noise none: the contract is about the driver,
    not the simulated arm's imperfections."""
    rp, sp = load_robot(robot_profile), load_sensor(sensor_profile)
    return SimWorld(rp, sp, seed=3, noise="none"), rp, sp


# --------------------------------------------------------------------------- robots


def sim_robot(tmp_path: Path) -> RobotRig:
    world, rp, sp = _world()
    return RobotRig(open_robot("sim://", DeviceContext(rp, sp, world)), rp)


def record_sim_run(path: Path, ticks: int = 120) -> None:
    """A short run of the simulated arm as the live loop records it (the states of open() and
    set_mode() as events, one tick per cycle): what replay:// plays back."""
    world, rp, sp = _world()
    ctx = DeviceContext(rp, sp, world)
    robot, sensor = open_robot("sim://", ctx), open_sensor("sim://", ctx)
    rec = McapRecorder(path)
    rec.metadata({"command": "contract", "robot": {"cycle_s": robot.cycle_s}})
    st = robot.open()
    sensor.open()
    rec.event(st.host_time, STATE_EVENT, "open", state_record(st))
    st = robot.set_mode(ControlMode.POSITION)
    rec.event(st.host_time, STATE_EVENT, ControlMode.POSITION.value, state_record(st))
    target = st.q_cmd + 0.05
    for _ in range(ticks):
        st = robot.read()
        frame = sensor.latest()
        robot.command(target)
        rec.tick(st, frame, target, "contract")
    rec.close()


def replay_robot(tmp_path: Path) -> RobotRig:
    path = tmp_path / "contract.mcap"
    record_sim_run(path)
    profile = load_robot("lwr4plus")
    ctx = DeviceContext(profile, load_sensor("myrmex16"))
    # the end of the recording is its lost link
    return RobotRig(open_robot(f"replay://{path}", ctx), profile, moves=False,
                    lose_link=lambda: None)


class EmulatedRobot:
    """A robot family's driver against the family's own emulator, over a simulated world."""

    def __init__(self, family: str, robot_profile: str, settings: dict | None = None,
                 known: dict[str, str] | None = None, requires: tuple[str, ...] = ()) -> None:
        """``requires``: modules of an optional extra the family's emulator needs (the cases
        are skipped without them)."""
        self.family, self.robot_profile, self.settings = family, robot_profile, settings or {}
        self.known = known or {}
        self.requires = requires
        self.__name__ = f"{family}-emulated"

    def __call__(self, tmp_path: Path) -> RobotRig:
        for module in self.requires:
            pytest.importorskip(module)
        world, rp, sp = _world(self.robot_profile)
        options = EmulatorOptions(rp.cycle_s, settings=self.settings)
        emulator = start_emulator("robot", self.family, world, rp, options)
        try:
            # lenient: a loaded test machine stalls the emulator for cycles at a time
            robot = open_robot(emulator.driver_url(lenient=True),
                               DeviceContext(rp, sp))
        except BaseException:
            emulator.stop()
            raise
        return RobotRig(robot, rp, lose_link=emulator.stop, closers=[emulator.stop],
                        known=self.known)


class ChildCell(CellProcess):
    """``tactcal sim cell --robot-only`` in a child process: the robot family's emulator as
    another computer (:class:`CellProcess`)."""

    def __init__(self, family: str, robot_profile: str, settings: dict) -> None:
        args = ["--robot-only", "--robot-family", family, "--profile", robot_profile,
                "--seed", "3", "--sim-noise", "none", "--parent-pid", str(os.getpid())]
        for key, value in settings.items():
            args += ["--emulator-set", f"robot.{key}={value}"]
        super().__init__(*args, what=f"the {family} cell")


class ChildCellRobot:
    """A robot family's driver against its emulator in a child process (:class:`ChildCell`).
    One cell serves the cases one after another (starting one takes seconds); the lost-link
    case kills it and the next case starts another."""

    cells: dict[str, ChildCell] = {}

    def __init__(self, family: str, robot_profile: str, settings: dict | None = None,
                 requires: tuple[str, ...] = (), url_options: str = "") -> None:
        self.family, self.robot_profile, self.settings = family, robot_profile, settings or {}
        self.requires, self.url_options = requires, url_options
        self.__name__ = f"{family}-child-cell"

    def cell(self) -> ChildCell:
        cell = self.cells.get(self.family)
        if cell is None or not cell.alive:
            cell = self.cells[self.family] = ChildCell(self.family, self.robot_profile,
                                                       self.settings)
        return cell

    def __call__(self, tmp_path: Path) -> RobotRig:
        for module in self.requires:
            pytest.importorskip(module)
        cell = self.cell()
        profile = load_robot(self.robot_profile)
        robot = open_robot(cell.url + self.url_options, DeviceContext(profile,
                                                                      load_sensor("myrmex16")))
        return RobotRig(robot, profile, lose_link=cell.kill)

    @classmethod
    def stop_all(cls) -> None:
        for cell in cls.cells.values():
            cell.stop()
        cls.cells.clear()


def thirdparty_robot(tmp_path: Path) -> RobotRig:
    """The looparm family from outside the tree, installed through its entry point."""
    sys.path.insert(0, str(Path(__file__).parent / "thirdparty"))
    try:
        from install import install
    finally:
        sys.path.pop(0)
    uninstall = install(tmp_path / "site")
    try:
        profile = load_robot("lwr4plus")  # now with the family's looparm: section
        robot = open_robot("looparm://", DeviceContext(profile, load_sensor("myrmex16")))
    except BaseException:
        uninstall()
        raise
    return RobotRig(robot, profile, closers=[uninstall])


# FRI: the emulated KRC judges its quality generously (60 / 90 / 95 misses of 100 for PERFECT /
# OK / BAD): timing on a shared test machine must not decide a contract case
ROBOT_RIGS = [
    sim_robot,
    replay_robot,
    thirdparty_robot,
    EmulatedRobot("fri", "lwr4plus", {"quality_misses": "60,90,95"}),
    # libfranka's link judged over 2 s: a loaded machine stalls franky-sim's MuJoCo for longer
    # than the driver's default 0.5 s
    ChildCellRobot("franka", "fr3", requires=("pylibfranka", "franky_sim", "mujoco"),
                   url_options="?link_timeout=2"),
]


# --------------------------------------------------------------------------- sensors


def sim_sensor(tmp_path: Path) -> SensorRig:
    world, rp, sp = _world()
    return SensorRig(open_sensor("sim://", DeviceContext(rp, sp, world)), sp)


def replay_sensor(tmp_path: Path) -> SensorRig:
    path = tmp_path / "contract.mcap"
    record_sim_run(path)
    profile = load_sensor("myrmex16")
    return SensorRig(open_sensor(f"replay://{path}", DeviceContext(load_robot("lwr4plus"),
                                                                   profile)),
                     profile, lose_link=lambda: None)


class EmulatedSensor:
    """A sensor family's driver against the family's own emulator, over a simulated world."""

    def __init__(self, family: str, sensor_profile: str) -> None:
        self.family, self.sensor_profile = family, sensor_profile
        self.__name__ = f"{family}-emulated"

    def __call__(self, tmp_path: Path) -> SensorRig:
        world, rp, sp = _world(sensor_profile=self.sensor_profile)
        emulator = start_emulator("sensor", self.family, world, sp, EmulatorOptions(sp.period_s))
        try:
            sensor = open_sensor(emulator.driver_url(), DeviceContext(rp, sp))
        except BaseException:
            emulator.stop()
            raise
        return SensorRig(sensor, sp, lose_link=emulator.stop, closers=[emulator.stop])


SENSOR_RIGS = [
    sim_sensor,
    replay_sensor,
    EmulatedSensor("agni", "myrmex16"),
]


def rig_id(rig) -> str:
    return rig.__name__.replace("_", "-")


def finite(a) -> bool:
    return bool(np.all(np.isfinite(np.asarray(a, float))))


# --------------------------------------------------------------------------- fixtures
# (here, not in a conftest.py: the suite's own conftest module is imported by name)


@pytest.fixture(autouse=True, name="short_switch_interval")
def short_switch_interval_fixture():
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # a driver's thread and an emulator's share one interpreter
    yield
    sys.setswitchinterval(old)


@pytest.fixture(scope="session", autouse=True, name="child_cells")
def child_cells_fixture():
    yield
    ChildCellRobot.stop_all()


@pytest.fixture(params=ROBOT_RIGS, ids=rig_id, name="robot_rig")
def robot_rig_fixture(request, tmp_path):
    rig = request.param(tmp_path)
    yield rig
    rig.close()


@pytest.fixture(params=SENSOR_RIGS, ids=rig_id, name="sensor_rig")
def sensor_rig_fixture(request, tmp_path):
    rig = request.param(tmp_path)
    yield rig
    rig.close()
