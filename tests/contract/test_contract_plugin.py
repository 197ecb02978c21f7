"""A device family from outside the tree (thirdparty/tactcal_looparm), installed through the
entry point group tactcal.families with no edit of tactcal: its scheme opens, its profile
section is validated with the profile (a typo refused, an older key named in its new place),
doctor adds its checks, and its driver passes the robot contract (rigs.thirdparty_robot)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tactcal.profile import ProfileError, load_profile, load_robot
from tactcal.registry import families, family, schemes

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE / "thirdparty"))
from install import build_wheel, install  # noqa: E402

sys.path.pop(0)


@pytest.fixture
def looparm(tmp_path):
    uninstall = install(tmp_path / "site")
    yield
    uninstall()


def test_the_core_names_no_third_party_family():
    core = Path(__file__).parents[2] / "tactcal"
    assert not [p for p in core.rglob("*.py") if "looparm" in p.read_text()]


def test_an_installed_family_brings_its_scheme_and_section(looparm):
    assert family("looparm").robot_schemes == {"looparm": "tactcal_looparm.driver:robot_from_url"}
    assert "looparm" in schemes("robot")
    rp = load_robot("lwr4plus")
    assert rp.looparm.lag_cycles == 2.0  # the section's defaults where a profile sets none
    rp = load_profile("robot", "lwr4plus", {"looparm": {"lag_cycles": 4}})
    assert rp.looparm.lag_cycles == 4.0


def test_a_typo_in_an_installed_familys_section_is_refused(looparm):
    with pytest.raises(ProfileError, match=r"looparm\.lag_cycle: not a known key"):
        load_profile("robot", "lwr4plus", {"looparm": {"lag_cycle": 4}})
    with pytest.raises(ProfileError, match=r"looparm\.lag_cycles: 500 is out of range "
                                           r"\(allowed: 0 <= value <= 50\)"):
        load_profile("robot", "lwr4plus", {"looparm": {"lag_cycles": 500}})
    with pytest.raises(ProfileError, match=r"looparm_lag_cycles: moved: it is now "
                                           r"looparm\.lag_cycles \(in the looparm: section"):
        load_profile("robot", "lwr4plus", {"looparm_lag_cycles": 4})


def test_doctor_opens_it_and_adds_its_checks(looparm, tmp_path):
    from tactcal.cli import _register, app

    _register()
    from importlib import resources

    builtin = resources.files("tactcal.profiles").joinpath("robots")
    profile = tmp_path / "slow.yaml"
    profile.write_text(builtin.joinpath("lwr4plus.yaml").read_text().replace(
        "urdf: lwr4plus.urdf", f"urdf: {builtin.joinpath('lwr4plus.urdf')}")
        + "\nlooparm:\n  lag_cycles: 20\n")
    res = CliRunner().invoke(app, ["doctor", "--robot", "looparm://", "--duration", "0.2",
                                   "--robot-profile", str(profile), "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    robot = report["robot"]
    assert robot["healthy"] and robot["link"] == 1.0 and robot["stats"]["cycles"] > 0
    assert any("lag 20 cycles" in w for w in robot["warnings"]), robot


def test_pip_installs_it_and_the_command_line_opens_it_through_its_entry_point(tmp_path):
    import subprocess

    wheel = build_wheel(tmp_path)
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                        "--no-index", "--target", str(site), str(wheel)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    entry = (site / "tactcal_looparm-1.0.dist-info" / "entry_points.txt").read_text()
    assert "[tactcal.families]" in entry
    doctor = [sys.executable, "-c", "from tactcal.cli import main; main()", "doctor",
              "--robot", "looparm://", "--duration", "0.2", "--json"]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # the tests' own copy is not on the path: only what pip installed is
    r = subprocess.run(doctor, capture_output=True, text=True, timeout=120, cwd=tmp_path,
                       env={**env, "PYTHONPATH": str(site)})
    assert r.returncode == 0, r.stderr
    robot = json.loads(r.stdout)["robot"]
    assert robot["healthy"] and robot["url"] == "looparm://" and robot["stats"]["cycles"] > 0
    r = subprocess.run(doctor, capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env)
    assert r.returncode == 2 and "'looparm://' is unknown" in r.stderr
    assert "Traceback" not in r.stderr


def test_without_the_entry_point_the_family_is_gone():
    assert "looparm" not in [f.name for f in families()]
    with pytest.raises(ProfileError, match="looparm: not a known key"):
        load_profile("robot", "lwr4plus", {"looparm": {"lag_cycles": 4}})

