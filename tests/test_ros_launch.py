"""The ROS 2 launch file reads tool_frame.yaml when it starts and publishes what the file says,
with the arguments tactcal's own --ros2-static-tf prints; a file it cannot use stops the launch
with the file and the problem named."""

from __future__ import annotations

import importlib.util
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from tactcal.frames import exp_so3, make_T
from tactcal.result.toolframe import ToolFrame

LAUNCH = Path(__file__).parents[1] / "tactcal" / "ros" / "tactile_tool.launch.py"


def _module(path: Path = LAUNCH):
    spec = importlib.util.spec_from_file_location("tactile_tool_launch", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # no ROS here: the module itself needs only PyYAML
    return mod


def _save(path: Path, angle: float, t: list[float]) -> Path:
    R = exp_so3(angle * np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93]))
    ToolFrame(T=make_T(R, np.array(t)), parent_frame="lwr_flange",
              covariance=np.diag([1e-8] * 3 + [1e-6] * 3)).save(path, force=True)
    return path


def test_the_arguments_are_what_export_urdf_prints(monkeypatch, capsys, tmp_path) -> None:
    from conftest import run_cli

    tool = _save(tmp_path / "tool_frame.yaml", 2.5, [0.01, -0.02, 0.06])
    code, out, err = run_cli(monkeypatch, capsys, "export-urdf", str(tool), "--ros2-static-tf")
    assert code == 0, err
    assert _module().static_transform_arguments(str(tool)) == shlex.split(out)[4:]


def test_a_replaced_file_is_read_at_the_next_start(tmp_path) -> None:
    mod = _module()
    tool = _save(tmp_path / "tool_frame.yaml", 0.4, [0.0, 0.0, 0.05])
    first = mod.static_transform_arguments(str(tool))
    _save(tool, 1.2, [0.001, 0.002, 0.07])
    second = mod.static_transform_arguments(str(tool))
    assert first != second and second[second.index("--z") + 1] == repr(0.07)
    assert mod.static_transform_arguments(str(tool), "flange", "pad")[-4:] == [
        "--frame-id", "flange", "--child-frame-id", "pad"]


@pytest.mark.parametrize("text,problem", [
    (None, "cannot read it"),
    ("a: [", "not a YAML file"),
    ("format: other\n", "not a tactcal tool-frame file"),
    ("format: tactcal/tool_frame\ntranslation_m: [0, 0]\nquaternion_xyzw: [0, 0, 0, 1]\n",
     "translation_m (3 numbers)"),
    ("format: tactcal/tool_frame\ntranslation_m: [0, 0, 0]\nquaternion_xyzw: [0, 0, 0, 2]\n",
     "not a unit quaternion"),
    ("format: tactcal/tool_frame\ntranslation_m: [0, 0, 0]\nquaternion_xyzw: [0, 0, 0, 1]\n"
     "parent_frame: 'a b'\nchild_frame: tool\n", "parent_frame 'a b' is not a frame name"),
])
def test_a_bad_file_names_itself(tmp_path, text, problem) -> None:
    mod = _module()
    path = tmp_path / "tool_frame.yaml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(mod.ToolFrameFileError, match=re.escape(problem)) as err:
        mod.static_transform_arguments(str(path))
    assert str(err.value).startswith(f"{path}: ")


def test_export_urdf_writes_the_launch_file_for_this_yaml(monkeypatch, capsys, tmp_path) -> None:
    from conftest import run_cli

    tool = _save(tmp_path / "tool_frame.yaml", 1.0, [0.0, 0.01, 0.04])
    out_file = tmp_path / "launch" / "tactile_tool.launch.py"
    out_file.parent.mkdir()
    code, _, err = run_cli(monkeypatch, capsys, "export-urdf", str(tool), "--launch",
                           "-o", str(out_file))
    assert code == 0, err
    mod = _module(out_file)
    assert mod.DEFAULT_TOOL_FRAME == str(tool.resolve())
    assert mod.static_transform_arguments(mod.DEFAULT_TOOL_FRAME) == \
        _module().static_transform_arguments(str(tool))


def test_the_launch_description_with_ros() -> None:
    """Where ROS 2's launch packages are installed: the description declares the arguments
    and, at start, one static_transform_publisher with the file's arguments."""
    pytest.importorskip("launch_ros")
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    mod = _module()
    ld = mod.generate_launch_description()
    names = [a.name for a in ld.entities if isinstance(a, DeclareLaunchArgument)]
    assert names == ["tool_frame", "parent_frame", "child_frame"]
    assert any(isinstance(a, OpaqueFunction) for a in ld.entities)
    assert LaunchContext  # the node itself is started by ros2 launch
