"""The recording's writer in a process of its own (tactcal.recording.writer_process): the same
messages as the writer thread's, a child that ends early said at close with what was lost, a
stop signal at the terminal that leaves it alone, a run that dies leaving a complete file."""

from __future__ import annotations

import operator
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from tactcal.devices import RobotState, TactileFrame
from tactcal.kinematics import FlangePose
from tactcal.profile import load_robot, load_sensor
from tactcal.recording import McapRecorder, RecordingError, open_session
from tactcal.recording import writer as writer_module
from tactcal.result.toolframe import ToolFrame
from tactcal.result.urdf_export import PadBox


@pytest.fixture(autouse=True)
def _two_cores(monkeypatch):
    """The writer process as on a machine with a second core, whatever this one has."""
    monkeypatch.setattr(writer_module, "_cores", lambda: 2)


class _FixedClock:
    """The wall clock a recording's log times start from, fixed: two recordings comparable."""

    def __getattr__(self, name):
        return getattr(time, name)

    def time_ns(self) -> int:
        return 1_700_000_000_000_000_000

    def time(self) -> float:
        return 1_700_000_000.0


def _record(path: Path, process: bool) -> McapRecorder:
    """A short run with every kind of record: ticks, frames, events, an estimate, the truth."""
    robot, sensor = load_robot("lwr4plus"), load_sensor("myrmex16")
    rec = McapRecorder(path, joint_names=robot.joints, flange_pose=FlangePose(robot), robot=robot,
                       pad=PadBox.from_sensor(sensor), process=process)
    rng = np.random.default_rng(3)
    rec.metadata({"command": ["tactcal", "test"], "robot": robot.model_dump()})
    rec.truth({"e_T_s": np.eye(4).tolist()})
    for i in range(300):
        t = i * 0.004
        q = rng.normal(size=7) * 0.3
        frame = None
        if i % 2 == 0:
            raw = rng.integers(0, 4096, size=(16, 16)).astype(np.uint16)
            frame = TactileFrame(t, t, i // 2, raw, raw.astype(np.float32) / 4096.0)
        rec.tick(RobotState(t, t, q, q + 0.01), frame, q if i % 3 else None, "ep1")
        if i == 150:
            rec.event(t, "estimate", "online", {"e_T_s": np.eye(4)})
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.05]
    rec.tool_frame(ToolFrame(T=T, parent_frame=robot.flange_link))
    rec.close()
    return rec


def _messages(path: Path) -> list[tuple]:
    with open(path, "rb") as f:
        return [(ch.topic, m.sequence, m.log_time, m.publish_time, bytes(m.data))
                for _, ch, m in make_reader(f).iter_messages()]


def test_the_writer_process_records_what_the_thread_records(tmp_path, monkeypatch):
    monkeypatch.setattr(writer_module, "time", _FixedClock())
    thread = _record(tmp_path / "thread.mcap", process=False)
    child = _record(tmp_path / "process.mcap", process=True)
    assert thread._child is None and child._child is not None
    a, b = _messages(tmp_path / "thread.mcap"), _messages(tmp_path / "process.mcap")
    assert len(a) > 1000 and {m[0] for m in a} >= {"/tactcal/tick", "/flange_pose", "/tf"}
    assert a == b
    assert open_session(tmp_path / "process.mcap").n_ticks == 300


def _ticks(rec: McapRecorder, n: int, t0: float = 0.0) -> None:
    for i in range(n):
        t = t0 + i * 0.004
        rec.tick(RobotState(t, t, np.zeros(7), np.zeros(7)), None, None, "ep1")


def _wait(cond, seconds: float = 10.0) -> None:
    t_end = time.monotonic() + seconds
    while not cond() and time.monotonic() < t_end:
        time.sleep(0.01)
    assert cond()


def test_a_writer_process_killed_mid_run_is_said_with_what_is_kept(tmp_path):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, flush_interval_s=0.05, process=True)
    _ticks(rec, 200)
    _wait(lambda: path.exists())
    time.sleep(0.3)  # a few flushes
    os.kill(rec._child._proc.pid, signal.SIGKILL)
    rec._child._proc.wait()
    for k in range(50):  # the run goes on; what it hands over now has nowhere to go
        _ticks(rec, 10, t0=1.0 + k * 0.04)
        time.sleep(0.01)
    assert rec.failure is not None  # said during the run: the recorder has gone quiet
    with pytest.raises(RecordingError) as exc:
        rec.close()
    text = str(exc.value)
    assert text == (f"recording {path}: its writer process ended (signal SIGKILL) before the "
                    "run closed it: the file holds the run up to the writer's last flush (at most "
                    "0.05 s before it ended), without its footer (read it with --partial); the "
                    "rest of the run is not recorded")
    assert rec.path == str(path)
    kept = open_session(path, allow_partial=True)
    assert 0 < kept.n_ticks <= 200


def test_a_writer_process_that_ends_before_the_first_tick_leaves_nothing(tmp_path):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, process=True)
    os.kill(rec._child._proc.pid, signal.SIGKILL)
    rec._child._proc.wait()
    _ticks(rec, 5)
    with pytest.raises(RecordingError, match=r"ended \(signal SIGKILL\) before it wrote the "
                                             r"run's first tick: nothing was recorded"):
        rec.close()
    assert rec.path is None and list(tmp_path.iterdir()) == []


def test_a_stop_signal_at_the_terminal_does_not_reach_the_writer_process(tmp_path):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, process=True)
    pid = rec._child._proc.pid
    assert os.getsid(pid) != os.getsid(0)  # a session of its own: not the terminal's group
    _ticks(rec, 20)
    _wait(lambda: path.exists())
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # sent to it alone: ignored too
        os.kill(pid, sig)
    _ticks(rec, 20, t0=1.0)
    rec.close()
    assert open_session(path).n_ticks == 40


RUN_THAT_DIES = """
import os, sys, time
import numpy as np
from tactcal.devices import RobotState
from tactcal.recording import McapRecorder
rec = McapRecorder(sys.argv[1], process=True)
for i in range(100):
    rec.tick(RobotState(i * 0.004, i * 0.004, np.zeros(7), np.zeros(7)), None, None, "ep1")
time.sleep(0.5)  # the feed has sent them
os._exit(3)  # no close: a crash of the run's own process
"""


def test_a_run_that_dies_leaves_its_writer_to_close_the_file(tmp_path):
    path = tmp_path / "run.mcap"
    r = subprocess.run([sys.executable, "-c", RUN_THAT_DIES, str(path)], timeout=60)
    assert r.returncode == 3
    _wait(lambda: path.exists() and path.read_bytes().endswith(b"\x89MCAP0\r\n"), 20.0)
    _wait(lambda: open_session(path).n_ticks == 100)  # whole: summary and footer, no --partial


def test_on_a_single_core_the_recording_is_written_from_a_thread(tmp_path, monkeypatch):
    monkeypatch.setattr(writer_module, "_cores", lambda: 1)
    rec = McapRecorder(tmp_path / "run.mcap", process=True)
    assert rec._child is None
    _ticks(rec, 3)
    rec.close()
    assert open_session(tmp_path / "run.mcap").n_ticks == 3


def test_settings_that_do_not_pickle_are_written_from_a_thread(tmp_path):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, flange_pose=lambda q: np.eye(4), process=True)
    assert rec._child is None
    _ticks(rec, 3)
    rec.close()
    assert open_session(path).n_ticks == 3


class _FailsOnArrival:
    """Pickles, but its unpickling raises (in the writer process)."""

    def __reduce__(self):
        return (operator.truediv, (1, 0))


def test_a_record_the_writer_process_cannot_read_is_said_at_close(tmp_path):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, process=True)
    _ticks(rec, 5)
    _wait(lambda: path.exists())
    rec.tool_frame(ToolFrame(T=np.eye(4), parent_frame="flange",
                             provenance={"x": _FailsOnArrival()}))
    time.sleep(0.1)
    _ticks(rec, 5, t0=1.0)
    with pytest.raises(RecordingError, match=r"its writer process could not read the run's "
                                             r"records \(ZeroDivisionError"):
        rec.close()
    assert open_session(path).n_ticks == 5  # closed whole, with what came before


def test_a_record_that_does_not_pickle_is_said_at_close(tmp_path):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, process=True)
    _ticks(rec, 5)
    _wait(lambda: path.exists())
    rec.tool_frame(ToolFrame(T=np.eye(4), parent_frame="flange", provenance={"f": lambda: 0}))
    time.sleep(0.1)
    _ticks(rec, 5, t0=1.0)
    with pytest.raises(RecordingError, match="a record could not be handed to its writer "
                                             "process"):
        rec.close()
    assert open_session(path).n_ticks == 5
