"""Fault injection: SIGINT, SIGTERM and SIGHUP against real runs, as subprocesses.

Each case starts a run, waits until the arm is in position mode in the middle
of the procedure, sends the signal and checks: the exit code (128 + signal),
the one-line message, a safe stop in the recording (a fault event, the arm back
in monitor mode), the recording closed (readable whole, with its footer) and no
tool frame or report written. SIGINT is sent to a run that inherited it as
ignored, as a script's background job does.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tactcal.profile import load_robot, load_sensor
from tactcal.recording import open_session
from tactcal.result.toolframe import ToolFrame
from tactcal.sim.world import SimWorld

ENTRY = [sys.executable, "-c", "from tactcal.cli import main; main()"]
# a phase the run reaches with the arm in position mode, well before its end
MARK = {"calibrate": "EP1:", "verify": "Pivot test"}
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129}
WHAT = {signal.SIGINT: "Ctrl-C (SIGINT)", signal.SIGTERM: "SIGTERM", signal.SIGHUP: "SIGHUP"}


class StoppedBySelf(Exception):
    """The run ended by itself before the signal could be sent."""


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # what `cmd &` in a script hands down
    # SIGHUP as a terminal gives it, even under a test run started with nohup (which the run
    # rightly keeps: test_handlers_replace_an_inherited_ignore_but_keep_nohup)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def _run_and_signal(args: list[str], cwd: Path, sig: int, mark: str,
                    timeout: float = 180.0) -> tuple[int, str, int]:
    proc = subprocess.Popen([*ENTRY, *args], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_ignore_sigint)
    lines: list[str] = []
    seen = threading.Event()

    def read() -> None:
        for line in proc.stderr:
            lines.append(line)
            if mark in line:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        t_end = time.monotonic() + timeout
        while not seen.wait(0.1):
            if proc.poll() is not None:
                reader.join(timeout=5)
                raise StoppedBySelf(" ".join("".join(lines).split()))
            assert time.monotonic() < t_end, "".join(lines)
        time.sleep(0.1)  # inside the phase, the arm moving
        proc.send_signal(sig)
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=5)
    return code, " ".join("".join(lines).split()), proc.pid


def _check_stopped(code: int, err: str, sig: int, rec: Path) -> None:
    s = open_session(rec)  # whole: every chunk and the footer
    faults = [e.text for e in s.events() if e.kind == "fault"]
    assert code == EXIT[sig], err
    assert WHAT[sig] in err and "monitor mode" in err and "Traceback" not in err, err
    assert s.complete and s.n_ticks > 100
    assert faults and WHAT[sig] in faults[0]
    stops = [e for e in s.events() if e.kind == "safe_stop"]
    assert len(stops) == 1 and stops[0].data["mode"] == "monitor"  # as the robot reported it


@pytest.fixture(scope="module")
def true_tool(tmp_path_factory) -> Path:
    """A tool frame for verify --sim --seed 0: the simulated world's own true tool."""
    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    world = SimWorld(rp, sp, seed=0, noise="realistic")
    path = tmp_path_factory.mktemp("tool") / "tool.yaml"
    ToolFrame(T=np.array(world.e_T_s), parent_frame=rp.flange_link).save(path)
    return path


def _calibrate(tmp_path: Path, sig: int, wire: bool) -> int:
    args = ["calibrate", "--sim", "-o", "tool.yaml", "--record", "run.mcap",
            "--report", "report"] + (["--wire"] if wire else [])
    try:
        code, err, pid = _run_and_signal(args, tmp_path, sig, MARK["calibrate"])
    except StoppedBySelf as exc:
        if not wire:
            raise
        # real time through the emulated KRC and pad: a loaded machine can make the run stop
        # itself (link quality, a stale frame) before the signal; that is test_wire's matter
        assert "Traceback" not in str(exc)
        pytest.skip(f"the --wire run stopped by itself before the signal: {exc}")
    if sig == signal.SIGKILL:
        assert code == -signal.SIGKILL
        return pid
    _check_stopped(code, err, sig, tmp_path / "run.mcap")
    assert not (tmp_path / "tool.yaml").exists()
    assert not (tmp_path / "report").exists()
    return pid


def _verify(tmp_path: Path, sig: int, tool: Path) -> None:
    args = ["verify", str(tool), "--sim", "--record", "run.mcap", "--report", "report"]
    code, err, _ = _run_and_signal(args, tmp_path, sig, MARK["verify"])
    _check_stopped(code, err, sig, tmp_path / "run.mcap")
    assert not (tmp_path / "report").exists()


# one signal per command in the default suite, the rest with -m slow
@pytest.mark.parametrize("sig", [
    signal.SIGTERM,
    pytest.param(signal.SIGINT, marks=pytest.mark.slow),
    pytest.param(signal.SIGHUP, marks=pytest.mark.slow),
])
def test_calibrate_sim_stops_safely_on_signal(tmp_path, sig):
    _calibrate(tmp_path, sig, wire=False)


@pytest.mark.parametrize("sig", [
    signal.SIGHUP,
    pytest.param(signal.SIGINT, marks=pytest.mark.slow),
    pytest.param(signal.SIGTERM, marks=pytest.mark.slow),
])
def test_verify_sim_stops_safely_on_signal(tmp_path, sig, true_tool):
    _verify(tmp_path, sig, true_tool)


@pytest.mark.parametrize("sig", [
    signal.SIGINT,
    pytest.param(signal.SIGTERM, marks=pytest.mark.slow),
    pytest.param(signal.SIGHUP, marks=pytest.mark.slow),
])
def test_calibrate_wire_stops_safely_on_signal(tmp_path, sig):
    pid = _calibrate(tmp_path, sig, wire=True)
    assert not _cells_of(pid), "the sim cell outlived calibrate"


@pytest.mark.slow
def test_wire_cell_dies_with_a_killed_calibrate(tmp_path):
    """SIGKILL runs no clean-up in calibrate: the kernel's parent-death signal ends the cell."""
    pid = _calibrate(tmp_path, signal.SIGKILL, wire=True)
    t_end = time.monotonic() + 10
    while _cells_of(pid) and time.monotonic() < t_end:
        time.sleep(0.1)
    left = _cells_of(pid)
    for cell in left:
        os.kill(cell, signal.SIGKILL)
    assert not left, "the sim cell outlived a killed calibrate"


def _cells_of(parent: int) -> list[int]:
    """PIDs of the `sim cell` processes that calibrate ``parent`` started."""
    want = [b"--parent-pid", str(parent).encode()]
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"cell" in cmd and any(cmd[i:i + 2] == want for i in range(len(cmd))):
            found.append(int(d.name))
    return found


# ------------------------------------------------------------------ the handlers, in process


def test_handlers_replace_an_inherited_ignore_but_keep_nohup():
    from tactcal.run.stopsignals import stop_on_signals

    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGHUP)}
    try:
        with stop_on_signals():
            assert signal.getsignal(signal.SIGINT) not in (signal.SIG_IGN, signal.SIG_DFL)
            assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_IGN, signal.SIG_DFL)
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN  # nohup's wish
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN  # given back
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def test_one_stop_request_and_none_inside_a_deferred_block():
    from tactcal.run.stopsignals import StopRequest, deferred, stop_on_signals

    closed = []
    with pytest.raises(StopRequest) as exc, stop_on_signals():
        with deferred():
            signal.raise_signal(signal.SIGTERM)  # noted, not raised: the close goes on
            signal.raise_signal(signal.SIGINT)  # a second one only says so
            closed.append(True)
    assert closed and exc.value.signum == signal.SIGTERM and exc.value.exit_code == 143


def test_an_error_inside_a_deferred_block_is_not_replaced_by_the_signal():
    from tactcal.run.stopsignals import deferred, stop_on_signals

    with pytest.raises(RuntimeError, match="the fault"), stop_on_signals():
        with deferred():
            signal.raise_signal(signal.SIGHUP)
            raise RuntimeError("the fault")


def test_a_fault_on_its_way_out_is_not_replaced_by_the_close_after_it():
    """A signal noted while driving, then a fault before the next tick's poll: the close that
    follows (a deferred block in a ``finally``) must not turn the fault into the stop."""
    from tactcal.errors import SafetyStop
    from tactcal.run.stopsignals import deferred, stop_on_signals

    closed = []
    with pytest.raises(SafetyStop, match="over-force"), stop_on_signals():
        try:
            with deferred():
                signal.raise_signal(signal.SIGINT)
                raise SafetyStop("over-force: 6 N")
        finally:
            with deferred():  # close_run
                closed.append(True)
    assert closed


def test_a_failing_clean_up_after_a_stop_is_not_reported_as_the_stop():
    from tactcal.errors import Interrupted
    from tactcal.run.stopsignals import StopRequest, stop_in

    try:
        try:
            try:
                raise StopRequest(signal.SIGINT)
            except StopRequest:
                raise Interrupted("interrupted: the arm holds", 130) from None
        finally:
            raise OSError("the clean-up broke")
    except OSError as exc:
        assert stop_in(exc) is None  # a bug to show, not a stop to report


def test_inside_the_loop_a_signal_waits_for_the_next_tick():
    """No exception at a random point while the arm is driven: poll() raises it."""
    from tactcal.run.stopsignals import StopRequest, deferred, poll, stop_on_signals

    with stop_on_signals(), deferred():
        poll()  # nothing yet
        signal.raise_signal(signal.SIGTERM)  # would land anywhere, numba's callbacks too
        with pytest.raises(StopRequest):
            poll()
        poll()  # once only


def test_a_stop_request_wrapped_by_c_code_is_still_found():
    from tactcal.run.stopsignals import StopRequest, stop_in

    try:
        try:
            raise StopRequest(signal.SIGHUP)
        except StopRequest as inner:
            raise SystemError("returned a result with an exception set") from inner
    except SystemError as exc:
        assert stop_in(exc).exit_code == 129
    assert stop_in(ValueError("x")) is None
