"""The command line: the --json contract, no overwrite without --force, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def tactcal(*args, cwd):
    return subprocess.run([sys.executable, "-c", "from tactcal.cli import main; main()", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    r = tactcal("calibrate", "--sim", "--seed", "4", "--json", "-o", "tool.yaml",
                "--record", "run.mcap", cwd=d)
    return d, r


def test_json_contract(calibrated):
    d, r = calibrated
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # exactly one JSON object on stdout
    assert len(out["frame"]["translation_m"]) == 3 and len(out["frame"]["quaternion_xyzw"]) == 4
    assert len(out["truth"]["translation_m"]) == 3 and len(out["truth"]["quaternion_xyzw"]) == 4
    assert out["error"]["translation_m"] < 0.5e-3 and out["error"]["rotation_rad"] < np.radians(0.3)
    assert out["robot_time_s"] > 10
    assert "wrote" in r.stderr  # human text on stderr


def test_output_file_is_a_tool_frame(calibrated):
    from tactcal.result.toolframe import load

    d, r = calibrated
    out = json.loads(r.stdout)
    tf = load(d / "tool.yaml")
    assert np.allclose(tf.translation, out["frame"]["translation_m"])
    assert tf.parent_frame == "lwr_flange" and tf.child_frame == "tactile_tool"
    assert tf.provenance["simulation"]["seed"] == 4


def test_no_overwrite_without_force(calibrated):
    d, _ = calibrated
    before = (d / "tool.yaml").read_text()
    r = tactcal("calibrate", "--sim", "-o", "tool.yaml", cwd=d)
    assert r.returncode == 2 and "--force" in r.stderr and "Traceback" not in r.stderr
    assert (d / "tool.yaml").read_text() == before


@pytest.mark.parametrize("args,needle", [
    (["calibrate"], "--sim"),
    (["calibrate", "--sim", "--procedure", "nope.yaml"], "nope.yaml"),
    (["calibrate", "--sim", "--set", "servo.f_des_n=-2"], "servo.f_des_n"),
    (["calibrate", "--sim", "--sim-noise", "loud"], "--sim-noise"),
    (["calibrate", "--robot", "warp://x", "--sensor", "sim://"], "warp"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, args, needle):
    r = tactcal(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*.yaml"))


def test_replay_gives_the_identical_frame(calibrated):
    d, r = calibrated
    live = json.loads(r.stdout)
    assert live["recording"] == "run.mcap"
    rr = tactcal("calibrate", "--replay", "run.mcap", "-o", "replayed.yaml", "--json", cwd=d)
    assert rr.returncode == 0, rr.stderr
    out = json.loads(rr.stdout)
    assert out["frame"]["translation_m"] == live["frame"]["translation_m"]
    assert out["frame"]["quaternion_xyzw"] == live["frame"]["quaternion_xyzw"]


def test_replay_writes_the_frame_to_stdout_with_dash(calibrated):
    """`-o -`: the tool frame on stdout, the messages on stderr, no file named '-'."""
    import yaml

    from tactcal.result.toolframe import from_dict

    d, r = calibrated
    live = json.loads(r.stdout)
    rr = tactcal("calibrate", "--replay", "run.mcap", "-o", "-", cwd=d)
    assert rr.returncode == 0 and not (d / "-").exists(), rr.stderr
    assert "wrote the tool frame to stdout" in rr.stderr
    assert "re-estimating run.mcap: ticks" in rr.stderr  # the replay's progress
    frame = from_dict(yaml.safe_load(rr.stdout), "stdout")
    assert frame.T[:3, 3].tolist() == live["frame"]["translation_m"]
    rr = tactcal("calibrate", "--replay", "run.mcap", "-o", "-", "--json", cwd=d)
    # refused before any frame is written: stdout holds only the --json failure object
    assert rr.returncode == 2 and "both write to stdout" in rr.stderr
    assert json.loads(rr.stdout) == {"ok": False, "exit_code": 2,
                                     "message": rr.stderr.removeprefix("tactcal: error: ").strip()}


def test_the_recording_is_a_rosbag2_mcap_for_a_3d_view(calibrated):
    """What `calibrate --sim` records: one serialization, every message decodable by
    mcap_ros2, /tf_static with the calibrated tactile_tool, /robot_description with it."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from tactcal.result.toolframe import load

    d, _ = calibrated
    tool = load(d / "tool.yaml")
    seen: dict[str, list] = {}
    with open(d / "run.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        assert {c.message_encoding for c in reader.get_summary().channels.values()} == {"cdr"}
        for _, channel, _, msg in reader.iter_decoded_messages():
            seen.setdefault(channel.topic, []).append(msg)
    (tf,) = [t for t in seen["/tf_static"][-1].transforms if t.child_frame_id == "tactile_tool"]
    assert tf.header.frame_id == "lwr_flange"
    v = tf.transform.translation
    assert [v.x, v.y, v.z] == tool.T[:3, 3].tolist()
    assert '<link name="tactile_tool"' in seen["/robot_description"][-1].data
    assert seen["/tactile/image_display"] and seen["/tf"]


def test_truncated_recording_is_one_line_error_or_partial(calibrated):
    d, _ = calibrated
    data = (d / "run.mcap").read_bytes()
    (d / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])
    r = tactcal("calibrate", "--replay", "cut.mcap", "-o", "cut.yaml", cwd=d)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "cut.mcap" in r.stderr
    assert not (d / "cut.yaml").exists()
    # the readable part of a session cut short is no calibration: refused, nothing written
    r = tactcal("calibrate", "--replay", "cut.mcap", "-o", "cut.yaml", "--partial", cwd=d)
    assert "Traceback" not in r.stderr
    assert r.returncode == 4 and not (d / "cut.yaml").exists(), r.stderr
    assert "the recording ends" in r.stderr and "calibrate again" in r.stderr


def test_live_and_replayed_frames_say_the_session_was_complete(calibrated):
    from tactcal.result.toolframe import load

    d, r = calibrated
    assert load(d / "tool.yaml").provenance["session_complete"] is True
    rr = tactcal("calibrate", "--replay", "run.mcap", "-o", "again.yaml", cwd=d)
    assert rr.returncode == 0, rr.stderr
    tf = load(d / "again.yaml")
    assert tf.provenance["session_complete"] is True
    assert tf.provenance["recording_complete"] is True


def _fake_session(path, command, events):
    """A recording with a few ticks and the given (time, kind, text) events."""
    from tactcal.devices import ControlMode, RobotState
    from tactcal.recording import McapRecorder

    rec = McapRecorder(path, joint_names=[f"lwr_a{i}" for i in range(7)])
    rec.metadata({"command": command, "robot": {"name": "lwr4plus"}})
    for k in range(50):
        t = k * 0.004
        for te, kind, text in events:
            if abs(te - t) < 1e-9:
                rec.event(t, kind, text)
        rec.tick(RobotState(t, t, np.zeros(7), np.zeros(7), ControlMode.MONITOR, 1.0, True, ""),
                 None, None, "teach_in")
    rec.close()


def test_replay_refuses_a_verify_recording_and_an_aborted_session(tmp_path):
    _fake_session(tmp_path / "v.mcap", ["tactcal", "verify", "tool.yaml", "--sim"], [])
    r = tactcal("calibrate", "--replay", "v.mcap", "-o", "v.yaml", cwd=tmp_path)
    assert r.returncode == 2 and "tactcal verify" in r.stderr and "Traceback" not in r.stderr
    _fake_session(tmp_path / "c.mcap", ["tactcal", "calibrate", "--sim"],
                  [(0.0, "phase_start", "teach_in"), (0.1, "fault", "interrupted (Ctrl-C)")])
    r = tactcal("calibrate", "--replay", "c.mcap", "-o", "c.yaml", cwd=tmp_path)
    assert r.returncode == 4 and "safe stop at t = 0.1 s during teach-in" in r.stderr
    assert "Ctrl-C" in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*.yaml"))


def test_sim_tool_sets_the_truth(calibrated, tmp_path):
    """--sim-tool FILE: the simulated tool is the file's; the estimate finds it."""
    from tactcal.frames import exp_so3, make_T
    from tactcal.result.toolframe import ToolFrame

    T = make_T(exp_so3([0.3, -2.0, 0.5]), [0.02, -0.04, 0.12])
    ToolFrame(T=T, parent_frame="lwr_flange").save(tmp_path / "true.yaml")
    r = tactcal("calibrate", "--sim", "--sim-tool", "true.yaml", "--json", "-o", "est.yaml",
                "--record", "t.mcap", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert np.allclose(out["truth"]["translation_m"], T[:3, 3], atol=1e-12)
    assert out["error"]["translation_m"] < 0.5e-3


def test_foreign_file_is_refused(tmp_path):
    (tmp_path / "x.mcap").write_text("hello, not a recording")
    r = tactcal("calibrate", "--replay", "x.mcap", cwd=tmp_path)
    assert r.returncode == 2 and "x.mcap" in r.stderr and "Traceback" not in r.stderr


import numpy as np  # noqa: E402  (used by the contract test)


def test_live_frame_missing_the_accuracy_target_is_refused_and_not_written(tmp_path):
    r = tactcal("calibrate", "--sim", "--seed", "4", "-o", "tool.yaml", "--record", "r.mcap",
                "--set", "quality.max_std_translation_m=1e-5", cwd=tmp_path)
    assert r.returncode == 4, r.stderr
    assert "too uncertain: translation 1-sigma" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "tool.yaml").exists() and (tmp_path / "r.mcap").exists()
    # its recording replays to the same refusal
    rr = tactcal("calibrate", "--replay", "r.mcap", "-o", "tool.yaml",
                 "--set", "quality.max_std_translation_m=1e-5", cwd=tmp_path)
    assert rr.returncode == 4 and "too uncertain" in rr.stderr
    assert not (tmp_path / "tool.yaml").exists()
