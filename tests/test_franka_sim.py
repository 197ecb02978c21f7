"""The franka:// driver against franky-sim's libfranka server on MuJoCo, through pylibfranka.

franky-sim (an independent implementation of the libfranka protocol) runs in its own process,
``tactcal sim cell --robot-profile fr3``: pylibfranka holds the interpreter lock while it waits,
so a server in the same process would never be served. franky-sim runs at a fraction of real
time on a loaded machine; the run's clock is the robot's (FrankaRobot.clock), so the tests
count robot cycles, not wall seconds.

What franky-sim does not simulate, the cell supplies (drivers/franka/cell.py): the external
wrench and the collision reflex; ``bump_at_s`` hits the tool for the reflex test.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from _cell_process import ENTRY, CellProcess

from tactcal.devices import ControlMode, DeviceContext, DeviceError, SafetyStop
from tactcal.profile import load_robot
from tactcal.registry import open_robot

pytest.importorskip("pylibfranka")
pytest.importorskip("franky_sim")
pytest.importorskip("mujoco")


class Cell(CellProcess):
    """``tactcal sim cell --robot-profile fr3`` as a child process."""

    def __init__(self, seed: int = 3, *settings: str) -> None:
        args = ["--robot-profile", "fr3", "--seed", str(seed)]
        for s in settings:
            args += ["--emulator-set", f"robot.{s}"]
        super().__init__(*args)


def _robot(url: str, **settings):
    profile = load_robot("fr3")
    if settings:
        profile = profile.model_copy(update={"franka": profile.franka.model_copy(update=settings)})
    return open_robot(url, DeviceContext(profile, extra={"max_force_n": 5.0}))


@pytest.fixture(scope="module")
def cell():
    c = Cell(3)
    yield c
    c.stop()


def test_a_session_through_franky_sim(cell):
    r = _robot(cell.url)
    try:
        st = r.open()
        home = np.array(load_robot("fr3").home_q)
        assert st.mode is ControlMode.MONITOR and not st.error
        assert np.abs(st.q - home).max() < 2e-3
        assert 0.0 < st.link <= 1.0 and st.extra["robot_mode"] == "Idle"
        # position control starts at the robot's own set-point, at rest: no jump on entry
        st = r.set_mode(ControlMode.POSITION)
        assert st.mode is ControlMode.POSITION
        q0 = st.q_cmd.copy()
        assert np.abs(q0 - st.q).max() < 2e-3
        goal = q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.05])
        steps = []
        prev = q0
        for _ in range(700):
            st = r.read()
            r.command(goal)
            steps.append(np.abs(st.q_cmd - prev).max())
            prev = st.q_cmd
        assert abs(st.q[6] - goal[6]) < 5e-3 and np.abs(st.q - goal).max() < 5e-3
        assert max(steps) < 0.35 * 1e-3 * 1.01  # never more than the profile's speed a cycle
        # the robot's clock: one cycle per state
        assert st.robot_time > 0.0 and st.host_time > 0.0
        # teach-in: torque control with zero torques; the simulated person pushes the tool
        st = r.set_mode(ControlMode.GRAVITY)
        assert st.mode is ControlMode.GRAVITY
        q_before = st.q.copy()
        for _ in range(400):
            st = r.read()
            r.command(None)
        assert np.abs(st.q - q_before).max() > 1e-4  # the hand moved the arm
        assert np.abs(st.q_cmd - st.q).max() < 0.05  # the follower kept up
        st = r.set_mode(ControlMode.MONITOR)
        assert st.mode is ControlMode.MONITOR and not st.error
        stats = r.stats()
        assert stats["motions"] == 2 and stats["robot_mode"] == "Idle"
        assert stats["current_errors"] == [] and stats["state_wait"] == "select"
        assert stats["last_stop"] == ""
    finally:
        r.close()


@pytest.mark.slow
def test_doctor_against_franky_sim_is_healthy(cell):
    proc = subprocess.run([*ENTRY, "doctor", "--robot", cell.url, "--robot-profile", "fr3",
                           "--json", "--duration", "1"], capture_output=True, text=True,
                          timeout=120)
    doc = json.loads(proc.stdout)
    robot = doc["robot"]
    assert robot["healthy"], proc.stdout + proc.stderr
    assert robot["stats"]["robot_mode"] == "Idle" and robot["stats"]["current_errors"] == []
    assert robot["stats"]["states_received"] > 0.95


@pytest.mark.slow
def test_a_collision_is_a_reflex_and_a_safe_stop_without_recovery():
    c = Cell(4, "bump_at_s=0.3", "bump_force_n=60")
    r = _robot(c.url)
    try:
        st = r.open()
        st = r.set_mode(ControlMode.POSITION)
        hold = st.q_cmd.copy()
        with pytest.raises(SafetyStop) as stop:
            for _ in range(5000):
                st = r.read()
                r.command(hold)
        text = str(stop.value)
        assert "reflex" in text and "cartesian_reflex" in text and "Desk" in text
        assert "does not recover" in text
        # no automatic recovery: the next motion is refused while the robot reports it
        with pytest.raises(DeviceError, match="cartesian_reflex"):
            r.set_mode(ControlMode.POSITION)
    finally:
        r.close()
        final = c.stop()
    # the reflex came from set_collision_behavior's threshold: twice the 5 N cap
    assert final["robot"]["reflexes"] == 1
    assert final["robot"]["upper_force_threshold_n"] == pytest.approx(10.0)


@pytest.mark.slow
def test_a_lost_link_is_a_safe_stop():
    c = Cell(5)
    r = open_robot(c.url + "?link_timeout=0.3", DeviceContext(load_robot("fr3")))
    try:
        st = r.open()
        st = r.set_mode(ControlMode.POSITION)
        for _ in range(50):
            st = r.read()
            r.command(st.q_cmd)
        c.kill()  # the server is gone at once, as a pulled cable
        t0 = time.monotonic()
        with pytest.raises(SafetyStop, match="connection to the robot .* was lost"):
            for _ in range(10000):
                st = r.read()
                r.command(st.q_cmd)
        assert time.monotonic() - t0 < 10.0
    finally:
        r.close()


@pytest.mark.slow
def test_sigterm_during_a_calibration_through_franky_sim_is_a_safe_stop(tmp_path):
    from test_stop_signals import _check_stopped, _run_and_signal

    args = ["calibrate", "--sim", "--wire", "--robot-profile", "fr3", "--seed", "2",
            "-o", "tool.yaml", "--record", "run.mcap"]
    code, err, _ = _run_and_signal(args, tmp_path, signal.SIGTERM, "Settle:", timeout=600)
    _check_stopped(code, err, signal.SIGTERM, tmp_path / "run.mcap")
    assert not (tmp_path / "tool.yaml").exists()
    assert os.path.exists(tmp_path / "run.mcap")


def _rotation_deg(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


@pytest.mark.slow
def test_an_fr3_calibration_through_franky_sim_end_to_end(tmp_path):
    """The issue's command against the cell in its own process, then verify on the same cell.
    Slow: 30-45 s of robot motion take 260-410 s wall here (franky-sim below real time)."""
    from tactcal.result.toolframe import load as load_frame

    c = Cell(1)
    # a loaded machine can stall the cell's simulation > 0.5 s wall: libfranka's link is judged
    # over 2 s here, as in docs/franka.md's runs
    robot = c.url + "?link_timeout=2"
    devices = ["--robot", robot, "--sensor", c.hello["sensor_url"], "--robot-profile", "fr3"]
    try:
        cal = subprocess.run([*ENTRY, "calibrate", *devices, "-o", "frame.yaml",
                              "--record", "run.mcap"], cwd=tmp_path, capture_output=True,
                             text=True, timeout=1800)
        assert cal.returncode == 0, cal.stderr
        assert "Traceback" not in cal.stderr
        truth = np.array(c.hello["truth"]["e_T_s"])  # MuJoCo's, read back by the cell
        T = load_frame(tmp_path / "frame.yaml").T
        err_mm = 1e3 * float(np.linalg.norm(T[:3, 3] - truth[:3, 3]))
        err_deg = _rotation_deg(T, truth)
        print(f"FR3 calibration: {err_mm:.3f} mm, {err_deg:.3f} deg")
        assert err_mm < 0.5 and err_deg < 0.3, cal.stderr
        from tactcal.recording import open_session
        rec = open_session(tmp_path / "run.mcap")
        assert rec.complete and rec.n_ticks > 1000
        ver = subprocess.run([*ENTRY, "verify", "frame.yaml", *devices], cwd=tmp_path,
                             capture_output=True, text=True, timeout=1800)
        print(ver.stdout[-2000:], ver.stderr[-2000:])
        assert ver.returncode == 0, ver.stdout + ver.stderr
    finally:
        final = c.stop()
    assert final["robot"]["reflexes"] == 0


@pytest.mark.slow
def test_the_pads_own_over_force_is_a_safe_stop_through_the_fr3_cell(tmp_path):
    """The procedure's cap at 0.3 N (the least it can be: f_des_n is at most half of it and at
    least the pad's 0.15 N contact), the force at which the simulated person stops pushing: the
    arm's momentum carries the pad past it in teach-in, where the robot's reflex is set for a
    person's push (guiding thresholds), so the pad's own over-force stop ends the run."""
    from tactcal.recording import open_session

    c = Cell(2)
    try:
        run = subprocess.run([*ENTRY, "calibrate", "--robot", c.url + "?link_timeout=2",
                              "--sensor", c.hello["sensor_url"], "--robot-profile", "fr3",
                              "--set", "servo.max_force_n=0.3", "--set", "servo.f_des_n=0.15",
                              "-o", "frame.yaml", "--record", "run.mcap"], cwd=tmp_path,
                             capture_output=True, text=True, timeout=900)
    finally:
        final = c.stop()
    err = " ".join(run.stderr.split())
    print(f"exit {run.returncode}: {err[-600:]}")
    assert run.returncode == 3, err
    assert "over-force" in err and "limit 0.30 N" in err and "in teach-in" in err, err
    assert "let go" in err and "servo gains" not in err  # the hand's press, not the servo's
    assert "Traceback" not in err and "reflex" not in err
    assert not (tmp_path / "frame.yaml").exists()
    s = open_session(tmp_path / "run.mcap")
    assert s.complete and s.n_ticks > 100
    events = [e for e in s.events() if e.kind in ("phase_start", "fault")]
    assert [e.kind for e in events] == ["phase_start", "fault"], [e.text for e in events]
    assert events[0].text == "teach_in" and "over-force" in events[1].text
    stops = [e for e in s.events() if e.kind == "safe_stop"]
    assert len(stops) == 1 and stops[0].data["mode"] == "monitor"
    assert final["robot"]["reflexes"] == 0  # not the robot's reflex
