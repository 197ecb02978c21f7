"""The KRC tool line (the FRI family's export-urdf --for krc-tool:N): TOOL_DATA[N] in KUKA's
X, Y, Z, A, B, C.

The convention, from public code that writes frames for KUKA controllers: RoboDK's API
(RoboDK/RoboDK-API, Matlab/Pose_2_KUKA.m, "the same one used by KUKA KRC controllers") takes
B = atan2(-r31, sqrt(r11^2 + r21^2)), A = atan2(r21, r11), C = atan2(r32, r33) of the 4 x 4
pose, X, Y, Z in mm and the angles in degrees: the Z-Y'-X'' angles of R = Rz(A) Ry(B) Rx(C),
which is also how COMPAS's example names KUKA's (euler_angles(static=False, axes='zyx')). The
line's syntax is the controller's own $config.dat, e.g. public KRC 2 backups:
``TOOL_DATA[1]={X 0.0,Y 0.0,Z 380.790,A -90.0000,B -90.0000,C -90.0000}``. An independent
implementation of the same convention (SciPy's intrinsic "ZYX") is the check here.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tactcal.drivers.fri import krc_tool
from tactcal.frames import make_T
from tactcal.result.toolframe import ToolFrame

LINE = re.compile(r"TOOL_DATA\[(\d+)\]=\{X (\S+),Y (\S+),Z (\S+),A (\S+),B (\S+),C (\S+)\}")


def _parse(line: str) -> tuple[int, np.ndarray]:
    m = LINE.match(line)
    assert m, line
    return int(m[1]), np.array([float(v) for v in m.groups()[1:]])


def test_abc_are_intrinsic_z_y_x_angles() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        abc = [rng.uniform(-179, 179), rng.uniform(-89, 89), rng.uniform(-179, 179)]
        R = Rotation.from_euler("ZYX", abc, degrees=True).as_matrix()
        assert np.allclose(krc_tool.rotation_from_abc(*abc), R, atol=1e-12)
        assert np.allclose(krc_tool.abc_deg(R), abc, atol=1e-9)


def test_the_public_formulas_give_the_same_angles() -> None:
    """Pose_2_KUKA's three atan2 (1-based r_ij there) on a pose away from gimbal lock."""
    R = Rotation.from_euler("ZYX", [30.0, -20.0, 110.0], degrees=True).as_matrix()
    b = np.degrees(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))
    a = np.degrees(np.arctan2(R[1, 0], R[0, 0]))
    c = np.degrees(np.arctan2(R[2, 1], R[2, 2]))
    assert np.allclose(krc_tool.abc_deg(R), [a, b, c], atol=1e-12)
    assert np.allclose([a, b, c], [30.0, -20.0, 110.0])


@pytest.mark.parametrize("abc", [(-90.0, -90.0, -90.0), (40.0, 90.0, 10.0), (0.0, -90.0, 25.0)])
def test_gimbal_lock_keeps_the_rotation(abc) -> None:
    """At B = +-90 only A +- C is defined: A = 0 (as the public code), the same rotation."""
    R = krc_tool.rotation_from_abc(*abc)
    a, b, c = krc_tool.abc_deg(R)
    assert a == 0.0 and b == pytest.approx(abc[1])
    assert np.allclose(krc_tool.rotation_from_abc(a, b, c), R, atol=1e-9)


def test_the_line_round_trips_a_tool_frame() -> None:
    R = Rotation.from_euler("ZYX", [131.5, 10.5, 158.6], degrees=True).as_matrix()
    T = make_T(R, np.array([0.0685, 0.0281, -0.1021]))
    line = krc_tool.tool_data_line(T, 3, "tactile_tool in lwr_flange")
    n, v = _parse(line)
    assert n == 3 and line.endswith(" ; tactile_tool in lwr_flange")
    assert np.allclose(v[:3], [68.5, 28.1, -102.1])  # millimetres
    assert np.allclose(krc_tool.rotation_from_abc(*v[3:]), R, atol=1e-5)  # 4 decimals of deg
    assert "-0.0000" not in krc_tool.tool_data_line(make_T(np.eye(3), np.array([-1e-9, 0, 0])), 1)


def test_export_urdf_prints_the_line(monkeypatch, capsys, tmp_path) -> None:
    from conftest import run_cli

    R = Rotation.from_euler("ZYX", [-45.0, 5.0, 180.0], degrees=True).as_matrix()
    ToolFrame(T=make_T(R, np.array([0.01, -0.02, 0.05])), parent_frame="lwr_flange",
              covariance=np.diag([1e-8] * 3 + [1e-6] * 3)).save(tmp_path / "t.yaml")
    tool = str(tmp_path / "t.yaml")
    code, out, err = run_cli(monkeypatch, capsys, "export-urdf", tool, "--for", "krc-tool:2")
    assert code == 0, err
    n, v = _parse(out)
    assert n == 2 and np.allclose(v, [10.0, -20.0, 50.0, -45.0, 5.0, 180.0], atol=1e-4)
    for bad in ("krc-tool:0", "krc-tool:17", "krc-tool"):
        code, out, err = run_cli(monkeypatch, capsys, "export-urdf", tool, "--for", bad)
        assert code == 2 and f"--for {bad}" in err and "1 to 16" in err
    code, _, err = run_cli(monkeypatch, capsys, "export-urdf", tool, "--for", "krc-tool:1",
                           "--xacro")
    assert code == 2 and "at most one of" in err
    code, out, _ = run_cli(monkeypatch, capsys, "export-urdf", tool, "--for", "help")
    assert code == 0 and "\nkrc-tool: TOOL_DATA[N]" in "\n" + out and "franka-desk: " in out
    code, _, err = run_cli(monkeypatch, capsys, "export-urdf", tool, "--for", "abb-tool:1")
    assert code == 2 and "no such export; the installed ones: franka-desk, krc-tool" in err
