"""Outputs: found unwritable or too small before the arm moves, and a full disk mid-run.

Read-only and full filesystems are real ones: small tmpfs mounts made here (as
root; the tests that need one are skipped where ``mount`` is not allowed).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from tactcal.profile import load_robot, load_sensor
from tactcal.recording import open_session
from tactcal.result.toolframe import ToolFrame
from tactcal.sim.world import SimWorld

ENTRY = [sys.executable, "-c", "from tactcal.cli import main; main()"]
MOVING = "Teach-in"  # the first phase's line: printed only once the run has started


@contextmanager
def _tmpfs(where: Path, size_mb: float, ro: bool = False):
    where.mkdir(parents=True, exist_ok=True)
    opts = f"size={int(size_mb * 1024)}k" + (",ro" if ro else "")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()})")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def _fill(fs: Path, leave: int = 0) -> None:
    """Take every free byte of ``fs`` but ``leave``."""
    st = os.statvfs(fs)
    free = st.f_bavail * st.f_frsize - leave
    with open(fs / "filler", "wb") as fh:
        block = b"\0" * (1 << 20)
        try:
            while free > 0:
                fh.write(block[:min(free, len(block))])
                free -= len(block)
            fh.flush()
        except OSError:
            pass


@pytest.fixture(scope="module")
def true_tool(tmp_path_factory) -> Path:
    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    world = SimWorld(rp, sp, seed=0, noise="realistic")
    path = tmp_path_factory.mktemp("tool") / "tool.yaml"
    ToolFrame(T=np.array(world.e_T_s), parent_frame=rp.flange_link).save(path)
    return path


def _cli(monkeypatch, capsys, tmp_path, *args):
    monkeypatch.chdir(tmp_path)
    return run_cli(monkeypatch, capsys, *args)


# ------------------------------------------------------------------ before anything moves


@pytest.mark.parametrize("option", ["-o", "--report", "--record"])
def test_calibrate_refuses_an_unwritable_output_before_moving(option, tmp_path, monkeypatch,
                                                              capsys):
    with _tmpfs(tmp_path / "ro", 1, ro=True) as ro:
        target = ro / ("x.mcap" if option == "--record" else "out")
        code, out, err = _cli(monkeypatch, capsys, tmp_path, "calibrate", "--sim", option,
                              str(target))
    assert code == 2 and "cannot write in" in err and "Read-only" in err, err
    assert MOVING not in err
    assert not (tmp_path / "sessions").exists()  # nothing was made, not even a recording
    assert not (tmp_path / "tool_frame.yaml").exists()


def test_an_output_under_a_file_is_refused(tmp_path, monkeypatch, capsys):
    (tmp_path / "plain").write_text("a file")
    code, _, err = _cli(monkeypatch, capsys, tmp_path, "calibrate", "--sim", "-o",
                        "plain/sub/tool.yaml")
    assert code == 2 and "is not a directory" in err and MOVING not in err


def test_verify_report_unwritable_is_input_not_a_failed_check(tmp_path, monkeypatch, capsys,
                                                              true_tool):
    with _tmpfs(tmp_path / "ro", 1, ro=True) as ro:
        code, _, err = _cli(monkeypatch, capsys, tmp_path, "verify", str(true_tool), "--sim",
                            "--report", str(ro / "rep"))
    assert code == 2 and "--report" in err and "cannot write in" in err and MOVING not in err
    assert not (tmp_path / "sessions").exists()


def test_export_urdf_unwritable_output(tmp_path, monkeypatch, capsys, true_tool):
    with _tmpfs(tmp_path / "ro", 1, ro=True) as ro:
        code, out, err = _cli(monkeypatch, capsys, tmp_path, "export-urdf", str(true_tool),
                              "-o", str(ro / "tool.urdf"))
    assert code == 2 and "cannot write in" in err and "Traceback" not in err and out == ""


def test_verify_will_not_move_with_no_room_for_its_recording(tmp_path, monkeypatch, capsys,
                                                             true_tool):
    with _tmpfs(tmp_path / "small", 2) as fs:
        code, _, err = _cli(monkeypatch, capsys, tmp_path, "verify", str(true_tool), "--sim",
                            "--record", str(fs / "run.mcap"))
        assert code == 2 and "MB free" in err and "needed" in err and MOVING not in err, err
        assert list(fs.iterdir()) == []  # no 0-byte recording either


# ------------------------------------------------------------------ item 8: nothing made first


def test_a_url_typo_leaves_no_stub_recording(tmp_path, monkeypatch, capsys):
    code, _, err = _cli(monkeypatch, capsys, tmp_path, "calibrate",
                        "--robot", "fri://0.0.0.0:49938?krc=", "--sensor", "serial:///dev/null")
    assert code == 2 and "krc=ADDR is required" in err
    assert not (tmp_path / "sessions").exists()


def test_force_does_not_replace_a_recording(tmp_path, monkeypatch, capsys):
    old = tmp_path / "run.mcap"
    old.write_bytes(b"the only copy of an earlier run")
    code, _, err = _cli(monkeypatch, capsys, tmp_path, "calibrate", "--sim", "--force",
                        "--record", str(old))
    assert code == 2 and "--force-record" in err and MOVING not in err
    # with its own word it may, but a URL typo is still found before the file is touched
    code, _, err = _cli(monkeypatch, capsys, tmp_path, "calibrate", "--force-record",
                        "--record", str(old), "--robot", "fri://0.0.0.0:1?krc=",
                        "--sensor", "serial:///dev/null")
    assert code == 2 and "krc=" in err
    assert old.read_bytes() == b"the only copy of an earlier run"


# ------------------------------------------------------------------ a disk that fills mid-run


def _start(args: list[str], cwd: Path) -> tuple[subprocess.Popen, list[str], threading.Event]:
    proc = subprocess.Popen([*ENTRY, *args], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    seen = threading.Event()

    def read() -> None:
        for line in proc.stderr:
            lines.append(line)
            if "EP1:" in line:
                seen.set()

    threading.Thread(target=read, daemon=True).start()
    return proc, lines, seen


def _wait(proc: subprocess.Popen, seen: threading.Event, lines: list[str]) -> None:
    t_end = time.monotonic() + 180
    while not seen.wait(0.1):
        assert proc.poll() is None and time.monotonic() < t_end, "".join(lines)


def test_a_full_disk_under_the_recording_keeps_the_calibration(tmp_path):
    with _tmpfs(tmp_path / "fs", 48) as fs:
        rec = fs / "run.mcap"
        proc, lines, seen = _start(["calibrate", "--sim", "-o", str(tmp_path / "tool.yaml"),
                                    "--record", str(rec)], tmp_path)
        try:
            _wait(proc, seen, lines)
            # a loaded machine can reach EP1 before the recorder's first chunk is on disk (its
            # writer process may not even have named the file yet): fill the disk once
            # something is there, so a readable prefix exists
            t_end = time.monotonic() + 60
            while ((not rec.exists() or rec.stat().st_size == 0) and time.monotonic() < t_end
                   and proc.poll() is None):
                time.sleep(0.05)
            _fill(fs)  # the disk is full from EP1 on
            code = proc.wait(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
        err = " ".join("".join(lines).split())
        assert code == 0, err
        # said in the run's ticks, or at close when the writer's report came after the last tick
        assert ("warning: the recording stopped" in err
                or ("No space left on device; the recording stopped there" in err)), err
        assert "(incomplete)" in err, err
        assert "Traceback" not in err
        frame = (tmp_path / "tool.yaml").read_text()
        assert "recording_problem" in frame
        # what reached the disk before it filled is a readable prefix
        s = open_session(rec, allow_partial=True)
        assert s.n_ticks > 0 and not s.complete


def test_a_frame_that_cannot_be_saved_names_the_recording_and_the_replay(tmp_path):
    with _tmpfs(tmp_path / "fs", 2) as fs:
        rec = tmp_path / "run.mcap"
        proc, lines, seen = _start(["calibrate", "--sim", "-o", str(fs / "tool.yaml"),
                                    "--record", str(rec)], tmp_path)
        try:
            _wait(proc, seen, lines)
            _fill(fs)
            code = proc.wait(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
        err = " ".join("".join(lines).split())
        assert code == 2 and "the disk is full" in err, err
        assert f"tactcal calibrate --replay {rec} -o FILE" in err and "Traceback" not in err
        assert not (fs / "tool.yaml").exists()
        assert open_session(rec).complete


def test_a_missing_serial_port_leaves_no_stub_recording(tmp_path, monkeypatch, capsys):
    code, _, err = _cli(monkeypatch, capsys, tmp_path, "calibrate",
                        "--robot", "fri://127.0.0.1:0?krc=127.0.0.1",
                        "--sensor", "serial:///dev/ttyACM-tactcal-missing")
    assert code == 3 and "does not exist" in err and "Traceback" not in err
    assert not (tmp_path / "sessions").exists()
