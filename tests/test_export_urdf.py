"""export-urdf: fragment, merged URDF and xacro each load back in Pinocchio to the YAML's e_T_s."""

from __future__ import annotations

import shlex
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from conftest import run_cli as _cli
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from tactcal.errors import InputError
from tactcal.frames import R_from_rpy, make_T
from tactcal.profile import load_robot, load_sensor
from tactcal.result import urdf_export as ue
from tactcal.result.toolframe import ToolFrame, load

TOL = 1e-9
LWR = load_robot("lwr4plus")
PANDA = load_robot("panda")


def _frame(parent: str = "lwr_flange", rpy=(0.3, -1.2, 2.5), t=(0.0123, -0.0456, 0.0789),
           child: str = "tactile_tool") -> ToolFrame:
    return ToolFrame(T=make_T(R_from_rpy(np.array(rpy)), np.array(t)), parent_frame=parent,
                     child_frame=child)


def _pad() -> ue.PadBox:
    return ue.PadBox.from_sensor(load_sensor("myrmex16"))


def _pin_T(urdf_text: str, parent: str, child: str, q: np.ndarray | None = None):
    """parent_T_child and the model, loaded here independently of urdf_export."""
    model = pin.buildModelFromXML(urdf_text)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model) if q is None else q)
    fp = model.getFrameId(parent, pin.FrameType.BODY)
    fc = model.getFrameId(child, pin.FrameType.BODY)
    assert fp < len(model.frames) and fc < len(model.frames)
    return data.oMf[fp].inverse().homogeneous @ data.oMf[fc].homogeneous, model


def _wrap(fragment: str, parent: str) -> str:
    return f'<robot name="t"><link name="{parent}"/>{fragment}</robot>'


rotations = st.one_of(
    st.integers(0, 2**32 - 1).map(lambda s: Rotation.random(random_state=s).as_matrix()),
    # at and near gimbal lock (pitch +-90 deg), where rpy is hardest
    st.tuples(st.floats(-3, 3), st.sampled_from([-1.0, 1.0]), st.floats(-15, -2),
              st.floats(-3, 3)).map(
        lambda a: R_from_rpy(np.array([a[0], a[1] * (np.pi / 2 - 10 ** a[2]), a[3]]))),
)
translations = st.tuples(*[st.floats(-0.5, 0.5, allow_nan=False)] * 3)


# --------------------------------------------------------------------------- round trips


@settings(max_examples=40, deadline=None)
@given(R=rotations, t=translations)
def test_fragment_loads_back_to_the_same_transform(R, t) -> None:
    tf = ToolFrame(T=make_T(R, np.array(t)), parent_frame="lwr_flange")
    text = ue.fragment(tf, pad=_pad())
    T, model = _pin_T(_wrap(text, "lwr_flange"), "lwr_flange", "tactile_tool")
    assert np.max(np.abs(T - tf.T)) < TOL
    assert model.existFrame("lwr_flange_to_tactile_tool")


def test_yaml_to_fragment_round_trip(tmp_path) -> None:
    _frame().save(tmp_path / "tool.yaml")
    tf = load(tmp_path / "tool.yaml")
    result = ue.export(tf, "fragment", pad=_pad())
    T, _ = _pin_T(_wrap(result.text, "lwr_flange"), "lwr_flange", "tactile_tool")
    assert np.max(np.abs(T - tf.T)) < TOL and result.error < TOL


def test_origin_floats_are_repr_exact() -> None:
    tf = _frame(t=(0.1 + 0.2, -1e-17, 2.0 / 3.0))
    origin = ET.fromstring(_wrap(ue.fragment(tf), "lwr_flange")).find("joint/origin")
    assert [float(v) for v in origin.get("xyz").split()] == [float(v) for v in tf.translation]
    rpy = [float(v) for v in origin.get("rpy").split()]
    assert np.max(np.abs(R_from_rpy(np.array(rpy)) - tf.rotation)) < 5e-15


@pytest.mark.parametrize("robot", [LWR, PANDA], ids=["lwr4plus", "panda"])
def test_merged_urdf_loads_back_to_the_same_transform(robot) -> None:
    tf = _frame(parent=robot.flange_link)
    original = robot.urdf_path().read_text()
    result = ue.export(tf, "merged", robot_urdf=robot.urdf_path(), pad=_pad())
    merged = result.text
    # the flange -> tool transform, at the zero pose and at a random one
    T, model = _pin_T(merged, robot.flange_link, "tactile_tool")
    assert np.max(np.abs(T - tf.T)) < TOL
    q = pin.randomConfiguration(model)
    Tq, _ = _pin_T(merged, robot.flange_link, "tactile_tool", q)
    assert np.max(np.abs(Tq - tf.T)) < TOL
    # the arm itself is unchanged: same joints, and the file is kept byte for byte
    arm = pin.buildModelFromXML(original)
    assert list(model.names) == list(arm.names)
    start = merged.rindex("\n", 0, merged.index("<!-- tactile tool frame from tactcal")) + 1
    end = merged.rindex("</robot>")
    assert merged[:start] + merged[end:] == original
    root = ET.fromstring(merged)
    assert [el.get("name") for el in root.findall("link")][-1] == "tactile_tool"


def test_merged_keeps_crlf_and_tabs(tmp_path) -> None:
    arm = ('<?xml version="1.0"?>\r\n<robot name="a">\r\n\t<link name="base"/>\r\n'
           '\t<joint name="j" type="revolute">\r\n\t\t<parent link="base"/><child link="f"/>\r\n'
           '\t\t<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>\r\n'
           '\t</joint>\r\n\t<link name="f"/>\r\n</robot>\r\n')
    path = tmp_path / "arm.urdf"
    path.write_bytes(arm.encode())
    merged = ue.export(_frame(parent="f"), "merged", robot_urdf=path).text
    assert "\n" not in merged.replace("\r\n", "")
    assert "\r\n\t<joint name=\"f_to_tactile_tool\"" in merged
    assert merged.endswith("\t<link name=\"tactile_tool\"/>\r\n</robot>\r\n")
    T, _ = _pin_T(merged, "f", "tactile_tool")
    assert np.max(np.abs(T - _frame(parent="f").T)) < TOL


def _xacro_top(tmp_path: Path, macro_text: str, arm: Path, calls: str) -> Path:
    (tmp_path / "tool.urdf.xacro").write_text(macro_text)
    text = arm.read_text()
    head, _, rest = text.partition("<robot ")
    at = rest.rindex("</robot>")
    top = (head + '<robot xmlns:xacro="http://www.ros.org/wiki/xacro" ' + rest[:at]
           + '  <xacro:include filename="tool.urdf.xacro"/>\n' + calls + rest[at:])
    path = tmp_path / "arm_with_tool.urdf.xacro"
    path.write_text(top)
    return path


def test_xacro_expands_with_the_xacro_package_to_the_same_transform(tmp_path, monkeypatch) -> None:
    xacro = pytest.importorskip(
        "xacro", reason="the xacro package (test extra, xacro==2.1.1) is not installed here")
    tf = _frame()
    result = ue.export(tf, "xacro", pad=_pad())
    assert "expanded with xacro" in result.how
    name = ue.default_macro_name(tf, "tactile_tool")
    top = _xacro_top(tmp_path, result.text, LWR.urdf_path(),
                     f'  <xacro:{name} parent="lwr_flange"/>\n'
                     f'  <xacro:{name} parent="lwr_link_7" prefix="spare_"/>\n')
    monkeypatch.chdir(tmp_path)  # xacro resolves includes from the working directory
    urdf = xacro.process_file(top.name).toxml()
    T, model = _pin_T(urdf, "lwr_flange", "tactile_tool")
    assert np.max(np.abs(T - tf.T)) < TOL
    assert model.existFrame("lwr_flange_to_tactile_tool")
    T2, _ = _pin_T(urdf, "lwr_link_7", "spare_tactile_tool")
    assert np.max(np.abs(T2 - tf.T)) < TOL
    assert model.existFrame("lwr_link_7_to_spare_tactile_tool")


def test_xacro_check_without_the_xacro_package(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "xacro", None)  # import xacro -> ImportError
    tf = _frame()
    result = ue.export(tf, "xacro", pad=_pad())
    assert "by hand" in result.how and result.error < TOL
    urdf, how = ue.expand_xacro(result.text, "lwr_flange", ue.default_macro_name(tf, "tactile_tool"))
    T, _ = _pin_T(urdf, "lwr_flange", "tactile_tool")
    assert np.max(np.abs(T - tf.T)) < TOL


# --------------------------------------------------------------------------- pad box


def test_pad_box_lies_behind_the_surface() -> None:
    text = ue.fragment(_frame(), pad=ue.PadBox.from_sensor(load_sensor("myrmex16"), 0.003))
    link = ET.fromstring(_wrap(text, "lwr_flange")).find("link[@name='tactile_tool']")
    for tag in ("visual", "collision"):
        el = link.find(tag)
        size = [float(v) for v in el.find("geometry/box").get("size").split()]
        z = float(el.find("origin").get("xyz").split()[2])
        assert size == pytest.approx([0.08, 0.08, 0.003])
        assert z + size[2] / 2 == pytest.approx(0.0, abs=1e-15)  # top face at z = 0
        assert z < 0


def test_pad_box_size_follows_the_sensor_profile(tmp_path) -> None:
    prof = yaml.safe_load(_sensor_yaml().read_text())
    prof.update(name="small", rows=8, cols=4, pitch_m=0.004, taxel_map="identity")
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(prof))
    box = ue.PadBox.from_sensor(load_sensor(str(path)))
    assert (box.size_x, box.size_y) == pytest.approx((0.016, 0.032))


def _sensor_yaml() -> Path:
    from importlib import resources

    return Path(str(resources.files("tactcal.profiles") / "sensors" / "myrmex16.yaml"))


def test_no_pad_means_a_bare_link() -> None:
    root = ET.fromstring(_wrap(ue.fragment(_frame()), "lwr_flange"))
    link = root.find("link[@name='tactile_tool']")
    assert link is not None and len(link) == 0


# --------------------------------------------------------------------------- names and errors


@pytest.mark.parametrize("child", ['x"/><link name="evil', "tool\n", "9tool", "a b", "", "a-b"])
def test_bad_child_names_are_refused(child) -> None:
    with pytest.raises(InputError, match="not a valid link name"):
        ue.fragment(_frame(), child=child)


def test_bad_parent_name_in_code_is_refused() -> None:
    tf = ToolFrame(T=np.eye(4), parent_frame='f"><x')
    for fn in (ue.fragment, ue.xacro_macro, ue.ros2_static_tf_command):
        with pytest.raises(InputError, match="not a valid link name"):
            fn(tf)


def test_child_renames_link_and_joint() -> None:
    result = ue.export(_frame(), "fragment", child="myrmex_pad")
    root = ET.fromstring(_wrap(result.text, "lwr_flange"))
    assert root.find("joint").get("name") == "lwr_flange_to_myrmex_pad"
    assert root.find("joint/child").get("link") == "myrmex_pad"


def test_xacro_keyword_macro_is_refused() -> None:
    with pytest.raises(InputError, match="xacro keyword"):
        ue.xacro_macro(_frame(), macro="include")


def test_two_tools_as_xacro_define_two_macros(tmp_path, monkeypatch) -> None:
    """Two calibrations exported without --child: both macros exist side by side (with one
    shared name the second definition would silently replace the first)."""
    xacro = pytest.importorskip("xacro")
    a, b = _frame(), _frame(rpy=(0.3, 0.1, -0.2), t=(0.0, 0.03, 0.07))
    na, nb = ue.default_macro_name(a, "tactile_tool"), ue.default_macro_name(b, "tactile_tool")
    assert na != nb and na == ue.default_macro_name(_frame(), "tactile_tool")
    (tmp_path / "b.urdf.xacro").write_text(ue.xacro_macro(b, pad=_pad()))
    top = _xacro_top(tmp_path, ue.xacro_macro(a, pad=_pad()), LWR.urdf_path(),
                     '  <xacro:include filename="b.urdf.xacro"/>\n'
                     f'  <xacro:{na} parent="lwr_flange" prefix="a_"/>\n'
                     f'  <xacro:{nb} parent="lwr_flange" prefix="b_"/>\n')
    monkeypatch.chdir(tmp_path)
    urdf = xacro.process_file(top.name).toxml()
    for tf, link in ((a, "a_tactile_tool"), (b, "b_tactile_tool")):
        T, _ = _pin_T(urdf, "lwr_flange", link)
        assert np.max(np.abs(T - tf.T)) < TOL


def test_cli_parent_and_macro(tool_yaml, monkeypatch, capsys) -> None:
    code, out, _ = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), "--parent", "tool0")
    assert code == 0
    T, _ = _pin_T(_wrap(out, "tool0"), "tool0", "tactile_tool")
    assert np.max(np.abs(T - load(tool_yaml).T)) < TOL
    code, out, _ = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), "--xacro",
                        "--macro", "left_pad")
    assert code == 0 and '<xacro:macro name="left_pad"' in out
    code, _, err = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), "--macro", "x")
    assert code == 2 and "--macro only applies with --xacro" in err
    code, _, err = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), "--parent", "a b")
    assert code == 2 and "not a valid link name" in err


def test_merge_refuses_a_missing_parent_link() -> None:
    with pytest.raises(InputError, match="no link 'panda_link8'"):
        ue.merge(_frame(parent="panda_link8"), LWR.urdf_path())


def test_merge_refuses_a_used_child_name(tmp_path) -> None:
    once = tmp_path / "once.urdf"
    once.write_text(ue.merge(_frame(), LWR.urdf_path()))
    with pytest.raises(InputError, match="'tactile_tool' is used already"):
        ue.merge(_frame(), once)
    with pytest.raises(InputError, match="'lwr_link_7' is used already"):
        ue.merge(_frame(), LWR.urdf_path(), child="lwr_link_7")


@pytest.mark.parametrize("content,message", [
    (None, "no such file"),
    ("<robot name='a'><link name='lwr_flange'>", "not well-formed XML"),
    ("<sdf><link name='lwr_flange'/></sdf>", "not <robot>"),
    ("<robot name='a' xmlns:xacro='http://www.ros.org/wiki/xacro'><link name='lwr_flange'/>"
     "<xacro:property name='p' value='1'/></robot>", "expand it first"),
])
def test_merge_refuses_bad_arm_files(tmp_path, content, message) -> None:
    path = tmp_path / "arm.urdf"
    if content is not None:
        path.write_text(content)
    with pytest.raises(InputError, match=message) as ei:
        ue.merge(_frame(), path)
    assert "\n" not in str(ei.value)


def test_check_catches_a_wrong_transform() -> None:
    tf = _frame()
    text = _wrap(ue.fragment(tf), "lwr_flange")
    x = repr(float(tf.translation[0]))
    wrong = text.replace(f'xyz="{x} ', f'xyz="{float(x) + 1e-8!r} ')
    assert wrong != text
    assert ue.check(text, tf, "tactile_tool") < TOL
    with pytest.raises(ue.URDFCheckError, match="difference"):
        ue.check(wrong, tf, "tactile_tool")


def test_ros2_command_carries_the_exact_numbers() -> None:
    tf = _frame(t=(0.1 + 0.2, -1e-5, 2.0 / 3.0))
    args = shlex.split(ue.ros2_static_tf_command(tf, child="pad"))
    assert args[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    opts = dict(zip(args[4::2], args[5::2], strict=True))
    assert [float(opts[k]) for k in ("--x", "--y", "--z")] == list(tf.translation)
    assert [float(opts[k]) for k in ("--qx", "--qy", "--qz", "--qw")] == list(tf.quaternion_xyzw)
    assert (opts["--frame-id"], opts["--child-frame-id"]) == ("lwr_flange", "pad")
    with pytest.raises(InputError, match="does not match"):
        ue.ros2_static_tf_command(tf, quaternion_xyzw=[0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- the command


@pytest.fixture
def tool_yaml(tmp_path) -> Path:
    path = tmp_path / "tool.yaml"
    _frame().save(path)
    return path


def test_cli_prints_the_fragment_to_stdout(tool_yaml, monkeypatch, capsys) -> None:
    code, out, err = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml))
    assert code == 0 and err == ""
    tf = load(tool_yaml)
    assert out == ue.fragment(tf, pad=_pad())
    T, _ = _pin_T(_wrap(out, "lwr_flange"), "lwr_flange", "tactile_tool")
    assert np.max(np.abs(T - tf.T)) < TOL


def test_cli_writes_merged_and_refuses_overwrite(tool_yaml, tmp_path, monkeypatch,
                                                 capsys) -> None:
    out_file = tmp_path / "arm.urdf"
    args = ["export-urdf", str(tool_yaml), "--robot-urdf", str(LWR.urdf_path()), "--no-pad",
            "-o", str(out_file)]
    code, out, err = _cli(monkeypatch, capsys, *args)
    assert code == 0 and out == "" and "wrote" in err and "checked" in err
    T, _ = _pin_T(out_file.read_text(), "lwr_flange", "tactile_tool")
    assert np.max(np.abs(T - load(tool_yaml).T)) < TOL
    first = out_file.read_bytes()
    code, out, err = _cli(monkeypatch, capsys, *args[:-2], "--child", "pad2", "-o", str(out_file))
    assert code == 2 and "--force" in err and out_file.read_bytes() == first
    code, out, err = _cli(monkeypatch, capsys, *args[:-2], "--child", "pad2", "-o",
                          str(out_file), "--force")
    assert code == 0 and b"pad2" in out_file.read_bytes()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_cli_xacro_and_ros2(tool_yaml, monkeypatch, capsys) -> None:
    code, out, _ = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), "--xacro")
    assert code == 0 and out == ue.xacro_macro(load(tool_yaml), pad=_pad())
    code, out, _ = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), "--ros2-static-tf")
    assert code == 0
    # the YAML's own numbers, digit for digit (what the docs' PyYAML one-liner prints too)
    d = yaml.safe_load(tool_yaml.read_text())
    opts = dict(zip(out.split()[4::2], out.split()[5::2], strict=True))
    assert [opts[k] for k in ("--x", "--y", "--z")] == [repr(v) for v in d["translation_m"]]
    assert [opts[k] for k in ("--qx", "--qy", "--qz", "--qw")] == [
        repr(v) for v in d["quaternion_xyzw"]]
    assert opts["--frame-id"] == d["parent_frame"]
    assert opts["--child-frame-id"] == d["child_frame"]


@pytest.mark.parametrize("extra,message", [
    (["--xacro", "--ros2-static-tf"], "at most one"),
    (["--child", "a<b"], "not a valid link name"),
    (["--robot-urdf", "/nonexistent/arm.urdf"], "no such file"),
    (["--sensor-profile", "nosuchsensor"], "not built in"),
    (["--pad-thickness-mm", "0"], "pad-thickness-mm"),
])
def test_cli_bad_options_exit_2(tool_yaml, tmp_path, monkeypatch, capsys, extra,
                                message) -> None:
    out_file = tmp_path / "out.urdf"
    code, out, err = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), *extra,
                          "-o", str(out_file))
    assert code == 2 and out == "" and message in err and "Traceback" not in err
    assert not out_file.exists()


def test_cli_failed_check_writes_nothing(tool_yaml, tmp_path, monkeypatch, capsys) -> None:
    real = ue.fragment

    def off_by_a_micron(frame, child=None, pad=None):
        moved = ToolFrame(T=frame.T.copy(), parent_frame=frame.parent_frame)
        moved.T[0, 3] += 1e-6
        return real(moved, child, pad)

    monkeypatch.setattr(ue, "fragment", off_by_a_micron)
    out_file = tmp_path / "out.urdf"
    code, out, err = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), "-o", str(out_file))
    assert code == 1 and "nothing was written" in err and "Traceback" not in err
    assert not out_file.exists() and out == ""


def test_cli_dash_output_is_stdout(tool_yaml, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tool_yaml.parent)
    code, out, _ = _cli(monkeypatch, capsys, "export-urdf", str(tool_yaml), "-o", "-")
    assert code == 0 and not (tool_yaml.parent / "-").exists()
    T, _ = _pin_T(_wrap(out, "lwr_flange"), "lwr_flange", "tactile_tool")
    assert np.max(np.abs(T - load(tool_yaml).T)) < TOL
