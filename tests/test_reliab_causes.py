"""The right cause, the right flag (the review's misleading messages).

bench replay offers no --partial it lacks; two different recordings, or a verify recording,
are not replayed as a calibration; a flange fixed to the base or a singular home is named
in the profile (by its file), not blamed on the object later; one glitched full-scale frame
is a sensor glitch, not "over-force: 509 N"; a value just over a bound does not read as the
bound; a 100 MB "tool frame" is refused at once.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import run_cli
from session_util import record_in_small_chunks

from tactcal.drivers.sim import SimRobot, SimSensor
from tactcal.errors import SafetyStop
from tactcal.kinematics import ArmModel
from tactcal.profile import ProfileError, load_procedure, load_robot
from tactcal.recording import McapRecorder
from tactcal.result.toolframe import ToolFrameError, load
from tactcal.run.procedure import Calibration
from tactcal.sim.world import SimWorld

ROBOT_YAML = load_robot("lwr4plus")


def _one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_bench_replay_of_a_damaged_file_offers_no_partial_it_lacks(monkeypatch, capsys,
                                                                   tmp_path):
    path = tmp_path / "run.mcap"
    record_in_small_chunks(path, 200, seed=1)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    code, _, err = run_cli(monkeypatch, capsys, "bench", "replay", str(cut))
    line = _one_line(err)
    assert code == 2 and "bench replay times whole recordings only" in line, line
    assert "pass --partial" not in line


def test_two_different_recordings_are_not_replayed_as_one_run(monkeypatch, capsys, tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    record_in_small_chunks(a, 50, seed=1)
    record_in_small_chunks(b, 50, seed=2)
    code, _, err = run_cli(monkeypatch, capsys, "calibrate", "--robot", f"replay://{a}",
                           "--sensor", f"replay://{b}", "-o", str(tmp_path / "t.yaml"))
    line = _one_line(err)
    assert code == 2 and "the other replay:// URL names another recording" in line, line
    assert not (tmp_path / "t.yaml").exists()


def test_a_verify_recording_is_not_replayed_as_a_calibration(monkeypatch, capsys, tmp_path):
    from session_util import make_ticks

    v = tmp_path / "v.mcap"
    rec = McapRecorder(v, joint_names=[f"j{i}" for i in range(7)])
    rec.metadata({"command": ["tactcal", "verify", "t.yaml", "--sim"]})
    for t in make_ticks(50, seed=1):
        rec.tick(*t)
    rec.close()
    code, _, err = run_cli(monkeypatch, capsys, "calibrate", "--robot", f"replay://{v}",
                           "--sensor", f"replay://{v}", "-o", str(tmp_path / "t.yaml"))
    line = _one_line(err)
    assert code == 2 and "a recording of `tactcal verify`, not of a calibration" in line, line


def _robot_file(tmp_path, **changes) -> str:
    text = (ROBOT_YAML._dir / "lwr4plus.yaml").read_text()
    lines = []
    for ln in text.splitlines():
        key = ln.split(":", 1)[0]
        lines.append(f"{key}: {changes[key]}" if key in changes else ln)
    p = tmp_path / "robot.yaml"
    p.write_text("\n".join(lines) + "\n")
    (tmp_path / "lwr4plus.urdf").write_text((ROBOT_YAML._dir / "lwr4plus.urdf").read_text())
    return str(p)


@pytest.mark.parametrize("changes,needle", [
    ({"flange_link": "lwr_base_link"}, "flange_link: 'lwr_base_link' is fixed to the arm's base"),
    ({"home_q": "[0, 0, 0, 0, 0, 0, 0]"}, "home_q: the arm is singular there"),
    ({"home_q": "[0, 3, 0, 0, 0, 0, 0]"}, "home_q: lwr_a2 at 3 rad is outside its limits"),
])
def test_a_profile_the_arm_cannot_work_from_is_named_by_its_file(tmp_path, changes, needle):
    path = _robot_file(tmp_path, **changes)
    with pytest.raises(ProfileError) as exc:
        ArmModel(load_robot(path))
    assert str(exc.value).startswith(f"robot profile {path}: {needle}"), str(exc.value)


def test_the_profiles_homes_are_far_from_singular():
    for name in ("lwr4plus", "panda"):
        ArmModel(load_robot(name))


def test_one_full_scale_glitch_frame_is_a_glitch_not_an_over_force(profiles):
    rp, sp, pp = profiles
    world = SimWorld(rp, sp, seed=1, noise="realistic")

    class Glitching(SimSensor):
        calls = 0

        def latest(self):
            fr = super().latest()
            self.calls += 1
            if self.calls == 1500:  # in EP1: every taxel at its pressed end, once
                raw = np.zeros_like(fr.raw)
                fr = dataclasses.replace(fr, raw=raw, pressure=np.full(
                    fr.pressure.shape, float(sp.full_scale) - 100.0, np.float32))
            return fr

    cal = Calibration(SimRobot(world, rp, 0.004), Glitching(world, sp), rp, sp, pp)
    with pytest.raises(SafetyStop) as exc:
        cal.run()
    msg = str(exc.value)
    assert msg.startswith("the tactile frame reads 256 of the 256 taxels fully pressed at "
                          "once"), msg
    assert "over-force" not in msg and "a glitch of the sensor or its link" in msg


def test_a_value_just_over_a_bound_does_not_read_as_the_bound():
    with pytest.raises(ProfileError, match=r"servo.max_force_n: 20.000001 is out of range "
                                           r"\(allowed: 0 < value <= 20 N\)"):
        load_procedure("default", ["servo.max_force_n=20.000001"])


def test_a_tool_frame_of_megabytes_is_refused_at_once(tmp_path):
    p = tmp_path / "tool.yaml"
    p.write_text("parent_frame: lwr_flange\nprovenance:\n  note: '" + "x" * 2_000_000 + "'\n")
    with pytest.raises(ToolFrameError, match=r"tool.yaml: 2.0 MB, not a tool frame"):
        load(p)


@pytest.mark.parametrize("reading", ["falling", "rising"])
def test_doctor_does_not_call_a_pad_of_zeros_healthy(profiles, reading):
    from tactcal.health.sensor import check_sensor
    from tactcal.profile import load_profile
    from tactcal.registry import DeviceContext

    rp, _, _ = profiles
    sp = load_profile("sensor", "myrmex16", {"reading": reading})
    world = SimWorld(rp, sp, seed=0)
    zeros = np.zeros((sp.rows, sp.cols), np.uint16)
    world.taxel_raw = lambda: zeros  # the module sends frames, its taxels nothing
    world.taxel_sample = lambda: (zeros, world.time)
    health = check_sensor("sim://", 0.2, DeviceContext(rp, sp, world))
    assert not health.healthy
    assert health.problems[0].startswith("every taxel reads exactly 0 unloaded, as no measuring "
                                         "pad does"), health.problems
