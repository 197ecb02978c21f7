"""tactcal verify: a calibrated frame passes, frames 2 mm or 1 deg off fail, bad input is one line.

Each simulated calibration takes a while, so one is made per seed per session
(tests/_verify_helpers.py) and every test here reuses it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from _verify_helpers import calibrated, run_cli, verified, verified_calibrated
from session_util import tool_in_3d_view

from tactcal.frames import exp_so3
from tactcal.result.toolframe import ToolFrame

SEED_A, SEED_B = 3, 1
PHYSICAL = ("pivot drift", "tracking error", "chain error")


def _physical(result) -> dict[str, bool]:
    return {c.name: c.passed for c in result.checks if c.name in PHYSICAL}


def _save(frame: ToolFrame, path) -> str:
    frame.save(path, force=True)
    return str(path)


@pytest.fixture(scope="module")
def frame_a(tmp_path_factory) -> str:
    result, _ = calibrated(SEED_A)
    return _save(result.frame, tmp_path_factory.mktemp("frames") / "a.yaml")


def test_calibrated_frame_passes_in_process_on_a_second_seed() -> None:
    v = verified_calibrated(SEED_B)
    assert v.passed, [c.to_dict() for c in v.checks]
    assert set(_physical(v)) == set(PHYSICAL)
    assert v.truth["translation_mm"] < 1.0
    # each side of the square and each pivot axis was measured
    assert len(v.tracking["sides"]) == 6
    assert set(v.pivot["drift_mm"]) == {"x", "y", "z"}


def test_cli_passes_the_calibrated_frame_with_json_and_replays(frame_a, tmp_path, capsys) -> None:
    rec = str(tmp_path / "v.mcap")
    code, out, err = run_cli(["verify", frame_a, "--sim", "--seed", str(SEED_A), "--json",
                              "--record", rec], capsys)
    assert code == 0, err
    data = json.loads(out)  # one object, nothing else on stdout
    assert data["passed"] is True
    for key in ("pivot_drift_mm", "tracking_error_mm", "chain_error_mm"):
        assert isinstance(data[key], float) and 0.0 <= data[key]
    limits = {c["name"]: c for c in data["checks"]}
    assert data["pivot_drift_mm"] <= limits["pivot drift"]["limit"]
    assert data["tracking_error_mm"] <= limits["tracking error"]["limit"]
    assert data["truth_error"]["translation_mm"] < 1.0
    assert "PASS" in err
    tool_in_3d_view(rec, calibrated(SEED_A)[0].frame.T)  # as calibrate's recording shows it
    # the recording gives the same verdict and numbers offline, the truth from its own channel
    code, out, err = run_cli(["verify", frame_a, "--replay", rec, "--json"], capsys)
    assert code == 0, err
    again = json.loads(out)
    for key in ("passed", "pivot_drift_mm", "tracking_error_mm", "chain_error_mm", "truth_error",
                "ticks"):
        assert again[key] == data[key], key
    # a recording replays only with the frame that steered it
    other = ToolFrame(T=_perturbed(calibrated(SEED_A)[0].frame.T, "2mm"), parent_frame="lwr_flange")
    msg = _one_line_error(*run_cli(["verify", _save(other, tmp_path / "o.yaml"), "--replay", rec],
                                   capsys))
    assert "another tool frame" in msg


def _perturbed(T: np.ndarray, kind: str) -> np.ndarray:
    T = T.copy()
    R = T[:3, :3]
    if kind == "2mm":  # along the tool's x+y, the direction only the rotation about z sees
        T[:3, 3] += R @ (np.array([1.0, 1.0, 0.0]) / np.sqrt(2) * 0.002)
    elif kind == "2mm-normal":
        T[:3, 3] += R @ np.array([0.0, 0.0, 0.002])
    elif kind == "1deg-tilt":  # the normal tilted: neither the pivot nor the square sees it
        T[:3, :3] = R @ exp_so3(np.radians(1.0) * np.array([1.0, 0.0, 0.0]))
    elif kind == "1deg-normal":  # about the normal: EST1's angle
        T[:3, :3] = R @ exp_so3(np.radians(1.0) * np.array([0.0, 0.0, 1.0]))
    return T


@pytest.mark.parametrize("kind, caught_by", [
    ("2mm", {"pivot drift", "chain error"}),
    ("1deg-tilt", {"chain error"}),
    ("1deg-normal", {"tracking error", "chain error"}),
])
def test_perturbed_frames_fail_on_the_arm_not_only_against_the_truth(kind, caught_by) -> None:
    result, _ = calibrated(SEED_A)
    v = verified(SEED_A, _perturbed(result.frame.T, kind))
    assert not v.passed
    physical = _physical(v)
    failed = {name for name, ok in physical.items() if not ok}
    assert caught_by <= failed, {c.name: round(c.value, 3) for c in v.checks}


def test_cli_exit_code_1_on_a_perturbed_frame(tmp_path, capsys) -> None:
    result, _ = calibrated(SEED_A)
    frame = ToolFrame(T=_perturbed(result.frame.T, "2mm-normal"), parent_frame="lwr_flange")
    path = _save(frame, tmp_path / "off.yaml")
    code, out, err = run_cli(["verify", path, "--sim", "--seed", str(SEED_A), "--json",
                              "--record", str(tmp_path / "off.mcap"),
                              "--set", "verify.max_truth_translation_mm=100"], capsys)
    assert code == 1
    data = json.loads(out)
    assert data["passed"] is False
    failed = {c["name"] for c in data["checks"] if not c["passed"]}
    assert "pivot drift" in failed and "truth translation" not in failed
    assert "FAIL" in err


# --------------------------------------------------------------------------- bad input (no motion)


def _one_line_error(code: int, out: str, err: str) -> str:
    assert code == 2
    assert out == ""
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and lines[0].startswith("tactcal: error:")
    return " ".join(" ".join(lines).split())  # Rich may wrap a long line at the console width


def test_parent_frame_mismatch(tmp_path, capsys) -> None:
    path = _save(ToolFrame(T=np.eye(4), parent_frame="panda_link8"), tmp_path / "f.yaml")
    msg = _one_line_error(*run_cli(["verify", path, "--sim"], capsys))
    assert "parent_frame" in msg and "lwr_flange" in msg


@pytest.mark.parametrize("text, words", [
    ("translation_m: [0, 0\n  - : ]]", "not valid YAML"),
    ("- just\n- a list\n", "not a tool-frame file"),
    ("format: tactcal/tool_frame\nversion: 1\nparent_frame: lwr_flange\nchild_frame: t\n"
     "translation_m: [0, 0]\nquaternion_xyzw: [0, 0, 0, 1]\n", "translation_m"),
    ("format: tactcal/tool_frame\nversion: 1\nparent_frame: lwr_flange\nchild_frame: t\n"
     "translation_m: [0, 0, 0]\nquaternion_xyzw: [0, 0, 1, 1]\n", "unit quaternion"),
])
def test_bad_yaml(tmp_path, capsys, text, words) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    msg = _one_line_error(*run_cli(["verify", str(path), "--sim"], capsys))
    assert words in msg


def test_missing_file_and_option_conflicts(tmp_path, capsys) -> None:
    good = _save(ToolFrame(T=np.eye(4), parent_frame="lwr_flange"), tmp_path / "f.yaml")
    assert "no such file" in _one_line_error(*run_cli(["verify", str(tmp_path / "nope.yaml"),
                                                       "--sim"], capsys))
    assert "one of" in _one_line_error(*run_cli(["verify", good], capsys))
    assert "one of" in _one_line_error(*run_cli(["verify", good, "--sim", "--robot", "sim://",
                                                 "--sensor", "sim://"], capsys))
    assert "both" in _one_line_error(*run_cli(["verify", good, "--robot", "sim://"], capsys))
    msg = _one_line_error(*run_cli(["verify", good, "--sim", "--set", "verify.pivot_axes=[w]"],
                                   capsys))
    assert "pivot_axes" in msg


def test_replay_of_a_missing_or_foreign_file(tmp_path, capsys) -> None:
    import importlib.util

    good = _save(ToolFrame(T=np.eye(4), parent_frame="lwr_flange"), tmp_path / "f.yaml")
    msg = _one_line_error(*run_cli(["verify", good, "--replay", str(tmp_path / "s.mcap")], capsys))
    if importlib.util.find_spec("tactcal.drivers.replay") is None:
        assert "replay support is not installed" in msg
        return
    assert "no such file" in msg
    (tmp_path / "x.mcap").write_text("not a recording")
    assert "not an MCAP file" in _one_line_error(*run_cli(["verify", good, "--replay",
                                                           str(tmp_path / "x.mcap")], capsys))


def test_report_dir_refused_before_any_motion(tmp_path, capsys) -> None:
    good = _save(ToolFrame(T=np.eye(4), parent_frame="lwr_flange"), tmp_path / "f.yaml")
    rep = tmp_path / "rep"
    rep.mkdir()
    (rep / "old.txt").write_text("x")
    msg = _one_line_error(*run_cli(["verify", good, "--sim", "--report", str(rep)], capsys))
    assert "not empty" in msg and "--force" in msg
    # calibrate's --report is checked before its motion too
    msg = _one_line_error(*run_cli(["calibrate", "--sim", "-o", str(tmp_path / "o.yaml"),
                                    "--report", str(rep)], capsys))
    assert "not empty" in msg
    assert not (tmp_path / "o.yaml").exists()
