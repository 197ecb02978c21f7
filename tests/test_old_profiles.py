"""Profiles and URLs of the shapes tactcal wrote before the device families owned their settings
still load, or are refused in one line that names the new place (and the named place is right).

tests/data/old_profiles/ holds the built-in profiles as they shipped: the robot profile with the
FRI keys flat (``fri_cycle_s``, ...), then with the ``fri:`` section in the core's schema; the
sensor profile with the AGNI module's wire keys flat (``address_layout``, then ``board``).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from tactcal.devices import DeviceContext
from tactcal.profile import ProfileError, load_robot, load_sensor
from tactcal.registry import family_of, open_sensor, schemes

ROOT = Path(__file__).parents[1]
OLD = Path(__file__).parent / "data" / "old_profiles"
MOVED = re.compile(r": (\w+): moved: it is now ([\w.]+)")


def _copy(name: str, tmp_path: Path) -> Path:
    """The old file beside the built-in URDF it names (a user's copy keeps its own beside it)."""
    text = (OLD / name).read_text().replace(
        "urdf: lwr4plus.urdf", f"urdf: {ROOT / 'profiles' / 'robots' / 'lwr4plus.urdf'}")
    path = tmp_path / name
    path.write_text(text)
    return path


def _get(data: dict, dotted: str):
    for part in dotted.split("."):
        data = data[part]
    return data


def _follow_the_messages(path: Path, load) -> tuple[object, dict[str, str]]:
    """Load ``path``; while it is refused with "KEY: moved: it is now NEW", move KEY there as
    the message says and load again. (the profile, {old key: new place})."""
    moves: dict[str, str] = {}
    for _ in range(30):
        try:
            return load(str(path)), moves
        except ProfileError as exc:
            message = str(exc)
            assert "\n" not in message
            hit = MOVED.search(message)
            assert hit, message  # refused for another reason than a key that moved
            old, new = hit.groups()
            assert old not in moves, message
            moves[old] = new
            data = yaml.safe_load(path.read_text())
            value = data.pop(old)
            node = data
            *parents, leaf = new.split(".")
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
            path.write_text(yaml.safe_dump(data))
    raise AssertionError(f"{path}: still refused after {len(moves)} moves")


def test_the_robot_profile_with_the_cores_fri_section_loads_as_it_was(tmp_path):
    old = yaml.safe_load((OLD / "lwr4plus-fri-section.yaml").read_text())
    rp = load_robot(str(_copy("lwr4plus-fri-section.yaml", tmp_path)))
    # the section is the FRI family's now; its keys and values are the ones the core held
    assert {k: getattr(rp.fri, k) for k in old["fri"]} == old["fri"]
    assert rp.cycle_s == old["cycle_s"] and list(rp.home_q) == old["home_q"]


def test_the_robot_profile_with_flat_fri_keys_is_refused_with_each_new_place(tmp_path):
    old = yaml.safe_load((OLD / "lwr4plus-flat.yaml").read_text())
    flat = {k for k in old if k.startswith("fri_") or k.startswith("t1_") or k == "guiding_max_lag_rad"}
    assert len(flat) == 10
    rp, moves = _follow_the_messages(_copy("lwr4plus-flat.yaml", tmp_path), load_robot)
    assert set(moves) == flat  # every flat key named, none else
    assert moves["fri_cycle_s"] == "cycle_s"  # the cycle is every robot's, not FRI's
    assert all(moves[k].startswith("fri.") for k in flat - {"fri_cycle_s"})
    for key, new in moves.items():
        obj = rp
        for part in new.split("."):
            obj = getattr(obj, part)
        assert obj == old[key], key


def test_the_first_refusal_names_the_section_and_its_family(tmp_path):
    with pytest.raises(ProfileError, match=r"fri_cycle_s: moved: it is now cycle_s \(\+9 more\)"):
        load_robot(str(_copy("lwr4plus-flat.yaml", tmp_path)))
    data = yaml.safe_load((OLD / "lwr4plus-fri-section.yaml").read_text())
    data["urdf"] = str(ROOT / "profiles" / "robots" / "lwr4plus.urdf")
    data["fri_damping"] = data["fri"].pop("damping")
    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ProfileError, match=r"fri_damping: moved: it is now fri\.damping \(in the "
                                           r"fri: section of the fri device family, docs/fri\.md\)"):
        load_robot(str(path))


@pytest.mark.parametrize("name, keys", [
    ("myrmex16-flat.yaml", {"address_layout"}),
    ("myrmex16-flat-board.yaml", {"address_layout", "board"}),
])
def test_the_sensor_profile_with_flat_wire_keys_is_refused_with_each_new_place(tmp_path, name,
                                                                             keys):
    old = yaml.safe_load((OLD / name).read_text())
    sp, moves = _follow_the_messages(_copy(name, tmp_path), load_sensor)
    assert moves == {k: f"agni.{k}" for k in keys}
    assert {k: getattr(sp.agni, k) for k in keys} == {k: old[k] for k in keys}
    # the pad's physics stayed where they were
    assert sp.newton_per_unit == old["newton_per_unit"] and sp.reading == old["reading"]
    for key, new in moves.items():
        assert (OLD / name).read_text().count(f"\n{key}:") == 1
        assert _get(yaml.safe_load((tmp_path / name).read_text()), new) == old[key]


def test_a_serial_url_opens_the_agni_driver_as_agni_does():
    ctx = DeviceContext(sensor_profile=load_sensor("myrmex16"))
    assert "serial" in schemes("sensor") and "agni" in schemes("sensor")
    assert family_of("sensor", "serial:///dev/ttyACM0").name == "agni"
    old = open_sensor("serial://loop://?timeout_s=0.02&tick_s=0.001", ctx)
    new = open_sensor("agni://loop://?timeout_s=0.02&tick_s=0.001", ctx)
    assert type(old) is type(new)
    assert old.describe() == new.describe()
    assert old.tick_s == new.tick_s == 0.001


def test_doctor_opens_a_serial_url_as_an_agni_one():
    from typer.testing import CliRunner

    from tactcal.cli import _register, app

    _register()
    said = []
    for scheme in ("serial", "agni"):
        res = CliRunner().invoke(app, ["doctor", "--sensor",
                                       f"{scheme}:///dev/does-not-exist-tactcal", "--json"])
        assert res.exit_code == 1 and "Traceback" not in res.output
        assert "cannot open the port" in res.output  # the AGNI driver's own words
        said.append(res.output.replace(scheme + "://", "URL://"))
    assert said[0] == said[1]


def test_a_recording_made_before_the_fri_section_keeps_its_cycle():
    from types import SimpleNamespace

    from tactcal.drivers.replay import _cycle_s

    ctx = DeviceContext(load_robot("lwr4plus"), load_sensor("myrmex16"))
    for robot, cycle in (({"fri_cycle_s": 0.01}, 0.01), ({"cycle_s": 0.002}, 0.002),
                         ({}, ctx.robot_profile.cycle_s)):
        session = SimpleNamespace(metadata={"robot": robot}, n_ticks=0, duration_s=0.0)
        assert _cycle_s(session, ctx) == cycle, robot
