"""The robot contract: every robot driver (rigs.ROBOT_RIGS) passes the same cases.

Open, read, command, the mode changes with no jump, the bounds as the last line of defence, a
lost link that ends in a safe stop, stats and describe. A driver passes these before it is
registered (docs/writing-a-driver.md).
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from rigs import (  # noqa: F401
    RobotRig,
    child_cells_fixture,
    finite,
    robot_rig_fixture,
    short_switch_interval_fixture,
)

from tactcal.devices import (
    ControlMode,
    Describes,
    DeviceError,
    Robot,
    RobotState,
    SafetyStop,
    robot_stats,
)
from tactcal.kinematics import ArmModel

# a measured joint may drift this much while the arm holds still (tracking, encoder noise)
STILL_RAD = 2e-3


def _check_state(st: RobotState, n: int) -> None:
    assert isinstance(st, RobotState)
    assert st.q.shape == (n,) and st.q_cmd.shape == (n,) and finite(st.q) and finite(st.q_cmd)
    assert 0.0 <= st.link <= 1.0 and isinstance(st.link_reason, str)
    assert st.link_reason == "" or st.link < 1.0, "a reason is given only for a link below 1"
    assert np.isfinite(st.host_time) and np.isfinite(st.robot_time)
    json.dumps(st.extra)  # the recorder writes it as JSON


def test_open_then_read_one_cycle_at_a_time(robot_rig: RobotRig) -> None:
    robot = robot_rig.robot
    assert isinstance(robot, Robot)
    assert 0.0 < robot.cycle_s <= 0.1 and robot.n_joints == len(robot_rig.profile.home_q)
    st = robot.open()
    _check_state(st, robot.n_joints)
    assert st.mode is ControlMode.MONITOR
    times = []
    for _ in range(20):
        st = robot.read()
        _check_state(st, robot.n_joints)
        robot.command(st.q_cmd)
        times.append((st.host_time, st.robot_time))
    t = np.array(times)
    assert np.all(np.diff(t, axis=0) >= 0.0), "a clock ran backwards"
    assert t[-1, 0] > t[0, 0] and t[-1, 1] > t[0, 1], "read() did not wait for the next cycle"


def test_in_monitor_mode_a_command_moves_nothing(robot_rig: RobotRig) -> None:
    robot = robot_rig.robot
    q0 = robot.open().q.copy()
    for _ in range(30):
        st = robot.read()
        robot.command(st.q + 0.3)  # ignored: outside POSITION the driver mirrors the arm
    if robot_rig.moves:
        assert np.abs(st.q - q0).max() < STILL_RAD
        assert st.mode is ControlMode.MONITOR


def test_entering_and_leaving_position_control_has_no_jump(robot_rig: RobotRig) -> None:
    robot = robot_rig.robot
    q0 = robot.open().q.copy()
    st = robot.set_mode(ControlMode.POSITION)
    _check_state(st, robot.n_joints)
    assert st.mode is ControlMode.POSITION
    # position control starts from the measured position: holding it moves nothing
    assert np.abs(st.q_cmd - q0).max() < STILL_RAD
    hold = st.q_cmd.copy()
    held = [st.q_cmd.copy()]
    for _ in range(30):
        st = robot.read()
        robot.command(hold)
        held.append(st.q_cmd.copy())
    # what the arm holds never steps (a replay hands back what the live arm held)
    step = np.abs(np.diff(held, axis=0)).max()
    assert step <= ArmModel(robot_rig.profile).limits.v_max * robot.cycle_s * 1.05 + 1e-9
    if robot_rig.moves:
        assert np.abs(st.q - q0).max() < STILL_RAD and np.abs(st.q_cmd - hold).max() < STILL_RAD
        st = robot.set_mode(ControlMode.MONITOR)
        assert st.mode is ControlMode.MONITOR and np.abs(st.q - q0).max() < STILL_RAD


def test_every_command_is_bounded_by_the_driver_itself(robot_rig: RobotRig) -> None:
    if not robot_rig.moves:
        pytest.skip("this driver has no arm to move (commands are only compared)")
    robot = robot_rig.robot
    limits = ArmModel(robot_rig.profile).limits
    robot.open()
    st = robot.set_mode(ControlMode.POSITION)
    start = st.q_cmd.copy()
    # far at once and out of the joint range: the caller is wrong, the driver must not follow
    target = start.copy()
    target[0] += 1.0
    target[-1] = limits.upper[-1] + 1.0
    held = [st.q_cmd.copy()]
    stamps = [st.robot_time]
    for _ in range(100):
        robot.command(target)
        st = robot.read()
        held.append(st.q_cmd.copy())
        stamps.append(st.robot_time)
    q = np.array(held)
    dt = np.maximum(np.diff(stamps), robot.cycle_s)[:, None]
    assert np.all(q >= limits.lower - 1e-9) and np.all(q <= limits.upper + 1e-9)
    speed = np.abs(np.diff(q, axis=0)) / dt
    bad = np.flatnonzero((speed > limits.v_max * 1.05 + 1e-6).any(axis=1))
    if bad.size and robot_rig.known.get("bounds"):
        pytest.xfail(robot_rig.known["bounds"])
    assert bad.size == 0, (f"held command too fast at cycles {bad}: "
                           f"{speed[bad].max(axis=1)} rad/s over {np.diff(stamps)[bad]} s")
    assert q[-1, 0] - start[0] > 1e-3, "the driver did not follow a bounded command at all"


def test_a_lost_link_ends_in_a_safe_stop(robot_rig: RobotRig) -> None:
    if robot_rig.lose_link is None:
        pytest.skip("an in-process driver has no link to lose")
    robot = robot_rig.robot
    robot.open()
    st = robot.set_mode(ControlMode.POSITION)
    hold = st.q_cmd.copy()
    for _ in range(5):
        robot.command(hold)
        robot.read()
    robot_rig.lose_link()
    end = time.monotonic() + 20.0
    with pytest.raises((SafetyStop, DeviceError)) as exc:
        while time.monotonic() < end:
            robot.command(hold)
            robot.read()
    assert str(exc.value), "the operator must be told what happened"
    assert "\n" not in str(exc.value).strip()
    robot.close()  # after the stop, closing is still safe


def test_stats_and_describe_are_json(robot_rig: RobotRig) -> None:
    robot = robot_rig.robot
    robot.open()
    for _ in range(5):
        st = robot.read()
        robot.command(st.q_cmd)
    json.dumps(robot_stats(robot))
    if isinstance(robot, Describes):
        json.dumps(robot.describe())


def test_close_twice_is_safe(robot_rig: RobotRig) -> None:
    robot = robot_rig.robot
    robot.open()
    robot.read()
    robot.close()
    robot.close()
