"""Tool-frame YAML: round trip, exact rpy, and a one-line refusal for every kind of bad file."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import run_cli as _cli
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from tactcal.errors import InputError
from tactcal.frames import R_from_rpy, make_T
from tactcal.result.toolframe import ToolFrame, ToolFrameError, from_dict, load, rpy_exact

finite = st.floats(-1.0, 1.0, allow_nan=False)
short = st.floats(-0.8, 0.8, allow_nan=False)  # a tool is at most 1.5 m long
angles = st.floats(-np.pi, np.pi, allow_nan=False)
# pitch near +-90 deg, where Euler angles are worst conditioned
near_lock = st.tuples(st.sampled_from([-1.0, 1.0]), st.floats(-12, -1)).map(
    lambda s: s[0] * (np.pi / 2 - 10 ** s[1]))


def _frame(rpy=(0.1, -0.2, 0.3), t=(0.01, -0.02, 0.05), **kw) -> ToolFrame:
    return ToolFrame(T=make_T(R_from_rpy(np.array(rpy)), np.array(t)),
                     parent_frame="lwr_flange", **kw)


def _good() -> dict:
    cov = np.diag([1e-8, 2e-8, 3e-8, 1e-6, 2e-6, 3e-6])
    return _frame(covariance=cov, quality={"rms_mm": 0.3}, provenance={"seed": 1}).to_dict()


# --------------------------------------------------------------------------- round trip


@settings(max_examples=60, deadline=None)
@given(q=st.tuples(finite, finite, finite, finite).filter(lambda v: np.linalg.norm(v) > 0.1),
       t=st.tuples(short, short, short))
def test_save_load_round_trip(tmp_path_factory, q, t) -> None:
    R = Rotation.from_quat(np.array(q) / np.linalg.norm(q)).as_matrix()
    cov = np.diag([1e-8, 2e-8, 3e-8, 1e-6, 2e-6, 3e-6])
    tf = ToolFrame(T=make_T(R, np.array(t)), parent_frame="panda_link8", covariance=cov,
                   quality={"online": True, "residual": np.float64(0.5)},
                   provenance={"q": np.arange(3)})
    path = tmp_path_factory.mktemp("tf") / "tool.yaml"
    tf.save(path)
    back = load(path)
    assert np.max(np.abs(back.T - tf.T)) < 1e-14
    assert np.array_equal(back.translation, tf.translation)  # translation is bit exact
    assert np.array_equal(back.covariance, cov)
    assert (back.parent_frame, back.child_frame) == ("panda_link8", "tactile_tool")
    assert back.quality == {"online": True, "residual": 0.5}
    assert back.provenance == {"q": [0, 1, 2]}


def test_yaml_floats_are_repr_exact() -> None:
    tf = _frame(t=(0.1 + 0.2, 1e-17, -2.0 / 3.0))
    d = yaml.safe_load(tf.to_yaml())
    assert d["translation_m"] == [float(v) for v in tf.translation]
    assert d["quaternion_xyzw"] == [float(v) for v in tf.quaternion_xyzw]


def test_save_refuses_overwrite_without_force(tmp_path) -> None:
    path = tmp_path / "tool.yaml"
    _frame().save(path)
    before = path.read_bytes()
    with pytest.raises(InputError, match="--force"):
        _frame(t=(0, 0, 0)).save(path)
    assert path.read_bytes() == before
    _frame(t=(0, 0, 0)).save(path, force=True)
    assert load(path).translation.tolist() == [0.0, 0.0, 0.0]


def test_save_refuses_a_frame_load_would_refuse(tmp_path) -> None:
    bad = ToolFrame(T=np.eye(4), parent_frame="lwr flange")
    with pytest.raises(ToolFrameError, match="parent_frame"):
        bad.save(tmp_path / "tool.yaml")
    assert not (tmp_path / "tool.yaml").exists()


@settings(max_examples=300, deadline=None)
@given(roll=angles, pitch=st.one_of(angles.map(lambda a: a / 2), near_lock), yaw=angles)
def test_rpy_exact_rebuilds_the_matrix(roll, pitch, yaw) -> None:
    R = R_from_rpy(np.array([roll, pitch, yaw]))
    r = rpy_exact(R)
    assert np.max(np.abs(R_from_rpy(r) - R)) < 5e-15
    assert -np.pi / 2 <= r[1] <= np.pi / 2


def test_rpy_exact_at_exact_gimbal_lock() -> None:
    for pitch in (np.pi / 2, -np.pi / 2):
        R = R_from_rpy(np.array([0.7, pitch, -0.4]))
        assert np.max(np.abs(R_from_rpy(rpy_exact(R)) - R)) < 5e-15


# --------------------------------------------------------------------------- refusals


def _set(key, value):
    def f(d):
        d[key] = value
    return f


def _drop(key):
    def f(d):
        del d[key]
    return f


def _cov(fn):
    def f(d):
        c = np.array(d["covariance"])
        d["covariance"] = fn(c).tolist()
    return f


def _matrix(fn):
    def f(d):
        m = np.array(d["matrix"])
        d["matrix"] = fn(m).tolist()
    return f


def _add(m, i, j, v):
    m = m.copy()
    m[i, j] += v
    return m


BAD_DICTS = [
    ("wrong format", _set("format", "tactcal/other"), "format: expected"),
    ("no format", _drop("format"), "format: expected"),
    ("version 2", _set("version", 2), "version: 2 is not supported"),
    ("version true", _set("version", True), "version: True"),
    ("version 1.0", _set("version", 1.0), "version: 1.0"),
    ("no version", _drop("version"), "version: None"),
    ("name with xml", _set("child_frame", 'tool"/><link name="x'), "child_frame"),
    ("name newline", _set("child_frame", "tool\n"), "child_frame"),
    ("name digit", _set("parent_frame", "8link"), "parent_frame"),
    ("name empty", _set("parent_frame", ""), "parent_frame"),
    ("name not str", _set("parent_frame", 7), "parent_frame"),
    ("same names", _set("child_frame", "lwr_flange"), "must differ"),
    ("no translation", _drop("translation_m"), "translation_m: missing"),
    ("short translation", _set("translation_m", [0.0, 1.0]), "translation_m: must be a list of 3"),
    ("nested translation", _set("translation_m", [[0.0], [1.0], [2.0]]), "translation_m"),
    ("text translation", _set("translation_m", ["a", 0.0, 0.0]), "'a' is not a number"),
    ("1e-5 translation", _set("translation_m", ["1e-5", 0.0, 0.0]), "YAML wants a dot"),
    ("bool translation", _set("translation_m", [True, 0.0, 0.0]), "translation_m"),
    ("nan translation", _set("translation_m", [float("nan"), 0.0, 0.0]), "finite"),
    ("translation scalar", _set("translation_m", 0.1), "translation_m: must be"),
    ("no quaternion", _drop("quaternion_xyzw"), "quaternion_xyzw: missing"),
    ("short quaternion", _set("quaternion_xyzw", [0.0, 0.0, 1.0]), "quaternion_xyzw"),
    ("non-unit quaternion", _set("quaternion_xyzw", [0.0, 0.0, 0.0, 1.1]), "not a unit"),
    ("zero quaternion", _set("quaternion_xyzw", [0.0, 0.0, 0.0, 0.0]), "not a unit"),
    ("rpy disagrees", _set("rpy_rad", [0.1, -0.2, 0.31]), "rpy_rad and quaternion_xyzw disagree"),
    ("rpy short", _set("rpy_rad", [0.1, -0.2]), "rpy_rad: must be"),
    ("matrix rotation off", _matrix(lambda m: _add(m, 0, 1, 1e-4)), "matrix disagrees"),
    ("matrix translation off", _matrix(lambda m: _add(m, 2, 3, 1e-6)), "matrix disagrees"),
    ("matrix last row", _matrix(lambda m: _add(m, 3, 0, 1.0)), "last row"),
    ("matrix 3x4", _matrix(lambda m: m[:3]), "matrix: must be 4 rows of 4"),
    ("matrix ragged", _set("matrix", [[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
     "matrix: must be 4 rows"),
    ("covariance 5x5", _cov(lambda c: c[:5, :5]), "covariance: must be 6 rows of 6"),
    ("covariance asymmetric", _cov(lambda c: _add(c, 0, 1, 1e-7)), "not symmetric"),
    ("covariance negative", _cov(lambda c: -c), "not positive semi-definite"),
    ("covariance inf", _cov(lambda c: _add(c, 0, 0, np.inf)), "finite"),
    ("quality list", _set("quality", [1, 2]), "quality: must be a mapping"),
    ("provenance text", _set("provenance", "x"), "provenance: must be a mapping"),
]


def test_the_good_dict_loads() -> None:
    tf = from_dict(_good(), "good")
    assert tf.child_frame == "tactile_tool"
    # optional keys may be absent: the quaternion and translation are the truth
    d = _good()
    for key in ("rpy_rad", "matrix", "covariance", "quality", "provenance"):
        del d[key]
    assert np.array_equal(from_dict(d).T, tf.T)


@pytest.mark.parametrize("name,mutate,message", BAD_DICTS, ids=[b[0] for b in BAD_DICTS])
def test_bad_values_are_refused_in_one_line(tmp_path, name, mutate, message) -> None:
    d = _good()
    mutate(d)
    path = tmp_path / "tool.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(ToolFrameError) as ei:
        load(path)
    text = str(ei.value)
    assert isinstance(ei.value, InputError) and ei.value.exit_code == 2
    assert message in text
    assert "\n" not in text and text.startswith(str(path))


BAD_FILES = [
    ("missing", None, "no such file"),
    ("directory", "DIR", "is a directory"),
    ("not yaml", "a: [1, 2\nb: :\n", "not valid YAML"),
    ("empty", "", "expected a YAML mapping"),
    ("a list", "- 1\n- 2\n", "expected a YAML mapping"),
    ("binary", b"\xff\xfe\x00garbage", "not UTF-8"),
]


def _write_bad(tmp_path: Path, content) -> Path:
    path = tmp_path / "tool.yaml"
    if content == "DIR":
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    return path


@pytest.mark.parametrize("name,content,message", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_files_are_refused_in_one_line(tmp_path, name, content, message) -> None:
    path = _write_bad(tmp_path, content)
    with pytest.raises(ToolFrameError) as ei:
        load(path)
    assert message in str(ei.value) and "\n" not in str(ei.value)


def test_not_yaml_names_the_line(tmp_path) -> None:
    path = tmp_path / "tool.yaml"
    path.write_text("format: tactcal/tool_frame\nversion: 1\nparent_frame: [a\n")
    with pytest.raises(ToolFrameError, match=r"line \d+: not valid YAML"):
        load(path)


# --------------------------------------------------------------------------- through the CLI


CLI_CASES = [(b[0], b[1], b[2]) for b in BAD_DICTS[::3]]


@pytest.mark.parametrize("name,mutate,message", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_tool_frame_exits_2_without_traceback(tmp_path, monkeypatch, capsys, name,
                                                      mutate, message) -> None:
    d = _good()
    mutate(d)
    path = tmp_path / "tool.yaml"
    path.write_text(yaml.safe_dump(d))
    out_file = tmp_path / "out.urdf"
    code, out, err = _cli(monkeypatch, capsys, "export-urdf", str(path), "-o", str(out_file))
    assert code == 2
    assert out == "" and "Traceback" not in err
    assert err.startswith("tactcal: error:") and message in err
    assert not out_file.exists()


@pytest.mark.parametrize("name,content,message", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_cli_bad_file_exits_2(tmp_path, monkeypatch, capsys, name, content, message) -> None:
    path = _write_bad(tmp_path, content)
    code, out, err = _cli(monkeypatch, capsys, "export-urdf", str(path))
    assert code == 2 and out == "" and message in err and "Traceback" not in err


def test_cli_real_process_bad_yaml(tmp_path) -> None:
    path = tmp_path / "tool.yaml"
    d = _good()
    d["quaternion_xyzw"] = [0.0, 0.0, 0.5, 0.5]
    path.write_text(yaml.safe_dump(d))
    proc = subprocess.run([sys.executable, "-c", "from tactcal.cli import main; main()",
                           "export-urdf", str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr and "not a unit quaternion" in proc.stderr
