"""The FRI driver against the emulated KRC, over real UDP on loopback, over the SimWorld.

These tests are about the protocol (handshake, rejections, faults, Ctrl-C),
not about this machine's speed, which on a shared, loaded test machine is
anything. So the emulator runs at 5 ms with generous quality thresholds (it
falls back on timing only when almost every answer of the last 100 is
missing), the driver allows 100 missing cycles, and every fault is injected at
a known point, never hoped for. Timing is measured by ``tactcal bench loop``.
"""

from __future__ import annotations

import select
import signal
import socket
import struct
import sys
import time

import numpy as np
import pytest

from tactcal.devices import ControlMode
from tactcal.drivers.fri import handshake as hs
from tactcal.drivers.fri import wire
from tactcal.drivers.fri.driver import robot_from_url
from tactcal.drivers.fri.krc_emulator import EmulatedKrc, KrcFaults, start_emulated_krc
from tactcal.drivers.sim import SimSensor
from tactcal.errors import DeviceError, InputError, SafetyStop
from tactcal.kinematics import ArmModel
from tactcal.perception.tactile import FeatureExtractor
from tactcal.profile import load_robot, load_sensor
from tactcal.registry import DeviceContext, UrlError
from tactcal.sim.world import SimWorld

CYCLE = 0.005
# misses per 100 for PERFECT / OK / BAD: a loaded machine stalls this process for tens of
# cycles at a time, so timing must never decide a protocol test (the strict default is 1 / 5 / 20)
GENEROUS = (60, 90, 95)
MISSED = 100  # cycles without a packet that end a run (0.5 s)
RP = load_robot("lwr4plus")
SP = load_sensor("myrmex16")
LIMITS = ArmModel(RP).limits


class Rig:
    def __init__(self, url_extra: str = "", krc_port: bool = False, seed: int = 0,
                 faults: KrcFaults | None = None, missed: int = MISSED,
                 start: bool = True) -> None:
        self.world = SimWorld(RP, SP, seed=seed, noise="realistic")
        self.krc = EmulatedKrc(self.world, CYCLE, ("127.0.0.1", 0), faults,
                               quality_misses=GENEROUS)
        krc = f"127.0.0.1:{self.krc.address[1]}" if krc_port else "127.0.0.1"
        self.robot = robot_from_url(
            f"fri://127.0.0.1:0?krc={krc}&missed={missed}&handshake_timeout=20{url_extra}",
            DeviceContext(RP, SP, None))
        self.krc.remote = self.robot.address
        if start:
            self.krc.start()

    def close(self) -> None:
        self.robot.close()
        self.krc.stop()

    def cycles(self, n: int, q: np.ndarray | None = None) -> None:
        for _ in range(n):
            st = self.robot.read()
            self.robot.command(st.q_cmd if q is None else q)


@pytest.fixture(autouse=True)
def _short_switch_interval():
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # two threads of one process share the GIL
    yield
    sys.setswitchinterval(old)


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def _assert_clean(krc: EmulatedKrc) -> None:
    s = krc.stats()
    assert s["errors"] == [], s["errors"]
    assert all(j < 1e-4 for j in s["entry_jumps"]), s["entry_jumps"]
    assert s["max_cmd_speed"] <= LIMITS.v_max * 1.01
    assert s["mirror_errors"] == 0


def _wait_krc(krc: EmulatedKrc, key: str, value: object, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while krc.stats()[key] != value:
        assert time.monotonic() < end, f"emulator {key} stayed {krc.stats()[key]!r}"
        time.sleep(0.01)


# --------------------------------------------------------------------------- handshake


def test_monitor_command_monitor_with_mirroring_and_bounded_commands(rig: Rig) -> None:
    robot, krc = rig.robot, rig.krc
    st = robot.open()
    assert st.mode is ControlMode.MONITOR and robot.cycle_s == pytest.approx(CYCLE)
    assert abs(st.host_time - time.monotonic()) < 1.0 and st.power_on and st.error == ""
    robot.command(st.q_cmd)
    st2 = robot.read()
    assert st2.robot_time > st.robot_time  # the KRC's clock
    assert st2.extra["seq"] != st.extra["seq"] and "answer_rate" in st2.extra
    rig.cycles(40, q=np.full(7, 2.0))  # monitor mode: whatever we ask, the driver mirrors
    assert krc.stats()["state"] == "monitor" and krc.stats()["commands"] == 0

    st = robot.set_mode(ControlMode.POSITION)
    assert st.mode is ControlMode.POSITION
    s = krc.stats()
    assert s["state"] == "command" and s["krl_state"] == "command" and s["ack"] == 1
    assert s["strategy"] == hs.STRATEGY_JNT_IMP
    flags = robot.stats()["cmd_flags"]
    assert flags == wire.FLAG_JNTPOS | wire.FLAG_JNTSTIFF | wire.FLAG_JNTDAMP

    # ask for a far, out-of-limits pose at once: the first answer is still the KRC's own
    # command, and every later one is bounded
    start = st.q_cmd.copy()
    target = start + np.array([1.0, 0, 0, 0, 0, 0, 5.0])
    robot.command(target)
    sent = np.array(robot._tx["jntPos"], float)  # the packet just sent, as bytes on the wire
    assert np.abs(sent - st.q_cmd).max() < 1e-6
    for _ in range(150):  # the KRC reports T1: its limits (0.5 rad/s^2) apply
        st = robot.read()
        robot.command(target)
    s = krc.stats()
    # the KRC saw no jump either: its first command taken was its own, even if an answer was late
    assert len(s["entry_jumps"]) == 1 and s["entry_jumps"][0] < 1e-4, (s["entry_jumps"], s["late"])
    moved = st.q_cmd - start
    assert moved[0] > 0.01 and np.all(st.q_cmd <= LIMITS.upper + 1e-6)
    assert robot.stats()["commands_cut"] > 0
    assert robot.stats()["cmd_flags"] == flags  # never changed inside command mode

    st = robot.set_mode(ControlMode.MONITOR)
    s = krc.stats()
    assert s["state"] == "monitor" and s["ack"] == 0 and s["fell_back"] == 0
    rig.cycles(20)
    _assert_clean(krc)
    assert krc.stats()["krl_state"] == "ready"

    # and again: the handshake re-arms
    robot.set_mode(ControlMode.POSITION)
    assert krc.stats()["state"] == "command"
    robot.set_mode(ControlMode.MONITOR)
    _assert_clean(krc)


def test_a_late_first_answer_in_command_mode_is_not_followed_by_a_jump(rig: Rig) -> None:
    robot, krc = rig.robot, rig.krc
    robot.open()
    st = robot.set_mode(ControlMode.POSITION)
    target = st.q_cmd + 0.3
    late_before = krc.stats()["late"]
    for i in range(120):  # T1 (the KRC reports it): 0.5 rad/s^2, 0.2 rad/s
        if i:
            robot.read()
        if i < 4:  # the first answers in command mode come too late: the KRC takes none of them
            time.sleep(3 * CYCLE)
        robot.command(target)
    s = krc.stats()
    assert s["late"] > late_before
    # the driver kept sending the KRC's own command until the KRC had taken one of them
    assert s["errors"] == [] and s["fell_back"] == 0
    assert len(s["entry_jumps"]) == 1 and s["entry_jumps"][0] < 1e-4, s["entry_jumps"]
    assert np.abs(robot.read().q_cmd - st.q_cmd).max() > 0.01  # and then it moved
    robot.set_mode(ControlMode.MONITOR)
    _assert_clean(krc)


def test_position_control_strategy_and_no_gravity_there() -> None:
    r = Rig("&control=position")
    try:
        r.robot.open()
        with pytest.raises(InputError, match="impedance"):
            r.robot.set_mode(ControlMode.GRAVITY)
        r.robot.set_mode(ControlMode.POSITION)
        assert r.krc.stats()["strategy"] == hs.STRATEGY_POSITION
        assert r.robot.stats()["cmd_flags"] == wire.FLAG_JNTPOS
        r.cycles(10)
        r.robot.close()
        assert r.krc.stats()["state"] == "monitor"
        _assert_clean(r.krc)
    finally:
        r.close()


def test_teach_in_under_gravity_compensation_until_the_sensor_reports_contact(rig: Rig) -> None:
    robot, krc, world = rig.robot, rig.krc, rig.world
    sensor = SimSensor(world, SP)
    sensor.open()
    features = FeatureExtractor(SP)
    robot.open()
    st = robot.set_mode(ControlMode.GRAVITY)
    assert robot.stats()["mode"] == "gravity"
    start = st.q.copy()
    contact = None
    for _ in range(int(8.0 / CYCLE)):
        st = robot.read()
        robot.command(None)  # ignored: the command follows the arm the person guides
        c = features(sensor.latest().pressure)
        if c.found:
            contact = c
            break
    assert contact is not None, "the simulated person never reached the tip"
    assert np.abs(st.q - start).max() > 1e-3  # the arm moved by hand, not by us
    assert np.abs(st.q_cmd - st.q).max() < 0.01  # the command mirrors the guided arm
    st = robot.set_mode(ControlMode.POSITION)  # stiffen where the person left it
    assert st.mode is ControlMode.POSITION
    rig.cycles(20)
    robot.set_mode(ControlMode.MONITOR)
    _assert_clean(krc)
    assert krc.stats()["fell_back"] == 0


# --------------------------------------------------------------------------- faults


def _commanded_phase(r: Rig) -> np.ndarray:
    r.robot.open()
    r.robot.set_mode(ControlMode.POSITION)
    st = r.robot.read()
    goal = st.q_cmd + 0.02
    r.robot.command(goal)
    return goal


def _run_until_stop(r: Rig, goal: np.ndarray, limit_s: float = 20.0) -> SafetyStop:
    end = time.monotonic() + limit_s
    with pytest.raises(SafetyStop) as info:
        while time.monotonic() < end:
            st = r.robot.read()
            r.robot.command(goal)
            r.last_q = st.q
    return info.value


def _assert_safe_hold(r: Rig) -> None:
    """Back in monitor mode, holding near where the arm was; no KRC error from us."""
    _wait_krc(r.krc, "state", "monitor")
    s = r.krc.stats()
    assert not [e for e in s["errors"] if e != "drive error"]
    assert s["max_cmd_speed"] <= LIMITS.v_max * 1.01
    with r.world.lock:
        held, q = r.world.commanded_q(), r.world.q.copy()
    assert np.abs(held - q).max() < 0.01
    assert r.robot.stats()["mode"] == "monitor"


@pytest.mark.parametrize("fault, message", [
    (lambda k: k.cap_quality(wire.QUALITY_BAD), "quality"),
    (lambda k: k.fall_back(), "left command mode"),
    (lambda k: k.drive_error(), "drive error"),
    (lambda k: k.power_off(), "drives were switched off"),
])
def test_krc_faults_end_in_a_safe_stop(fault, message: str) -> None:
    r = Rig()
    try:
        goal = _commanded_phase(r)
        r.cycles(10, goal)
        fault(r.krc)  # injected here, in command mode, while the arm moves
        exc = _run_until_stop(r, goal)
        assert message in str(exc) and "start again" in str(exc)
        assert r.robot.stats()["last_stop"] == str(exc)
        _assert_safe_hold(r)
        r.robot.set_mode(ControlMode.MONITOR)  # what the procedure does next: harmless
        r.cycles(5)
    finally:
        r.close()


def test_no_packet_for_n_cycles_is_a_safe_stop() -> None:
    r = Rig()
    try:
        goal = _commanded_phase(r)
        r.krc.pause(2.0)  # well beyond MISSED cycles
        exc = _run_until_stop(r, goal)
        assert f"no packet from the KRC for {MISSED} cycles" in str(exc)
        assert r.robot.stats()["mode"] == "monitor"
        # the KRC, left without answers, falls back and stops the arm on its own
        _wait_krc(r.krc, "state", "monitor")
        assert r.krc.stats()["fell_back"] == 1
    finally:
        r.close()


def test_late_answers_on_our_side_are_a_safe_stop() -> None:
    # the driver stops after 40 late or skipped packets; the KRC, counting the same packets,
    # would fall back only after more than GENEROUS[1] of them: the driver's stop comes first
    r = Rig(missed=40)
    try:
        goal = _commanded_phase(r)
        with pytest.raises(SafetyStop, match="late or skipped") as info:
            for _ in range(400):
                r.robot.read()
                time.sleep(2.5 * CYCLE)  # a control tick far slower than the cycle
                r.robot.command(goal)
        assert "longer FRI cycle" in str(info.value)
        assert r.robot.stats()["skipped"] + r.robot.stats()["late_answers"] >= 40
        _assert_safe_hold(r)
    finally:
        r.close()


def _ctrl_c_at(n: int):  # returns a callable
    """A real SIGINT raised in this (main) thread on the n-th call: Ctrl-C at a known point."""
    calls = [0]

    def maybe() -> None:
        calls[0] += 1
        if calls[0] == n:
            signal.raise_signal(signal.SIGINT)  # Python's handler raises KeyboardInterrupt here

    return maybe


@pytest.fixture
def sigint_raises():
    """Ctrl-C raises KeyboardInterrupt here, as in an interactive shell.

    A process started in the background of a non-interactive shell (some CI
    runners, ``nohup``) inherits SIGINT ignored, and then neither Ctrl-C nor a
    simulated one reaches Python at all.
    """
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.mark.parametrize("where", ["driver", "caller"])
def test_ctrl_c_ends_in_a_safe_stop(where: str, sigint_raises) -> None:
    r = Rig()
    try:
        goal = _commanded_phase(r)  # the arm is moving towards goal when Ctrl-C comes
        ctrl_c = _ctrl_c_at(20)
        if where == "driver":
            accept = r.robot._accept

            def accept_then_ctrl_c(addr: tuple, t: float):
                st = accept(addr, t)
                ctrl_c()  # while the driver is receiving a packet
                return st

            r.robot._accept = accept_then_ctrl_c
        with pytest.raises(KeyboardInterrupt):
            for _ in range(200):
                r.robot.read()
                if where == "caller":
                    ctrl_c()  # in the caller's own tick
                r.robot.command(goal)
        if where == "driver":
            # the driver held the arm and returned to monitor mode before letting it go on
            assert r.krc.stats()["state"] == "monitor"
            assert "interrupted (Ctrl-C)" in r.robot.stats()["last_stop"]
        else:
            assert r.krc.stats()["state"] == "command"  # outside the driver: nothing yet
            r.robot.close()  # the caller's path when Ctrl-C lands outside the driver
        assert r.krc.stats()["fell_back"] == 0  # back by request, not by the KRC's own stop
        _assert_safe_hold(r)
    finally:
        r.close()


def test_close_in_command_mode_returns_to_monitor(rig: Rig) -> None:
    goal = _commanded_phase(rig)
    rig.cycles(10, goal)
    rig.robot.close()
    s = rig.krc.stats()
    assert s["state"] == "monitor" and s["fell_back"] == 0
    _assert_clean(rig.krc)


def test_refusals_and_drives_off_before_command_mode(rig: Rig) -> None:
    robot, krc = rig.robot, rig.krc
    robot.open()
    krc.power_off()
    rig.cycles(5)
    from tactcal.errors import DeviceError

    with pytest.raises(DeviceError, match="drives are off"):
        robot.set_mode(ControlMode.POSITION)
    st = robot.read()
    assert not st.power_on  # monitor mode with drives off: mirrored, no fault
    robot.command(None)
    krc.power_up()
    rig.cycles(3)
    robot.set_mode(ControlMode.POSITION)
    assert krc.stats()["state"] == "command"
    robot.set_mode(ControlMode.MONITOR)
    _assert_clean(krc)


# --------------------------------------------------------------------------- wire hygiene


def test_only_the_configured_krc_is_heard() -> None:
    r = Rig(krc_port=True)
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        intruder.bind(("127.0.0.1", 0))
        r.robot.open()
        fake = wire.new_msr()
        fake["sendSeqCount"] = 60000
        fake["state"] = wire.STATE_CMD
        fake["msrJntPos"] = 1.0
        for _ in range(5):
            intruder.sendto(fake.tobytes(), r.robot.address)
        r.cycles(30)
        s = r.robot.stats()
        assert s["dropped"].get("source") == 5
        assert s["state"] == "monitor"
    finally:
        intruder.close()
        r.close()


def test_wire_faults_are_dropped_and_counted_never_parsed() -> None:
    faults = KrcFaults(duplicate=0.1, reorder=0.05, corrupt=0.1, drop=0.05, delay=0.05,
                       delay_cycles=1.5, answer_drop=0.05, seed=3)
    r = Rig(faults=faults)
    try:
        r.robot.open()
        r.cycles(300)
        r.krc.set_faults(KrcFaults())
        r.cycles(20)  # everything injected has arrived by now
        s, k = r.robot.stats(), r.krc.stats()
        dropped = s["dropped"]
        assert dropped.get("duplicate", 0) > 0 and dropped.get("stale", 0) > 0
        framing = sum(dropped.get(x, 0) for x in ("size", "datagram_id", "packet_size",
                                                  "field", "nonfinite", "implausible"))
        assert framing == k["injected"]["corrupt"]
        assert s["received"] == s["packets"] + sum(dropped.values())
        assert k["mirror_errors"] == 0
        # delayed past the next packet, or an answer lost: the KRC counts those as missed
        assert k["injected"]["delay"] > 0 and k["injected"]["answer_drop"] > 0
        assert k["missed"] >= k["injected"]["answer_drop"]
    finally:
        r.close()


# --------------------------------------------------------------------------- the emulator's own checks


class RawRemote:
    """A deliberately careless remote, to prove the emulated KRC catches what a KRC catches."""

    def __init__(self, krc_world: SimWorld) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(1.0)
        self.krc = start_emulated_krc(krc_world, CYCLE, self.sock.getsockname(),
                                      quality_misses=GENEROUS)
        self.cmd = wire.new_cmd()
        self.cmd["krl_int"][hs.VERSION_I] = hs.HANDSHAKE_VERSION
        self.cmd["krl_int"][hs.STRATEGY_I] = hs.STRATEGY_POSITION
        self.cmd["cmdFlags"] = wire.FLAG_JNTPOS
        self.seq = 0

    def step(self, q_fn) -> np.ndarray:  # q_fn(msr) -> jntPos
        data, addr = self.sock.recvfrom(2048)
        while select.select([self.sock], [], [], 0)[0]:  # careless, but not slow: after a
            data, addr = self.sock.recvfrom(2048)  # stall, answer the newest packet only
        msr = wire.parse_msr(data)
        self.seq += 1
        self.cmd["sendSeqCount"] = self.seq
        self.cmd["reflSeqCount"] = msr["sendSeqCount"]
        self.cmd["jntPos"] = q_fn(msr)
        self.sock.sendto(self.cmd.tobytes(), addr)
        return msr

    def close(self) -> None:
        self.krc.stop()
        self.sock.close()


def _mirror(msr: np.ndarray) -> np.ndarray:
    return msr["cmdJntPos"] + msr["cmdJntPosFriOffset"]


@pytest.mark.parametrize("bad, error", [
    ("jump", "FRI interpolation error"),
    ("fast", "excessive commanded joint speed"),
    ("t1", "excessive commanded joint speed (in T1)"),  # 0.3 rad/s: over T1's 0.24 (kuka-lwr #24)
    ("flags", "cmdFlags changed during cmd mode"),
])
def test_emulated_krc_rejects_what_a_krc_rejects(bad: str, error: str) -> None:
    remote = RawRemote(SimWorld(RP, SP, seed=1, noise="none"))
    try:
        remote.cmd["krl_int"][hs.REQUEST_I] = hs.REQ_COMMAND

        def answer(m: np.ndarray) -> np.ndarray:
            # keep at it until the KRC has taken one answer in command mode (a late one is not
            # taken), so the outcome does not depend on this machine's timing
            if int(m["state"]) != wire.STATE_CMD:
                return _mirror(m)
            if bad == "jump":
                return _mirror(m) + 0.05  # 0.05 rad off the KRC's command on entry
            if remote.krc.stats()["commands"] == 0:
                return _mirror(m)
            if bad == "fast":
                return _mirror(m) + 0.05  # 0.05 rad in one 5 ms cycle = 10 rad/s
            if bad == "t1":
                return _mirror(m) + 0.0015  # in one 5 ms cycle: 0.3 rad/s
            remote.cmd["cmdFlags"] = wire.FLAG_JNTPOS | wire.FLAG_JNTSTIFF
            return _mirror(m)

        for _ in range(3000):
            msr = remote.step(answer)
            if int(msr["error"]):
                break
        for _ in range(5):
            msr = remote.step(_mirror)
        s = remote.krc.stats()
        assert s["errors"] == [error]
        assert int(msr["state"]) == wire.STATE_MON and int(msr["error"]) != 0
        assert s["fallbacks"] == [error]
    finally:
        remote.close()


def test_emulated_krc_quality_needs_answers_and_falls_back_on_silence() -> None:
    remote = RawRemote(SimWorld(RP, SP, seed=2, noise="none"))
    try:
        msr = remote.step(_mirror)
        assert int(msr["quality"]) < wire.QUALITY_OK  # nothing answered yet: not earned
        remote.cmd["krl_int"][hs.REQUEST_I] = hs.REQ_COMMAND
        for _ in range(2000):
            msr = remote.step(_mirror)
            if int(msr["state"]) == wire.STATE_CMD:
                break
        assert int(msr["quality"]) >= wire.QUALITY_OK
        assert int(msr["krl_int"][hs.ACK_I]) == hs.REQ_COMMAND
        time.sleep(0.6)  # stop answering: about 100 cycles missed
        remote.sock.settimeout(0.5)
        while True:  # drain what queued up meanwhile, then read a fresh one
            msr = wire.parse_msr(remote.sock.recvfrom(2048)[0])
            if int(msr["state"]) == wire.STATE_MON:
                break
        s = remote.krc.stats()
        assert s["fell_back"] == 1 and "bad timing" in s["fallbacks"][0]
        assert float(msr["missRate"]) > 0.5 and int(msr["missCounter"]) >= 50
    finally:
        remote.close()


# --------------------------------------------------------------------------- URLs


@pytest.mark.parametrize("url, text", [
    ("fri://0.0.0.0:49938", "krc=ADDR is required"),
    ("fri://0.0.0.0:99999?krc=127.0.0.1", "not a port number"),
    ("fri://0.0.0.0:0?krc=127.0.0.1&speed=3", "unknown option"),
    ("fri://0.0.0.0:0?krc=127.0.0.1&control=torque", "impedance or position"),
    ("fri://0.0.0.0:0?krc=127.0.0.1&missed=0", "whole number"),
    ("fri://0.0.0.0:0?krc=127.0.0.1&late=x", "not a number"),
    ("fri://0.0.0.0:0?krc=127.0.0.1&rt=100", "real-time priority"),
    ("fri://0.0.0.0:0?krc=127.0.0.1&rt=high", "real-time priority"),
])
def test_bad_urls_are_one_line_input_errors(url: str, text: str) -> None:
    with pytest.raises(UrlError, match=text):
        robot_from_url(url, DeviceContext(RP, SP, None))


def test_open_without_a_krc_says_what_to_check() -> None:
    from tactcal.errors import DeviceError

    robot = robot_from_url("fri://127.0.0.1:0?krc=127.0.0.1&timeout=0.2",
                           DeviceContext(RP, SP, None))
    try:
        with pytest.raises(DeviceError, match="tactcal_fri.src"):
            robot.open()
    finally:
        robot.close()


def test_a_refused_real_time_priority_is_a_clear_error(monkeypatch) -> None:
    from tactcal.drivers.fri import driver as fri_driver
    from tactcal.errors import DeviceError

    monkeypatch.setattr(fri_driver, "enter_realtime", lambda p: (False, "no permission"))
    robot = robot_from_url("fri://127.0.0.1:0?krc=127.0.0.1&timeout=0.2&rt=50",
                           DeviceContext(RP, SP, None))
    try:
        with pytest.raises(DeviceError, match="rt=50: no permission.*drop rt="):
            robot.open()
    finally:
        robot.close()


def test_real_time_priority_is_taken_and_given_back() -> None:
    from tactcal.run.realtime import enter_realtime, is_realtime, leave_realtime

    done, msg = enter_realtime(10)
    leave_realtime()
    if not done:
        pytest.skip(f"this machine refuses real-time priority: {msg}")
    rig = Rig(url_extra="&rt=10")
    try:
        rig.robot.open()
        assert is_realtime() and rig.robot.stats()["realtime"] == "SCHED_FIFO priority 10"
    finally:
        rig.close()
    assert not is_realtime()


def test_the_open_driver_shortens_the_interpreter_switch_interval() -> None:
    sys.setswitchinterval(0.005)  # Python's default: a busy thread may hold the lock 5 ms
    rig = Rig()
    try:
        rig.robot.open()
        assert sys.getswitchinterval() == pytest.approx(0.0005)
    finally:
        rig.close()
    assert sys.getswitchinterval() == pytest.approx(0.005)


def test_emulated_krc_judges_answers_by_kernel_arrival_stamps(rig: Rig) -> None:
    import sys as _sys

    rig.robot.open()
    rig.cycles(20)
    s = rig.krc.stats()
    assert s["kernel_stamps"] == _sys.platform.startswith("linux")
    assert s["on_time"] > 0


def test_emulated_krc_counts_malformed_answers_and_never_takes_them() -> None:
    remote = RawRemote(SimWorld(RP, SP, seed=3, noise="none"))
    try:
        data, addr = remote.sock.recvfrom(2048)
        remote.sock.sendto(b"\x00" * 375, addr)
        bad = wire.new_cmd()
        bad["datagramId"] = wire.MSR_DATAGRAM_ID
        remote.sock.sendto(bad.tobytes(), addr)
        bad = wire.new_cmd()
        bad["jntPos"] = np.nan
        remote.sock.sendto(bad.tobytes(), addr)
        for _ in range(5):
            remote.step(_mirror)
        s = remote.krc.stats()
        assert s["bad_answers"] == {"size": 1, "datagram_id": 1, "nonfinite": 1}
        assert s["mirror_errors"] == 0
    finally:
        remote.close()


# --------------------------------------------------------------------------- the KRL's $STIFFNESS


def _drift(world: SimWorld, seconds: float) -> float:
    """How far the arm moves by itself in ``seconds`` (nobody commands it)."""
    with world.lock:
        q0 = world.q.copy()
    time.sleep(seconds)
    with world.lock:
        return float(np.abs(world.q - q0).max())


def _serve(r: Rig, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        st = r.robot.read()
        r.robot.command(st.q_cmd)


def _assert_position_control(r: Rig) -> None:
    """The KRC governs the arm by the KRL's $STIFFNESS now: it must be position control."""
    _wait_krc(r.krc, "krl_state", "ready", timeout=5.0)
    final = r.krc.stats()["krc_final"]
    assert final["fri_state"] == "monitor"
    assert final["strategy"] == hs.STRATEGY_POSITION, final
    assert min(final["axis_stiffness_nm_rad"]) >= 500.0, final
    assert _drift(r.world, 0.3) < 1e-6  # and the arm holds, under the unmodelled load


def test_emulated_krc_keeps_the_krl_stiffness_in_monitor_mode(rig: Rig) -> None:
    # a real KRC in monitor mode does what the KRL's $STIFFNESS says, not what the last FRI
    # command asked (Stanford FRIControl's StopRobot() warns of it after friStop in joint
    # impedance): at stiffness 0 the arm drifts under a load its gravity model does not know
    rig.robot.open()
    rig.cycles(5)
    assert rig.krc.stats()["krc_final"]["strategy"] == hs.STRATEGY_POSITION
    assert _drift(rig.world, 0.3) < 1e-6  # position control holds
    rig.krc.set_krl_stiffness(hs.STRATEGY_JNT_IMP, 0.0)
    assert _drift(rig.world, 0.5) > 5e-3  # limp: it sinks
    assert rig.krc.stats()["krc_final"]["holds_position"] is False
    rig.krc.set_krl_stiffness(hs.STRATEGY_JNT_IMP, 1000.0)
    time.sleep(1.0)
    assert _drift(rig.world, 0.3) < 5e-4  # stiff: it gives by load / stiffness, then holds
    push = np.zeros(7)
    push[0] = 10.0  # Nm on A1: a person leaning on the arm
    rig.krc.push(push, 2.0)
    assert _drift(rig.world, 0.5) > 5e-3  # 10 Nm / 1000 Nm/rad: it gives 0.01 rad


def _through_teach_in(r: Rig) -> None:
    r.robot.open()
    r.robot.set_mode(ControlMode.GRAVITY)  # the request with stiffness 0
    assert r.krc.stats()["krc_final"]["strategy"] == hs.STRATEGY_JNT_IMP
    rig_cycles = int(0.3 / CYCLE)
    for _ in range(rig_cycles):
        r.robot.read()
        r.robot.command(None)


def test_after_a_normal_end_the_arm_is_left_in_position_control(rig: Rig) -> None:
    _through_teach_in(rig)
    rig.robot.set_mode(ControlMode.POSITION)
    rig.cycles(20)
    rig.robot.set_mode(ControlMode.MONITOR)
    rig.robot.close()
    _assert_position_control(rig)
    assert rig.robot.stats()["krc_strategy"] == hs.STRATEGY_POSITION  # the KRL reports it too


@pytest.mark.parametrize("fault", ["fall_back", "quality"])
def test_after_a_safe_stop_in_teach_in_the_arm_is_left_in_position_control(fault: str) -> None:
    r = Rig()
    try:
        _through_teach_in(r)
        if fault == "fall_back":
            r.krc.fall_back()  # the KRC leaves command mode on its own
        else:
            r.krc.cap_quality(wire.QUALITY_BAD)  # we hold and ask for monitor mode
        with pytest.raises(SafetyStop):
            for _ in range(2000):
                r.robot.read()
                r.robot.command(None)
        r.krc.cap_quality(wire.QUALITY_PERFECT)
        _assert_position_control(r)
    finally:
        r.close()


def test_after_ctrl_c_in_teach_in_the_arm_is_left_in_position_control(sigint_raises) -> None:
    r = Rig()
    try:
        _through_teach_in(r)
        ctrl_c = _ctrl_c_at(10)
        with pytest.raises(KeyboardInterrupt):
            for _ in range(200):
                r.robot.read()
                ctrl_c()
                r.robot.command(None)
        r.robot.close()  # the caller's path when Ctrl-C lands outside the driver
        _assert_position_control(r)
    finally:
        r.close()


# --------------------------------------------------------------------------- hand guiding


class _Sent:
    """Every command packet the driver sends: set-point, stiffness, the measurement it answers."""

    def __init__(self, robot) -> None:
        self.q, self.k, self.q_msr, self.in_cmd = [], [], [], []
        send = robot._send

        def record() -> None:
            self.q.append(robot._tx_jnt.astype(float))
            self.k.append(robot._tx_stiff.astype(float))
            self.q_msr.append(robot._state.q.copy())
            self.in_cmd.append(robot._in_cmd and robot._fri_state == wire.STATE_CMD)
            send()

        robot._send = record


def _hand(world: SimWorld, velocity: np.ndarray, dt: float) -> None:
    with world.lock:
        world.q = world.q + velocity * dt  # a person pushing the arm, on top of the sim's


@pytest.mark.parametrize("fault", ["caller", "too_fast", "request"])
def test_a_fault_in_teach_in_with_a_lagging_set_point_gives_no_step(fault: str) -> None:
    # the old driver stiffened at once (500 Nm/rad with the set-point 0.1 rad behind a brisk
    # hand: 50 Nm); now the set-point comes onto the arm first, then the stiffness rises.
    # "caller": the loop's safe stop (lost contact, stale tactile data) asks for monitor mode;
    # "too_fast": the hand speeds up beyond T1 and the driver stops teach-in itself
    r = Rig()
    try:
        r.robot.open()
        r.robot.set_mode(ControlMode.GRAVITY)
        sent = _Sent(r.robot)
        g = r.robot.guide_limits
        v = np.zeros(7)
        v[0] = 0.9 * g.v_max  # a brisk hand, from standstill: the set-point lags behind it
        lagged = 0.0
        for _ in range(int(0.25 / CYCLE)):
            st = r.robot.read()
            lagged = max(lagged, float(np.abs(r.robot._q_out - st.q).max()))
            r.robot.command(None)
            _hand(r.world, v, CYCLE)
        assert lagged > 2e-3  # the set-point really was behind the hand
        if fault == "caller":
            r.robot.set_mode(ControlMode.MONITOR)  # while the hand moves
        elif fault == "request":  # not a fault: teach-in ends, the procedure goes on stiff
            r.robot.set_mode(ControlMode.POSITION)
            r.cycles(int((RP.fri.stiffness_ramp_s + 0.3) / CYCLE))
        else:
            v[0] = 2.5 * g.v_max
            with pytest.raises(SafetyStop, match="teach-in stopped"):
                for _ in range(2000):
                    r.robot.read()
                    r.robot.command(None)
                    _hand(r.world, v, CYCLE)
        q = np.array(sent.q)[np.array(sent.in_cmd)]
        k = np.array(sent.k)[np.array(sent.in_cmd)]
        msr = np.array(sent.q_msr)[np.array(sent.in_cmd)]
        k_max = RP.fri.stiffness_nm_rad
        dk = np.diff(k[:, 0])
        # stiffness: from 0 to the profile's, never a step larger than the ramp allows
        assert k[0, 0] == 0.0 and k[-1, 0] == pytest.approx(k_max)
        assert dk.max() <= k_max / RP.fri.stiffness_ramp_s * CYCLE * 1.001
        # position: no step beyond the T1 speed, and on the arm when the stiffness rises
        assert np.abs(np.diff(q, axis=0)).max() <= g.v_max * CYCLE * 1.01
        first = int(np.argmax(k[:, 0] > 0))
        assert np.abs(q[first] - msr[first]).max() < 1e-3
        assert r.krc.stats()["errors"] == []
    finally:
        r.close()


def test_teach_in_stops_when_the_hand_is_faster_than_t1_allows(rig: Rig) -> None:
    rig.robot.open()
    rig.robot.set_mode(ControlMode.GRAVITY)
    v = np.zeros(7)
    v[1] = 0.5  # rad/s: twice the KRC's T1 limit
    with pytest.raises(SafetyStop, match="teach-in stopped: the hand moved joint 2") as info:
        for _ in range(2000):
            rig.robot.read()
            rig.robot.command(None)
            _hand(rig.world, v, CYCLE)
    assert "guide it more slowly" in str(info.value)
    s = rig.krc.stats()
    assert s["errors"] == [] and s["max_cmd_speed"] <= RP.fri.t1_max_joint_velocity_rad_s * 1.01


@pytest.mark.parametrize("krl, text", [
    ({"tool_no": 0}, "the KRL program selects no tool (TOOL_NO 0 in tactcal_fri.dat)"),
    ({"load_kg": 0.0}, "tool 1 has no load (LOAD_DATA[1].M 0 kg)"),
    # a LOAD_DATA entry never entered reads -1 (public readers of a KRC's $config.dat take
    # {M -1.0, ...} for an empty entry): unset, not a mass
    ({"load_kg": -1.0}, "tool 1's load data are not set (LOAD_DATA[1].M reads -1)"),
])
def test_teach_in_at_zero_stiffness_is_refused_without_load_data(krl: dict, text: str) -> None:
    # only the KRC's gravity model holds a limp arm, and it uses $LOAD: an error before the
    # stiffness drops, not a warning; position control is not refused
    from tactcal.drivers.fri.krc_emulator import KrlSettings
    from tactcal.errors import DeviceError

    r = Rig()
    r.krc.krl = KrlSettings(**krl)
    try:
        r.robot.open()
        with pytest.raises(DeviceError) as info:
            r.robot.set_mode(ControlMode.GRAVITY)
        msg = str(info.value)
        assert msg.startswith("FRI: no teach-in at zero stiffness: " + text), msg
        assert "docs/bringup.md" in msg and "\n" not in msg
        s = r.krc.stats()
        assert s["state"] == "monitor" and s["commands"] == 0  # it never went limp
        r.robot.set_mode(ControlMode.POSITION)
        assert r.krc.stats()["state"] == "command"
    finally:
        r.close()


def test_a_hand_that_guides_a_joint_into_the_limit_margin_is_told_so() -> None:
    # the set-point stops at the margin's edge (it may not follow into the margin) while the
    # hand goes on, slowly, well under T1: the stop names the margin, not the hand's speed
    r = Rig()
    try:
        q = np.array(RP.home_q, float)
        q[0] = LIMITS.upper[0] - np.radians(0.5)  # A1 half a degree before the margin
        with r.world.lock:
            r.world.q = q.copy()
            r.world.set_mode(ControlMode.MONITOR)
        r.robot.open()
        r.robot.set_mode(ControlMode.GRAVITY)
        v = np.zeros(7)
        v[0] = 0.1  # rad/s: half T1's
        with pytest.raises(SafetyStop) as info:
            for _ in range(3000):
                r.robot.read()
                r.robot.command(None)
                _hand(r.world, v, CYCLE)
        msg = str(info.value)
        assert msg.startswith("teach-in stopped: the hand guided joint 1 ") and \
            "into the 3.0 deg margin of its upper limit" in msg and "faster" not in msg, msg
        assert r.krc.stats()["errors"] == []
    finally:
        r.close()


def test_gravity_needs_the_measurement_to_report_joint_impedance(rig: Rig) -> None:
    from tactcal.errors import DeviceError

    rig.krc.keep_position_strategy()  # a KRL that commits 10 whatever is asked
    rig.robot.open()
    with pytest.raises(DeviceError, match="not joint impedance"):
        rig.robot.set_mode(ControlMode.GRAVITY)
    assert rig.krc.stats()["state"] == "monitor" and rig.robot.stats()["mode"] == "monitor"


# --------------------------------------------------------------------------- refusals


def test_a_refused_fristart_is_a_clear_one_line_error() -> None:
    from tactcal.drivers.fri.krc_emulator import KrlSettings
    from tactcal.errors import DeviceError

    r = Rig()
    r.krc.krl = KrlSettings(wait_s=0.5)
    try:
        r.robot.open()
        r.krc.refuse_start()
        with pytest.raises(DeviceError) as info:
            r.robot.set_mode(ControlMode.POSITION)
        msg = str(info.value)
        assert "refused friStart (it answered #MON" in msg and "\n" not in msg
        assert "pendant" in msg
        _assert_position_control(r)
        r.krc.refuse_start(False)  # cleared on the pendant: the next start works
        r.robot.set_mode(ControlMode.POSITION)
        assert r.krc.stats()["state"] == "command"
    finally:
        r.close()


def test_a_fristop_that_does_not_reach_monitor_mode_is_retried_and_locks_nothing_out() -> None:
    # tactcal_fri.src: stop_fri()'s WAIT ends by the timer (refusal 5, the acknowledgement
    # still 1); the program retries the stop, and once in monitor mode the acknowledgement
    # returns to 0, so the next start is taken without restarting the program
    import threading

    from tactcal.drivers.fri.krc_emulator import KrlSettings

    r = Rig()
    r.krc.krl = KrlSettings(wait_s=0.3)
    try:
        r.robot.open()
        r.robot.set_mode(ControlMode.POSITION)
        assert r.krc.stats()["state"] == "command"
        r.krc.refuse_stop()
        lift = threading.Timer(1.0, r.krc.refuse_stop, [False])  # cleared after three retries
        lift.start()
        try:
            r.robot.set_mode(ControlMode.MONITOR)
        finally:
            lift.cancel()
        s = r.krc.stats()
        assert s["stop_refusals"] >= 2 and s["state"] == "monitor" and s["ack"] == hs.REQ_MONITOR
        _assert_position_control(r)
        r.robot.set_mode(ControlMode.POSITION)  # not locked out
        assert r.krc.stats()["state"] == "command"
    finally:
        r.close()


def test_an_arm_parked_inside_the_joint_limit_margin_is_refused_not_clamped() -> None:
    from tactcal.errors import DeviceError

    r = Rig()
    try:
        q = np.array(RP.home_q, float)
        q[1] = LIMITS.upper[1] + np.radians(1.2)  # A2 1.2 deg into the 3 deg margin
        with r.world.lock:
            r.world.q = q.copy()
            r.world.set_mode(ControlMode.MONITOR)
        r.robot.open()
        rig_cycles = 5
        r.cycles(rig_cycles)
        with pytest.raises(DeviceError, match=r"jog joint 2 out of its limit by 1\.2 deg"):
            r.robot.set_mode(ControlMode.POSITION)
        s = r.krc.stats()
        assert s["state"] == "monitor" and s["commands"] == 0 and s["entry_jumps"] == []
    finally:
        r.close()


def test_while_the_krc_reports_t1_every_command_stays_under_t1s_limits() -> None:
    # the KRC's T1 monitor: "excessive commanded joint speed (in T1)" (CentroEPiaggio/kuka-lwr
    # #85), planned under 0.24 rad/s (#24); the emulated KRC trips there, the driver keeps under the profile's
    from tactcal.drivers.fri.krc_emulator import KrlSettings

    for op, v_max in ((hs.OP_T1, RP.fri.t1_max_joint_velocity_rad_s),
                      (hs.OP_AUT, RP.max_joint_velocity_rad_s)):
        r = Rig()
        r.krc.krl = KrlSettings(op_mode=op)
        try:
            r.robot.open()
            st = r.robot.set_mode(ControlMode.POSITION)
            assert r.robot.stats()["krc_op_mode"] == hs.OP_MODE_NAMES[op]
            r.cycles(int(2.5 / CYCLE), q=st.q_cmd + 1.0)  # far away: at full speed for a while
            s = r.krc.stats()
            assert s["errors"] == [], s["errors"]
            assert v_max * 0.9 < s["max_cmd_speed"] <= v_max * 1.01, (op, s["max_cmd_speed"])
            r.robot.set_mode(ControlMode.MONITOR)
        finally:
            r.close()


def test_lost_answers_at_t1_speed_give_the_krc_no_multi_step_jump() -> None:
    """A lost or late answer leaves the KRC on its older set-point (it reports it in
    cmdJntPos + cmdJntPosFriOffset), and it moves to the next answer within one cycle. A
    driver that stepped from its own last answer sent two steps at once after each loss
    (0.4 rad/s in T1's 0.24: drive error 5, the failures on a loaded machine); it steps
    from the set-point the KRC holds."""
    r = Rig(faults=KrcFaults(answer_drop=0.03, seed=5))
    try:
        r.robot.open()
        st = r.robot.set_mode(ControlMode.POSITION)
        r.cycles(int(2.0 / CYCLE), q=st.q_cmd + 1.0)  # at T1's full speed most of the time
        s = r.krc.stats()
        assert s["injected"]["answer_drop"] >= 5, s["injected"]
        assert s["errors"] == [], s["errors"]
        assert s["max_cmd_speed"] <= RP.fri.t1_max_joint_velocity_rad_s * 1.01
        assert r.robot.counts["rebased"] >= s["injected"]["answer_drop"] // 2
        r.robot.set_mode(ControlMode.MONITOR)
    finally:
        r.close()


def test_a_command_the_set_point_cannot_reach_in_one_cycle_is_reached_without_overshoot(
        rig: Rig) -> None:
    """After the entry's hold, or over T1's speed, the caller's command runs ahead of the
    set-point. Bounding each step alone demands the whole gap in one cycle and overshoots
    by v^2 / 2a, again and again: a 0.01 rad step alone overshot by 80 % and rang, and in a force servo the
    ringing grew into an over-force stop. The set-point brakes in time instead."""
    robot = rig.robot
    robot.open()
    st = robot.set_mode(ControlMode.POSITION)
    start = st.q_cmd.copy()
    step = np.array([0.0, 0.01, 0.0, -0.03, 0.0, 0.005, 0.0])  # the last over T1's 0.2 rad/s
    held = []
    for _ in range(int(1.5 / CYCLE)):
        st = robot.read()
        robot.command(start + step)
        held.append(st.q_cmd - start)
    held = np.array(held)
    moving = step != 0
    overshoot = (held[:, moving] / step[moving]).max(axis=0)
    assert overshoot.max() < 1.005, overshoot  # before: 1.3
    assert np.abs(held[-1] - step).max() < 1e-5  # there, and still
    robot.set_mode(ControlMode.MONITOR)
    _assert_clean(rig.krc)


# --------------------------------------------------------------------------- physics of a packet


def _alter_on_the_way(krc: EmulatedKrc, change, count: int = 1) -> list:
    """The next ``count`` measurements are altered between the KRC and the driver
    (``change(bytearray)``), as a damaged link or a device in between would; returns the
    altered packets' sequence numbers once sent."""
    send, seqs = krc._sendto, []

    def altered(data: bytes) -> None:
        if len(seqs) < count and len(data) == wire.MSR_SIZE:
            buf = bytearray(data)
            change(buf)
            seqs.append(wire.header_fields(buf)[0])
            data = bytes(buf)
        send(data)

    krc._sendto = altered
    return seqs


def _add_to_joint(j: int, rad: float):
    off = 216 + 4 * j  # msrJntPos[j]

    def change(buf: bytearray) -> None:
        struct.pack_into("<f", buf, off, struct.unpack_from("<f", buf, off)[0] + rad)

    return change


@pytest.mark.parametrize("mode", [ControlMode.POSITION, ControlMode.GRAVITY])
def test_a_glitched_packet_is_a_link_fault_and_the_set_point_does_not_follow_it(mode) -> None:
    # one packet in which joint 2 reads 0.3 rad off (75 rad/s over one cycle): the old driver
    # took it for a collision and held "where the arm is", the phantom, moving the set-point
    # 0.015 rad towards it; the set-point must stay within 1 mrad of where it was
    r = Rig()
    try:
        st = r.robot.open()
        st = r.robot.set_mode(mode)
        sent = _Sent(r.robot)
        watched: list[tuple[str, int]] = []
        r.robot.watch_stops(lambda s, q, what: watched.append((what, s.extra["seq"])) or "")
        q_hold = st.q_cmd.copy()
        r.cycles(40, q_hold)
        before = np.array(r.robot._tx_jnt, float)
        n_before = len(sent.q)
        seqs = _alter_on_the_way(r.krc, _add_to_joint(1, 0.3))
        exc = _run_until_stop(r, q_hold, limit_s=10.0)
        assert str(exc).startswith("link fault: joint 2 jumped 0.3")
        assert "holds its last set-point" in str(exc)
        _wait_krc(r.krc, "state", "monitor")
        cmd = np.array(sent.in_cmd)[n_before:]
        q = np.array(sent.q)[n_before:][cmd]
        if mode is ControlMode.POSITION:
            moved = float(np.abs(q - before).max())
            with r.world.lock:
                assert np.abs(r.world.commanded_q() - before).max() < 1e-3
        else:  # a person guides the arm (the simulated one pushes on): the set-point follows
            # the arm, never the phantom: joint 2's set-point moved no more than the arm did
            msr = np.array(sent.q_msr)[n_before:][cmd]
            real = np.abs(msr[:, 1] - before[1]) < 0.1  # all but the glitched packet
            moved = float(np.abs(q[:, 1] - before[1]).max()
                          - np.abs(msr[real, 1] - before[1]).max())
        assert moved < 1e-3, moved
        assert r.robot.stats()["implausible_packets"] >= 1
        # the run's watch saw the packet that caused the stop first, then every answer of it
        assert watched[0] == ("fault", seqs[0]) and len(watched) > 10
        assert {w for w, _ in watched[1:]} == {"hold"}
        assert r.krc.stats()["errors"] == []
    finally:
        r.close()


def test_what_the_watch_finds_in_a_stop_ends_the_hold_and_is_said() -> None:
    r = Rig()
    try:
        r.robot.open()
        st = r.robot.set_mode(ControlMode.POSITION)
        r.robot.watch_stops(lambda s, q, what: "over-force: 6.80 N on the pad (limit 5.00 N)"
                            if what == "hold" else "")
        r.cycles(20, st.q_cmd)
        _alter_on_the_way(r.krc, _add_to_joint(4, -0.2))
        t0 = time.monotonic()
        exc = _run_until_stop(r, st.q_cmd, limit_s=10.0)
        assert "link fault: joint 5" in str(exc)
        assert str(exc).endswith("during the stop: over-force: 6.80 N on the pad (limit 5.00 N)")
        assert r.robot.stats()["last_stop"] == str(exc)
        assert r.krc.stats()["state"] == "monitor" and time.monotonic() - t0 < 5.0
    finally:
        r.close()


def test_a_glitch_in_monitor_mode_is_counted_and_not_the_next_entry_command() -> None:
    r = Rig()
    try:
        r.robot.open()
        r.cycles(20)
        _alter_on_the_way(r.krc, _add_to_joint(2, 0.25))
        r.cycles(10)
        assert r.robot.stats()["implausible_packets"] in (1, 2)  # the glitch (and the way back)
        st = r.robot.set_mode(ControlMode.POSITION)
        r.cycles(10, st.q_cmd)
        _assert_clean(r.krc)
        r.robot.set_mode(ControlMode.MONITOR)
    finally:
        r.close()


def test_a_joint_at_the_arms_top_speed_is_not_a_link_fault(rig: Rig) -> None:
    # the physical bound must not stop a real motion: joints reaching 90 % of their URDF top
    # speeds from standstill within one cycle (moved in the world's own steps, as an arm moves)
    world, step = rig.world, rig.world.step
    v = 0.9 * rig.robot._v_phys * np.array([1, -1, 1, -1, 1, -1, 1])

    def moving(dt: float) -> None:
        step(dt)
        if rig.robot.counts["accepted"] > 30:
            world.q = world.q + v * dt * (0.5 if rig.robot.counts["accepted"] > 60 else 1.0)

    world.step = moving
    rig.robot.open()
    for _ in range(90):
        rig.robot.read()
        rig.robot.command(None)
    assert rig.robot.stats()["implausible_packets"] == 0


def _announce(cycle_s: float):
    def change(buf: bytearray) -> None:
        struct.pack_into("<f", buf, 148, cycle_s)  # desiredMsrSampleTime

    return change


def test_an_announced_cycle_that_is_not_the_measured_one_is_refused_on_open() -> None:
    # packets every 5 ms announced as 100 ms: every per-cycle bound would be 20 times too lax
    r = Rig(start=False)
    try:
        _alter_on_the_way(r.krc, _announce(0.1), count=10 ** 9)
        r.krc.start()
        with pytest.raises(DeviceError, match=r"announces a 100 ms cycle .* but its packets come "
                                              r"every [45]\.\d ms"):
            r.robot.open()
    finally:
        r.close()


def test_a_changed_announced_cycle_in_command_mode_is_a_link_fault() -> None:
    r = Rig()
    try:
        r.robot.open()
        st = r.robot.set_mode(ControlMode.POSITION)
        r.cycles(20, st.q_cmd)
        before = np.array(r.robot._tx_jnt, float)
        _alter_on_the_way(r.krc, _announce(0.1), count=10 ** 9)
        exc = _run_until_stop(r, st.q_cmd, limit_s=10.0)
        assert "link fault: the announced cycle changed from 5 to 100 ms" in str(exc)
        assert r.robot.cycle_s == pytest.approx(CYCLE)
        _wait_krc(r.krc, "state", "monitor")
        with r.world.lock:
            assert np.abs(r.world.commanded_q() - before).max() < 1e-3
    finally:
        r.close()
