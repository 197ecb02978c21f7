"""Outputs and recordings: nothing lost or overwritten that the user did not name.

A link is refused as an output (a write through it replaced a system file's copy, a rename
replaced the link); a link to standard output is pointed to ``-o -``; a run whose devices fail to
open leaves no stub and replaces no earlier recording; a recording removed during the run is
said to be lost; two runs that pick the same recording name both keep theirs.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import run_cli

from tactcal import run
from tactcal.atomic import OutputExists
from tactcal.devices import RobotState
from tactcal.errors import DeviceError
from tactcal.recording import McapRecorder, RecordingError, default_session_path, open_session

ENTRY = [sys.executable, "-c", "from tactcal.cli import main; main()"]


def _ticks(rec: McapRecorder, n: int, t0: float = 0.0) -> None:
    for i in range(n):
        t = t0 + i * 0.004
        rec.tick(RobotState(t, t, np.zeros(7), np.zeros(7)), None, None, "ep1")


# ------------------------------------------------------------------ 6: links, /dev/stdout

@pytest.mark.parametrize("option", ["--record", "-o"])
def test_a_link_is_refused_as_an_output_and_its_target_is_untouched(monkeypatch, capsys,
                                                                    tmp_path, option):
    target = tmp_path / "passwd-copy"
    target.write_text("root:x:0:0:root:/root:/bin/bash\n")
    link = tmp_path / "link"
    link.symlink_to(target)
    monkeypatch.chdir(tmp_path)
    force = ["--force-record"] if option == "--record" else ["--force"]
    extra = ["--record", "run.mcap"] if option == "-o" else ["-o", "tool.yaml"]
    code, _, err = run_cli(monkeypatch, capsys, "calibrate", "--sim", option, str(link), *force,
                           *extra)
    assert code == 2, err
    assert f"{link}: is a symbolic link (to {target})" in err and "give the file's own path" in err
    assert len(err.strip().splitlines()) == 1
    assert link.is_symlink() and target.read_text().startswith("root:x:0:0")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "passwd-copy"]


def test_a_link_to_stdout_redirected_to_a_file_is_pointed_to_dash(tmp_path):
    # /dev/stdout's own kind of link, made here: the test must never risk the system's
    link = tmp_path / "stdout"
    link.symlink_to("/proc/self/fd/1")
    out = tmp_path / "out.txt"
    with open(out, "w") as fh:
        fh.write("kept\n")
        fh.flush()
        proc = subprocess.run([*ENTRY, "calibrate", "--sim", "-o", str(link), "--force"],
                              cwd=tmp_path, stdout=fh, stderr=subprocess.PIPE, text=True,
                              timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert f"{link}: is a symbolic link (to /proc/self/fd/1)" in proc.stderr
    assert "for standard output give -o -" in proc.stderr and "Traceback" not in proc.stderr
    assert out.read_text() == "kept\n"
    assert link.is_symlink()  # the link itself was not replaced


# ------------------------------------------------------------------ 8: failed open

def _closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.parametrize("force", [False, True])
def test_a_device_that_fails_to_open_leaves_no_stub_and_replaces_nothing(tmp_path, force):
    setup = run.load_setup("lwr4plus", "myrmex16", "default")
    run.simulate(setup, seed=0)
    rec = tmp_path / "run.mcap"
    real = b"a real recording of an earlier run" * 1000
    if force:
        rec.write_bytes(real)
    url = f"serial://socket://127.0.0.1:{_closed_port()}"
    with pytest.raises(DeviceError):
        run.calibrate(setup, "sim://", url, recording=rec, force_record=force)
    if force:
        assert rec.read_bytes() == real  # the earlier recording, whole
    else:
        assert not rec.exists()
    assert [p.name for p in tmp_path.iterdir()] == (["run.mcap"] if force else [])


@pytest.mark.parametrize("process", [False, True], ids=["thread", "process"])
def test_a_recording_takes_its_name_with_the_runs_first_data(tmp_path, process):
    rec_path = tmp_path / "run.mcap"
    rec_path.write_bytes(b"earlier")
    rec = McapRecorder(rec_path, force=True, process=process)
    try:
        assert rec_path.read_bytes() == b"earlier"  # nothing of this run yet
        _ticks(rec, 3)
        t_end = time.monotonic() + 5
        while rec_path.read_bytes() == b"earlier" and time.monotonic() < t_end:
            time.sleep(0.01)
    finally:
        rec.close()
    assert open_session(rec_path).n_ticks == 3
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]


# ------------------------------------------------------------------ 9: removed mid-run

@pytest.mark.parametrize("process", [False, True], ids=["thread", "process"])
@pytest.mark.parametrize("what", ["file", "directory"])
def test_a_recording_removed_during_the_run_is_said_to_be_lost(tmp_path, what, process):
    folder = tmp_path / "sessions"
    rec_path = folder / "run.mcap"
    rec = McapRecorder(rec_path, flush_interval_s=0.05, process=process)
    _ticks(rec, 50)
    t_end = time.monotonic() + 5
    while not rec_path.exists() and time.monotonic() < t_end:
        time.sleep(0.01)
    if what == "file":
        rec_path.unlink()
    else:
        shutil.rmtree(folder)
    _ticks(rec, 50, t0=1.0)
    t_end = time.monotonic() + 5
    while rec.failure is None and time.monotonic() < t_end:  # said during the run
        _ticks(rec, 1, t0=2.0)
        time.sleep(0.02)
    assert rec.failure is not None and "removed or replaced during the run" in rec.failure
    with pytest.raises(RecordingError) as exc:
        rec.close()
    assert str(exc.value) == (f"recording {rec_path} was removed or replaced during the run: "
                              "this run's recording is lost")
    assert rec.path is None  # not printed nor written into provenance as if it were there


@pytest.mark.parametrize("process", [False, True], ids=["thread", "process"])
def test_a_recording_replaced_by_another_file_is_said_at_close(tmp_path, process):
    rec_path = tmp_path / "run.mcap"
    rec = McapRecorder(rec_path, flush_interval_s=10.0, process=process)
    _ticks(rec, 5)
    t_end = time.monotonic() + 5
    while not rec_path.exists() and time.monotonic() < t_end:
        time.sleep(0.01)
    moved = tmp_path / "elsewhere.mcap"
    rec_path.rename(moved)
    rec_path.write_text("someone else's\n")
    with pytest.raises(RecordingError, match="was removed or replaced during the run"):
        rec.close()
    assert rec_path.read_text() == "someone else's\n"


# ------------------------------------------------------------------ 13: name collisions

@pytest.mark.parametrize("process", [False, True], ids=["thread", "process"])
def test_two_runs_started_in_the_same_second_both_keep_their_recording(tmp_path, process):
    now = __import__("datetime").datetime(2026, 12, 22, 9, 0, 0)
    a_path = default_session_path("calibrate", tmp_path, now)
    b_path = default_session_path("calibrate", tmp_path, now)
    assert a_path == b_path  # neither has data yet: the same name is free for both
    a, b = McapRecorder(a_path, process=process), McapRecorder(b_path, process=process)
    _ticks(a, 4)
    _ticks(b, 6)
    a.close()
    b.close()
    assert {a.path, b.path} == {str(a_path), str(a_path.with_name(a_path.stem + "-2.mcap"))}
    other = b if a.path == str(a_path) else a
    assert other.note == (f"{a_path} was taken by another run meanwhile: this run's recording "
                          f"is {other.path}")
    assert sorted(open_session(p).n_ticks for p in (a.path, b.path)) == [4, 6]


def test_the_same_record_name_twice_names_the_flag_that_replaces_it(tmp_path):
    rec_path = tmp_path / "run.mcap"
    rec = McapRecorder(rec_path)
    _ticks(rec, 2)
    rec.close()
    with pytest.raises(OutputExists, match=r"exists already; pass --force-record to replace it"):
        McapRecorder(rec_path)


# ------------------------------------------------------------------ 7: a disk full under both

def test_a_disk_full_under_the_frame_and_the_recording_prints_the_frame(tmp_path):
    from test_outputs import _fill, _start, _tmpfs, _wait

    from tactcal.result.toolframe import load

    with _tmpfs(tmp_path / "fs", 48) as fs:
        rec, out = fs / "run.mcap", fs / "tool.yaml"
        proc, lines, seen = _start(["calibrate", "--sim", "-o", str(out), "--record", str(rec)],
                                   tmp_path)
        try:
            _wait(proc, seen, lines)
            t_end = time.monotonic() + 60
            while not rec.exists() and time.monotonic() < t_end and proc.poll() is None:
                time.sleep(0.05)
            _fill(fs)  # from EP1 on: the recording stops, and the frame has no room either
            code = proc.wait(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
        text = "".join(lines)
        assert code == 2 and "Traceback" not in text, text
        assert not out.exists()
        head = f"# the tool frame, not written to {out} (the disk is full):\n"
        assert head in text, text
        last = text.strip().splitlines()[-1]
        assert "the recording is not whole: the frame is printed above on stderr" in last
        assert "--partial" not in last
        # what was printed is the frame, whole: it loads as one
        yaml_text = text.split(head, 1)[1].split("\n" + last.split(":")[0], 1)[0]
        frame_file = tmp_path / "copied.yaml"
        frame_file.write_text("\n".join(ln for ln in yaml_text.splitlines()
                                        if not ln.startswith(("error", "warning", "recording"))))
        frame = load(frame_file)
        assert frame.T.shape == (4, 4)
