"""Every fault ends in a safe stop: monitor mode, holding the measured position, a clear message."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tactcal.devices import ControlMode
from tactcal.drivers.sim import SimRobot, SimSensor
from tactcal.errors import SafetyStop
from tactcal.run.procedure import Calibration
from tactcal.sim.world import SimWorld


class FaultyRobot(SimRobot):
    """The simulated arm, with a fault after a number of reads."""

    def __init__(self, *a, after: int, fault: str, **k) -> None:
        super().__init__(*a, **k)
        self.after, self.fault, self.reads = after, fault, 0

    def read(self):
        st = super().read()
        self.reads += 1
        if self.reads > self.after:
            if self.fault == "ctrl-c" and self.reads == self.after + 1:
                raise KeyboardInterrupt  # one press
            if self.fault == "left-command":
                st = dataclasses.replace(st, mode=ControlMode.MONITOR)
            if self.fault == "drive-error":
                st = dataclasses.replace(st, error="drive A3: overtemperature")
        return st


class FaultySensor(SimSensor):
    def __init__(self, *a, after: int, fault: str, **k) -> None:
        super().__init__(*a, **k)
        self.after, self.fault, self.calls = after, fault, 0

    def latest(self):
        fr = super().latest()
        self.calls += 1
        if self.calls > self.after:
            if self.fault == "stale":
                fr = dataclasses.replace(fr, host_time=fr.host_time - 1.0)
            if self.fault == "over-force":
                fr = dataclasses.replace(fr, pressure=fr.pressure * 20)
            if self.fault == "pressed-at-switch" and self.world.mode is ControlMode.POSITION:
                fr = dataclasses.replace(fr, pressure=fr.pressure * 20)  # a hand still pressing
        return fr


def run(profiles, robot_fault=None, sensor_fault=None, after=1500, world_hook=None):
    rp, sp, pp = profiles
    world = SimWorld(rp, sp, seed=1, noise="realistic")
    if world_hook:
        world_hook(world)
    robot = (FaultyRobot(world, rp, 0.004, after=after, fault=robot_fault) if robot_fault
             else SimRobot(world, rp, 0.004))
    sensor = (FaultySensor(world, sp, after=after, fault=sensor_fault) if sensor_fault
              else SimSensor(world, sp))
    cal = Calibration(robot, sensor, rp, sp, pp)
    with pytest.raises(SafetyStop) as exc:
        cal.run()
    return str(exc.value), world, cal


def assert_safe(world, cal):
    assert world.mode is ControlMode.MONITOR  # the arm holds itself
    held = world.commanded_q()
    assert np.max(np.abs(held - world.q)) < 1e-9  # holding where it is: no jump


@pytest.mark.parametrize("fault,needle", [
    ("ctrl-c", "Ctrl-C"), ("left-command", "left command mode"), ("drive-error", "overtemperature"),
])
def test_robot_faults_stop_safely(profiles, fault, needle):
    msg, world, cal = run(profiles, robot_fault=fault)
    assert needle in msg
    assert_safe(world, cal)


@pytest.mark.parametrize("fault,needle", [("stale", "stale"), ("over-force", "over-force")])
def test_sensor_faults_stop_safely(profiles, fault, needle):
    msg, world, cal = run(profiles, sensor_fault=fault)
    assert needle in msg and "\n" not in msg
    assert_safe(world, cal)


def test_over_force_says_whose_it_is(profiles):
    """On the first ticks after teach-in the press is the person's (the hand still on the
    arm); later it is the servo's or the setup's."""
    msg, world, _ = run(profiles, sensor_fault="pressed-at-switch", after=0)
    assert "over-force" in msg and "Let go of the arm" in msg and "servo gains" not in msg
    msg, world, _ = run(profiles, sensor_fault="over-force")  # in EP1
    assert "over-force" in msg and "servo gains" in msg and "Let go" not in msg


def test_lost_contact_stops_safely(profiles):
    def move_tip_after(world):
        step = world.step

        def stepping(dt):
            step(dt)
            if world.time > 6.0:  # during EP1: the object is taken away
                world.tip = world.tip + 0.05 * np.ones(3)
        world.step = stepping
    msg, world, cal = run(profiles, world_hook=move_tip_after)
    assert "contact lost" in msg
    assert_safe(world, cal)


def test_contact_before_start_is_refused(profiles):
    def tip_on_pad(world):
        g_T_s = world.arm.fk(world.q) @ world.e_T_s
        world.tip = (g_T_s @ np.array([0.0, 0.0, -0.001, 1.0]))[:3]  # pressing already
    msg, world, _ = run(profiles, world_hook=tip_on_pad)
    assert "baseline" in msg and "lift the tool" in msg
    assert world.mode is ControlMode.MONITOR


class SaggingRobot(SimRobot):
    """An arm in joint impedance under load: it sits 1 mrad per joint off the set-point it
    holds (the measured joints are not the command)."""

    SAG = 1e-3

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self.commands: list[np.ndarray] = []
        self.held_at_switch: np.ndarray | None = None

    def _state(self):
        st = super()._state()
        return dataclasses.replace(st, q=st.q + self.SAG)

    def set_mode(self, mode):
        st = super().set_mode(mode)
        if mode is ControlMode.POSITION and self.held_at_switch is None:
            self.held_at_switch = st.q_cmd.copy()
        return st

    def command(self, q):
        if self.world.mode is ControlMode.POSITION:
            self.commands.append(np.array(q, float))
        super().command(q)


def test_position_control_starts_from_what_the_arm_holds_not_where_it_sags(profiles):
    """Leaving teach-in, the servo's first command continues the set-point the robot holds;
    the measured joints as the first command would be a step of the arm's sag."""
    rp, sp, pp = profiles
    world = SimWorld(rp, sp, seed=1, noise="realistic")
    robot = SaggingRobot(world, rp, 0.004)
    cal = Calibration(robot, SimSensor(world, sp), rp, sp, pp)
    cal._open()
    cal._set_mode(ControlMode.GRAVITY)
    from tactcal.run.primitives import Hold, TeachIn

    cal._run(TeachIn(pp.teach_in.timeout_s))
    cal._set_mode(ControlMode.POSITION)
    cal._run(Hold(0.02))
    first = robot.commands[0]
    assert np.max(np.abs(first - robot.held_at_switch)) < 1e-4  # a servo step, no more
    assert np.max(np.abs(first - (robot.held_at_switch + SaggingRobot.SAG))) > 5e-4


class SlowSwitchRobot(SimRobot):
    """A switch to position control that takes 0.6 s (FRI's takes about 0.5 s), during which
    the hand lets go and the pad springs 0.2 mm off the tip."""

    def set_mode(self, mode):
        w = self.world
        if mode is ControlMode.POSITION:
            with w.lock:
                n = (w.arm.fk(w.q) @ w.e_T_s)[:3, 2]  # the pad's normal: towards the tip
                gap = 0.0
                while w.contact_force() > 0.0 or gap < 2e-4:
                    dq = w.arm.ik_velocity(w.q, np.concatenate([-1e-5 * n, np.zeros(3)]))
                    w.q = w.q + dq
                    gap = gap + 1e-5 if w.contact_force() == 0.0 else 0.0
                w.time += 0.6
        return super().set_mode(mode)


def test_a_slow_mode_switch_leaves_the_settle_its_whole_grace_for_the_contact(profiles):
    """The phase's clock, and its grace for a contact not yet found, start when the switch is
    done: counted from the last tick before it, a 0.6 s switch spent the grace, and a pad
    0.2 mm off stopped the run at the settle's first tick as 'contact lost'."""
    rp, sp, pp = profiles
    world = SimWorld(rp, sp, seed=1, noise="realistic")
    cal = Calibration(SlowSwitchRobot(world, rp, 0.004), SimSensor(world, sp), rp, sp, pp)
    from tactcal.run.primitives import Hold, TeachIn

    cal._open()
    cal._set_mode(ControlMode.GRAVITY)
    cal._run(TeachIn(pp.teach_in.timeout_s))
    cal._set_mode(ControlMode.POSITION)
    assert world.contact_force() == 0.0
    summary = cal._run(Hold(1.0))  # the servo closes the gap well inside the grace
    assert world.contact_force() > 0.5 * pp.servo.f_des_n
    assert summary["duration_s"] == pytest.approx(1.0, abs=0.01)  # none of it spent switching
