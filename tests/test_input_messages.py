"""Issue 12 items 7 and 11: bad input is one line naming the right culprit, exit 2, no traceback."""

from __future__ import annotations

import pytest
from conftest import run_cli

from tactcal.profile import ProfileError, load_procedure


def test_profile_not_utf8_is_one_line(tmp_path):
    p = tmp_path / "latin1.yaml"
    p.write_bytes("name: caf\xe9\nservo: {f_des_n: 1.0}\n".encode("latin-1"))
    with pytest.raises(ProfileError, match=rf"^{p}: not a text file \(not UTF-8 at byte 9\)$"):
        load_procedure(str(p))


@pytest.mark.parametrize("text,needle", [
    ("name: x\nservo:\n  f_des_n: 1.0\n  max_force_n: 5.0\n  f_des_n: 4.0\n",
     "line 5: duplicate key 'f_des_n' (first on line 3)"),
    ("name: x\nservo: {f_des_n: 1.0}\nservo: {max_force_n: 50}\n",
     "line 3: duplicate key 'servo' (first on line 2)"),
    ("name: x\nservo: &a {f_des_n: 1.0}\nep1: &a {speed_m_s: 0.01}\nverify: *a\n",
     "line 3: duplicate anchor 'a' (first on line 2)"),
    ("name: x\nservo: {f_des_n: !!python/name:os.system ''}\n", "no tags"),
    ("name: x\nservo: {f_des_n: 1.0\n", "not valid YAML: line 3"),
    ("name: x\x00\n", "character #x0000"),
    ("[" * 3000, "nested too deeply"),
])
def test_profile_yaml_problems_name_line_and_key(tmp_path, text, needle):
    p = tmp_path / "p.yaml"
    p.write_text(text)
    with pytest.raises(ProfileError) as exc:
        load_procedure(str(p))
    msg = str(exc.value)
    assert msg.startswith(f"{p}: ") and needle in msg and "\n" not in msg, msg


def test_cli_profile_not_utf8(monkeypatch, capsys, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_bytes(b"\xff\xfe name: x\n")
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, "calibrate", "--sim", "--procedure", str(p))
    assert code == 2 and "not UTF-8" in err and "Traceback" not in err


# --------------------------------------------------------------------------- tool frames (item 6)

def _tool(tmp_path, t=(0.01, -0.02, 0.05), cov=None, name="t.yaml"):
    import numpy as np

    from tactcal.frames import R_from_rpy, make_T
    from tactcal.result.toolframe import ToolFrame

    frame = ToolFrame(T=make_T(R_from_rpy(np.array([0.1, -0.2, 0.3])), np.array(t, float)),
                      parent_frame="lwr_flange")
    d = frame.to_dict()
    if cov is not None:
        d["covariance"] = cov
    import yaml

    p = tmp_path / name
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


@pytest.mark.parametrize("t", [(1e300, 0.0, 0.0), (0.0, 0.0, 1.6), (1.0, 1.0, 0.6), (-2.0, 0, 0)])
def test_tool_longer_than_any_arm_is_refused(tmp_path, t):
    from tactcal.result.toolframe import ToolFrameError, load

    p = _tool(tmp_path, t)
    with pytest.raises(ToolFrameError, match=rf"^{p}: translation_m: .* m from the flange; "
                                             r"a tool is at most 1.5 m"):
        load(p)


def test_tool_of_plausible_length_loads(tmp_path):
    from tactcal.result.toolframe import load

    assert load(_tool(tmp_path, (0.0, 0.3, 1.2))).translation[2] == 1.2


@pytest.mark.parametrize("cov,needle", [
    ([[1e300 if i == j else 0.0 for j in range(6)] for i in range(6)], "covariance"),
    ([[1e200 * (i + 1) * (j + 1) for j in range(6)] for i in range(6)], "covariance"),
    ([[4.0 if i == j == 0 else 0.0 for j in range(6)] for i in range(6)], "covariance"),
    ([[20.0 if i == j == 5 else 0.0 for j in range(6)] for i in range(6)], "covariance"),
])
def test_covariance_must_be_plausible(tmp_path, cov, needle):
    from tactcal.result.toolframe import ToolFrameError, load

    with pytest.raises(ToolFrameError, match=rf"{needle}: .*1-sigma"):
        load(_tool(tmp_path, cov=cov))


def test_save_refuses_an_implausible_frame(tmp_path):
    import numpy as np

    from tactcal.result.toolframe import ToolFrame, ToolFrameError

    T = np.eye(4)
    T[0, 3] = 1e300
    with pytest.raises(ToolFrameError, match="translation_m"):
        ToolFrame(T=T, parent_frame="lwr_flange").save(tmp_path / "x.yaml")
    assert not (tmp_path / "x.yaml").exists()


@pytest.mark.parametrize("command", [
    ["export-urdf", "{p}"], ["export-urdf", "{p}", "--ros2-static-tf"],
    ["export-urdf", "{p}", "--xacro"], ["verify", "{p}", "--sim"],
    ["calibrate", "--sim", "--sim-tool", "{p}"],
])
def test_commands_refuse_a_huge_tool(monkeypatch, capsys, tmp_path, command):
    p = _tool(tmp_path, (1e300, 0.0, 0.0))
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(monkeypatch, capsys, *[c.format(p=p) for c in command])
    assert code == 2 and "a tool is at most 1.5 m" in err and "Traceback" not in err, err
    assert out == ""
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.yaml"]  # no recording, no output


def test_verification_refuses_a_huge_frame_given_in_python(profiles):
    import numpy as np

    from tactcal.drivers.sim import robot_from_url, sensor_from_url
    from tactcal.errors import InputError
    from tactcal.registry import DeviceContext
    from tactcal.result.toolframe import ToolFrame
    from tactcal.run.verification import Verification
    from tactcal.sim.world import SimWorld

    rp, sp, pp = profiles
    T = np.eye(4)
    T[0, 3] = 1e300
    ctx = DeviceContext(rp, sp, SimWorld(rp, sp, seed=0, noise="none"))
    with pytest.raises(InputError, match="a tool is at most 1.5 m"):
        Verification(ToolFrame(T=T, parent_frame="lwr_flange"), robot_from_url("sim://", ctx),
                     sensor_from_url("sim://", ctx), rp, sp, pp).run()


def test_tool_frame_key_given_twice_is_refused(tmp_path):
    from tactcal.result.toolframe import ToolFrameError, load

    p = _tool(tmp_path)
    p.write_text(p.read_text() + "translation_m: [0.5, 0.0, 0.0]\n")
    with pytest.raises(ToolFrameError, match=r"line \d+: not valid YAML \(duplicate key "
                                             r"'translation_m' \(first on line 5\)\)"):
        load(p)


# --------------------------------------------------------------------------- item 7: tracebacks

@pytest.mark.parametrize("command", [
    ["calibrate", "--sim", "--seed", "-1"], ["verify", "t.yaml", "--sim", "--seed", "-3"],
    ["sim", "krc", "--seed", "-1", "--duration", "0.1"],
    ["sim", "cell", "--seed", "-1", "--duration", "0.1"],
    ["sim", "sensor", "--seed", "-1", "--duration", "0.1"],
])
def test_negative_seed_is_one_line(monkeypatch, capsys, tmp_path, command):
    _tool(tmp_path)
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(monkeypatch, capsys, *command)
    assert code == 2 and "--seed -" in err and "must be 0 or more" in err, err
    assert "Traceback" not in err and out == ""
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.yaml"]


@pytest.fixture(scope="module")
def teach_in_failed(tmp_path_factory):
    """A recording of a run that stopped in teach-in (the operator took too long)."""
    import subprocess
    import sys

    d = tmp_path_factory.mktemp("ti")
    r = subprocess.run([sys.executable, "-c", "from tactcal.cli import main; main()", "calibrate",
                        "--sim", "--set", "teach_in.timeout_s=0.5", "--record", "ti.mcap"],
                       cwd=d, capture_output=True, text=True, timeout=300)
    assert r.returncode == 3 and "teach_in did not finish" in r.stderr, r.stderr
    return d / "ti.mcap"


@pytest.mark.parametrize("command", [["calibrate", "--replay", "{p}", "-o", "out.yaml"],
                                     ["bench", "replay", "{p}"]])
def test_replay_of_a_run_stopped_in_teach_in(monkeypatch, capsys, tmp_path, teach_in_failed,
                                             command):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, *[c.format(p=teach_in_failed) for c in command])
    assert err.count("error:") == 1 and "Traceback" not in err
    if command[0] == "calibrate":  # the validity gate: the data do not support a frame
        assert code == 4 and "during teach-in" in err and "teach_in did not finish" in err, err
    else:  # bench replay times the estimators: there is nothing for them to do
        assert code == 2, err
        assert "nothing to re-estimate" in err and "teach-in ended without a contact" in err
        assert "the recorded run stopped: teach_in did not finish" in err
    assert not (tmp_path / "out.yaml").exists()


def test_calibrate_replay_refuses_a_verify_recording(monkeypatch, capsys, tmp_path):
    """A verify session re-estimated as a calibration wrote a frame 35 mm off, silently."""
    from tactcal.recording import McapRecorder

    rec = McapRecorder(tmp_path / "v.mcap", joint_names=[f"j{i}" for i in range(7)])
    rec.metadata({"command": ["tactcal", "verify", "t.yaml", "--sim"]})
    rec.event(0.0, "phase_start", "pivot")  # a recording without data is not kept
    rec.close()
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, "calibrate", "--replay", "v.mcap", "-o", "o.yaml")
    assert code == 2 and "a recording of `tactcal verify`, not of a calibration" in err, err
    assert not (tmp_path / "o.yaml").exists()


# --------------------------------------------------------------------------- item 9: strict JSON

def test_print_json_writes_null_for_non_finite(capsys):
    import json

    import numpy as np

    from tactcal.commands.common import print_json

    print_json({"a": float("nan"), "b": [1.0, float("inf"), -float("inf")],
                "c": np.array([np.nan, 2.0]), "d": np.float64("nan"), "e": {"f": np.float32(1.5)},
                "g": (np.inf, 3), "h": np.int64(4), "i": True})
    text = capsys.readouterr().out
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}")) == {
        "a": None, "b": [1.0, None, None], "c": [None, 2.0], "d": None, "e": {"f": 1.5},
        "g": [None, 3], "h": 4, "i": True}


def test_doctor_json_is_strict(monkeypatch, capsys):
    import json

    from tactcal.commands import doctor

    def no_link(url, duration, ctx):  # what an FRI link that never answered reports
        return {"healthy": False, "url": url, "problems": ["no packet"], "packets": 0,
                "stats": {"answer_latency_s": {"median": float("nan"), "max": float("nan")},
                          "cycle_jitter_s": float("nan")}, "cycle_s": 0.004}

    monkeypatch.setattr(doctor, "robot_health", no_link)
    code, out, _ = run_cli(monkeypatch, capsys, "doctor", "--robot", "sim://", "--json")
    assert code == 1
    report = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert report["robot"]["stats"]["answer_latency_s"]["median"] is None


# --------------------------------------------------------------------------- item 11: options

@pytest.mark.parametrize("command,needle", [
    (["calibrate", "--sim", "-o", "newdir/"], "newdir/: ends in '/'"),
    (["calibrate", "--sim", "-o", "adir"], "adir: is a directory"),
    (["calibrate", "--sim", "--record", "newdir/"], "newdir/: ends in '/'"),
    (["calibrate", "--sim", "--record", "adir"], "adir: is a directory"),
    (["verify", "t.yaml", "--sim", "--record", "newdir/"], "newdir/: ends in '/'"),
    (["export-urdf", "t.yaml", "-o", "newdir/"], "newdir/: ends in '/'"),
    (["export-urdf", "t.yaml", "-o", "adir"], "adir: is a directory"),
    (["export-urdf", "t.yaml", "--ros2-static-tf", "-o", "adir/"], "adir/: ends in '/'"),
])
def test_output_named_as_a_directory_is_refused(monkeypatch, capsys, tmp_path, command, needle):
    _tool(tmp_path)
    (tmp_path / "adir").mkdir()
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(monkeypatch, capsys, *command)
    assert code == 2 and needle in err and err.count("error:") == 1, err
    assert "Traceback" not in err and "Teach-in" not in err and out == ""
    assert sorted(x.name for x in tmp_path.iterdir()) == ["adir", "t.yaml"]
    assert list((tmp_path / "adir").iterdir()) == []


@pytest.mark.parametrize("command,needle", [
    (["calibrate", "--sim", "--partial"], "--partial only applies with --replay"),
    (["calibrate", "--replay", "r.mcap", "--record", "x.mcap"], "--record"),
    (["calibrate", "--replay", "r.mcap", "--wire"], "--wire"),
    (["calibrate", "--replay", "r.mcap", "--seed", "3"], "--seed"),
    (["calibrate", "--replay", "r.mcap", "--sim-noise", "paper"], "--sim-noise"),
    (["calibrate", "--robot", "fri://127.0.0.1:49939?krc=127.0.0.1", "--sensor",
      "serial:///dev/null", "--seed", "3"], "--seed"),
    (["verify", "t.yaml", "--replay", "r.mcap", "--seed", "3"], "--seed"),
])
def test_options_that_do_not_apply_are_refused(monkeypatch, capsys, tmp_path, command, needle):
    _tool(tmp_path)
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, *command)
    assert code == 2 and needle in err and "appl" in err, err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.yaml"]


# --------------------------------------------------------------------------- junk tick channels

def _junk_session(path, seqs, payload=b"junk" * 16, library="another tool", two=False):
    """An MCAP file with a /tactcal/tick channel (right schema name) that tactcal did not write."""
    from mcap.writer import CompressionType, Writer

    from tactcal.recording import cdr
    from tactcal.recording.channels import TOPIC_TICK

    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start(profile="ros2", library=library)
        sid = w.register_schema(cdr.TICK.name, "ros2msg", b"")
        chs = [w.register_channel(TOPIC_TICK, "cdr", sid) for _ in range(2 if two else 1)]
        for i, s in enumerate(seqs):
            w.add_message(chs[i % len(chs)], log_time=i * 1000, data=payload,
                          publish_time=i * 1000, sequence=s)
        w.finish()
    return path


@pytest.mark.parametrize("seqs,two,needle", [
    ([0, 0, 0], False, "junk /tactcal/tick channel: its sequence numbers go from 0 to 0"),
    ([5, 3], False, "junk /tactcal/tick channel: its sequence numbers go from 5 to 3"),
    ([0, 1, 2, 3], True, "junk /tactcal/tick channel: a second channel with this topic"),
])
def test_junk_tick_channel_is_named_as_such(tmp_path, seqs, two, needle):
    from tactcal.recording import SessionError, open_session

    p = _junk_session(tmp_path / "j.mcap", seqs, two=two)
    with pytest.raises(SessionError) as exc:
        open_session(p)
    msg = str(exc.value)
    assert needle in msg and "written by 'another tool', not by tactcal" in msg, msg
    assert "missing" not in msg


def test_real_gap_is_still_a_gap(tmp_path):
    from tactcal.recording import SessionError, open_session

    with pytest.raises(SessionError, match=r"/tactcal/tick messages 2\.\.4 missing"):
        open_session(_junk_session(tmp_path / "j.mcap", [0, 1, 5]))


@pytest.mark.parametrize("command", [["calibrate", "--replay", "j.mcap", "-o", "o.yaml"],
                                     ["bench", "replay", "j.mcap"]])
def test_junk_tick_payloads_are_one_line(monkeypatch, capsys, tmp_path, command):
    """Counting sequences but junk payloads: a 40 GB allocation (MemoryError) before."""
    _junk_session(tmp_path / "j.mcap", [0, 1, 2])
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, *command)
    assert code == 2 and err.count("error:") == 1 and "Traceback" not in err, err
    assert "does not decode" in err and "written by 'another tool', not by tactcal" in err
    assert not (tmp_path / "o.yaml").exists()


# --------------------------------------------------------------------------- more of the kinds

@pytest.mark.parametrize("axes", ["[x-x]", "[y, -z+z]", "[x+y-x-y]"])
def test_pivot_axis_that_cancels_is_refused(axes):
    """'x-x' matches the axis pattern but is no direction: the pivot would turn about NaN."""
    with pytest.raises(ProfileError, match=r"verify.pivot_axes: .*terms cancel"):
        load_procedure("default", [f"verify.pivot_axes={axes}"])


@pytest.mark.parametrize("args,needle", [
    (["--seconds", "inf"], "--seconds"), (["--seconds", "nan"], "--seconds"),
    (["--seconds", "1e6"], "--seconds"), (["--rate-hz", "inf"], "--rate-hz"),
    (["--rate-hz", "1e9"], "--rate-hz"),
])
def test_bench_replay_synthetic_length_is_bounded(monkeypatch, capsys, args, needle):
    code, _, err = run_cli(monkeypatch, capsys, "bench", "replay", *args)
    assert code == 2 and needle in err and "Traceback" not in err, err


@pytest.mark.parametrize("url,needle", [
    ("sim://?cycle=abc", "cycle='abc'"), ("sim://?cycle=nan", "cycle='nan'"),
    ("sim://?cycle=0", "cycle='0'"), ("sim://?cycle=-1", "cycle='-1'"),
    ("sim://?cylce=0.004", "unknown option(s) cylce"),
    ("fri://[::1", "not a valid URL"),
])
def test_bad_device_urls_are_one_line(monkeypatch, capsys, url, needle):
    code, _, err = run_cli(monkeypatch, capsys, "doctor", "--robot", url, "--duration", "0.2")
    assert code == 2 and needle in err and "Traceback" not in err, err


def test_sim_sensor_url_takes_no_options(monkeypatch, capsys):
    code, _, err = run_cli(monkeypatch, capsys, "doctor", "--robot", "sim://", "--sensor",
                           "sim://?rate=5", "--duration", "0.2")
    assert code == 2 and "unknown option(s) rate" in err, err


def test_home_outside_the_joint_limits_is_refused(tmp_path):
    from importlib import resources

    from tactcal.kinematics import ArmModel
    from tactcal.profile import load_robot

    folder = resources.files("tactcal.profiles") / "robots"
    text = (folder / "lwr4plus.yaml").read_text().replace(
        "urdf: lwr4plus.urdf", f"urdf: {folder / 'lwr4plus.urdf'}").replace(
        "home_q: [0.0, 0.6,", "home_q: [0.0, 3.0,")
    p = tmp_path / "r.yaml"
    p.write_text(text)
    with pytest.raises(ProfileError, match=r"home_q: lwr_a2 at 3 rad is outside its limits"):
        ArmModel(load_robot(str(p)))


def test_a_bad_file_is_blamed_even_with_an_unrelated_set(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text("name: x\nservo: {f_des_n: 4.0}\n")  # above half the default 5 N cap
    with pytest.raises(ProfileError, match=rf"^{p}: servo.f_des_n: 4 N is above"):
        load_procedure(str(p), ["servo.settle_s=2"])
    # and an option that fixes the file makes it load
    assert load_procedure(str(p), ["servo.max_force_n=10"]).servo.f_des_n == 4.0


def test_alias_bomb_is_refused(tmp_path):
    """Nine levels of nine aliases: 9**9 leaves once expanded (pydantic would walk them all)."""
    lines = ["name: x", "a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for i in range(1, 10):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    p = tmp_path / "bomb.yaml"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ProfileError, match="aliases expand"):
        load_procedure(str(p))


# --------------------------------------------------------------------------- not regular files

@pytest.mark.parametrize("command,needle", [
    (["verify", "/dev/zero", "--sim"], "/dev/zero: not a regular file"),
    (["export-urdf", "/dev/zero"], "/dev/zero: not a regular file"),
    (["calibrate", "--sim", "--sim-tool", "/dev/zero"], "/dev/zero: not a regular file"),
    (["calibrate", "--sim", "--procedure", "/dev/zero"], "/dev/zero: not a regular file"),
    (["calibrate", "--sim", "--profile", "adir"], "adir: not a regular file"),
    (["calibrate", "--replay", "/dev/zero", "-o", "o.yaml"], "/dev/zero: not a regular file"),
    (["bench", "replay", "/dev/zero"], "/dev/zero: not a regular file"),
    (["export-urdf", "t.yaml", "--robot-urdf", "/dev/zero"], "/dev/zero: not a regular file"),
])
def test_devices_and_directories_as_input_files(monkeypatch, capsys, tmp_path, command, needle):
    """/dev/zero was read to the end (memory) as a tool frame, profile, recording or URDF."""
    _tool(tmp_path)
    (tmp_path / "adir").mkdir()
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, *command)
    assert code == 2 and needle in err and "Traceback" not in err, err


@pytest.mark.parametrize("command", [
    ["calibrate", "--sim", "-o", "pipe", "--force"],
    ["calibrate", "--sim", "--record", "pipe", "--force"],
    ["verify", "t.yaml", "--sim", "--record", "pipe", "--force"],
    ["export-urdf", "t.yaml", "-o", "pipe", "--force"],
])
def test_force_never_replaces_a_device_or_pipe(monkeypatch, capsys, tmp_path, command):
    """As root, the atomic rename would put a file where /dev/null was."""
    import os
    import stat

    _tool(tmp_path)
    os.mkfifo(tmp_path / "pipe")
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, *command)
    assert code == 2 and "pipe: not a regular file" in err, err
    assert stat.S_ISFIFO((tmp_path / "pipe").stat().st_mode)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["pipe", "t.yaml"]
