"""Issue 12 item 1: every safety-relevant value has a physical bound, checked on load.

Profile files and ``--set`` alike: inf/nan nowhere, the force cap a figure a tactile pad can
take, the force set point below the cap with margin, speeds, stiffness and durations bounded;
the refusal names the key and the allowed range, before anything moves.
"""

from __future__ import annotations

import pytest
from conftest import run_cli
from pydantic import BaseModel

from tactcal.profile import (
    ProcedureProfile,
    ProfileError,
    load_procedure,
    load_robot,
    load_sensor,
    profile_model,
)


def _float_keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    """Every float field of a profile model, as dotted keys."""
    keys = []
    for name, info in model.model_fields.items():
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            keys += _float_keys(ann, f"{prefix}{name}.")
        elif ann is float:
            keys.append(prefix + name)
    return keys


PROCEDURE_FLOATS = _float_keys(ProcedureProfile)


@pytest.mark.parametrize("value", ["inf", ".inf", "-.inf", ".nan", "nan"])
@pytest.mark.parametrize("key", PROCEDURE_FLOATS)
def test_no_procedure_float_takes_inf_or_nan(key, value):
    with pytest.raises(ProfileError) as exc:
        load_procedure("default", [f"{key}={value}"])
    msg = str(exc.value)
    assert f"--set {key}={value}" in msg and "finite" in msg and "\n" not in msg


@pytest.mark.parametrize("key", _float_keys(profile_model("robot")))
def test_no_robot_float_takes_nan(tmp_path, key):
    section, _, leaf = key.rpartition(".")
    line = f"{section}: {{{leaf}: .nan}}" if section else f"{key}: .nan"
    p = tmp_path / "r.yaml"
    p.write_text(_drop_key(load_robot_text(), key) + f"\n{line}\n")
    with pytest.raises(ProfileError, match=rf"{p}: {key}: .*finite"):
        load_robot(str(p))


@pytest.mark.parametrize("key", _float_keys(profile_model("sensor")))
def test_no_sensor_float_takes_inf(tmp_path, key):
    base = _builtin_text("sensors", "myrmex16")
    p = tmp_path / "s.yaml"
    p.write_text(_drop_key(base, key) + f"\n{key}: .inf\n")
    with pytest.raises(ProfileError, match=rf"{p}: {key}: .*finite"):
        load_sensor(str(p))


def test_home_q_must_be_finite(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_text(_drop_key(load_robot_text(), "home_q") + "\nhome_q: [0, 0.6, 0, .nan, 0, 0.9, 0]\n")
    with pytest.raises(ProfileError, match="home_q.3: .*finite"):
        load_robot(str(p))


@pytest.mark.parametrize("override,key,allowed", [
    ("servo.max_force_n=1e9", "servo.max_force_n", "<= 20 N"),
    ("servo.max_force_n=25", "servo.max_force_n", "<= 20 N"),
    ("servo.f_des_n=50", "servo.f_des_n", "<= 10 N"),
    ("servo.k_stiff_m_s_n=5", "servo.k_stiff_m_s_n", "<= 0.05 m/s/N"),
    ("servo.lost_contact_s=100", "servo.lost_contact_s", "<= 1 s"),
    ("servo.settle_s=1e6", "servo.settle_s", "<= 30 s"),
    ("teach_in.timeout_s=1e9", "teach_in.timeout_s", "<= 600 s"),
    ("ep1.speed_m_s=1", "ep1.speed_m_s", "<= 0.05 m/s"),
    ("ep1.max_travel_m=10", "ep1.max_travel_m", "<= 0.2 m"),
    ("ep2.k_contact=1e4", "ep2.k_contact", "<= 50"),
    ("ep3.amplitude_rad_s=3", "ep3.amplitude_rad_s", "<= 0.5 rad/s"),
    ("ep3.period_s=0.001", "ep3.period_s", "1 <= value <= 60 s"),
    ("ep3.cycles_per_axis=1000", "ep3.cycles_per_axis", "<= 20"),
    ("verify.pivot_angle_rad=2", "verify.pivot_angle_rad", "<= 0.3 rad"),
    ("verify.hold_s=1e5", "verify.hold_s", "<= 10 s"),
    ("estimators.derivative_window=100000000", "estimators.derivative_window", "<= 1000"),
])
def test_safety_values_have_an_upper_bound(override, key, allowed):
    with pytest.raises(ProfileError) as exc:
        load_procedure("default", [override])
    msg = str(exc.value)
    assert msg.startswith(f"--set {override}: {key}:"), msg
    assert allowed in msg and "\n" not in msg


def test_force_set_point_stays_below_half_the_cap():
    assert load_procedure("default", ["servo.max_force_n=10", "servo.f_des_n=5"]).servo.f_des_n == 5
    # the order of the options does not matter: the combination is judged
    assert load_procedure("default", ["servo.f_des_n=5", "servo.max_force_n=10"]).servo.f_des_n == 5
    with pytest.raises(ProfileError) as exc:
        load_procedure("default", ["servo.f_des_n=3"])  # cap 5 N: at most 2.5 N
    msg = str(exc.value)
    assert msg.startswith("--set servo.f_des_n=3: servo.f_des_n:")
    assert "0.5 x servo.max_force_n" in msg and "2.5 N" in msg


def test_force_cap_in_a_profile_file(tmp_path):
    p = tmp_path / "proc.yaml"
    p.write_text("name: mine\nservo: {max_force_n: 1e9}\n")  # YAML 1.1 reads 1e9 as text
    with pytest.raises(ProfileError, match=rf"^{p}: servo.max_force_n: .*<= 20 N"):
        load_procedure(str(p))
    p.write_text("name: mine\nservo: {f_des_n: 4.0, max_force_n: 6.0}\n")
    with pytest.raises(ProfileError, match=rf"^{p}: servo.f_des_n: .*3 N"):
        load_procedure(str(p))


@pytest.mark.parametrize("text,key", [
    ("fri: {stiffness_nm_rad: 1.0e6}", "fri.stiffness_nm_rad"),
    ("max_tracking_error_rad: 3.0", "max_tracking_error_rad"),
    ("fri: {missed_cycles_stop: 100000}", "fri.missed_cycles_stop"),
])
def test_robot_safety_values_bounded(tmp_path, text, key):
    p = tmp_path / "r.yaml"
    p.write_text(_drop_key(load_robot_text(), key) + f"\n{text}\n")
    with pytest.raises(ProfileError, match=rf"{p}: {key}: .*allowed"):
        load_robot(str(p))


@pytest.mark.parametrize("old,new", [
    ("fri_damping", "fri.damping (in the fri: section of the fri device family, docs/fri.md)"),
    ("t1_max_joint_velocity_rad_s", "fri.t1_max_joint_velocity_rad_s (in the fri: section of "
     "the fri device family, docs/fri.md)"),
    ("fri_cycle_s", "cycle_s"),
])
def test_a_flat_fri_key_of_an_older_profile_names_its_new_place(tmp_path, old, new):
    p = tmp_path / "r.yaml"
    p.write_text(_drop_key(load_robot_text(), "cycle_s") + f"\n{old}: 0.004\n")
    with pytest.raises(ProfileError) as exc:
        load_robot(str(p))
    assert str(exc.value) == f"{p}: {old}: moved: it is now {new}"


@pytest.mark.parametrize("text,key", [
    ("max_frame_age_s: 10.0", "max_frame_age_s"),
    ("contact_threshold: 5000.0", "contact_threshold"),
    ("max_baseline: 1.0e6", "max_baseline"),
])
def test_sensor_safety_values_bounded(tmp_path, text, key):
    p = tmp_path / "s.yaml"
    p.write_text(_drop_key(_builtin_text("sensors", "myrmex16"), key) + f"\n{text}\n")
    with pytest.raises(ProfileError, match=rf"{p}: {key}:"):
        load_sensor(str(p))


def test_a_boolean_is_not_a_number():
    with pytest.raises(ProfileError, match="servo.max_force_n: .*number"):
        load_procedure("default", ["servo.max_force_n=yes"])


@pytest.mark.parametrize("override,needle", [
    ("servo.max_force_n=inf", "servo.max_force_n"),
    ("servo.max_force_n=1e9", "servo.max_force_n"),
    ("servo.f_des_n=50", "servo.f_des_n"),
])
def test_cli_refuses_before_any_motion(monkeypatch, capsys, tmp_path, override, needle):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(monkeypatch, capsys, "calibrate", "--sim", "--set", override)
    assert code == 2, err
    assert err.count("error:") == 1 and f"--set {override}: {needle}:" in err
    assert "allowed" in err or "x servo.max_force_n" in err
    assert "Teach-in" not in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # no recording, no frame: nothing was started


def test_cli_verify_refuses_too(monkeypatch, capsys, tmp_path):
    import numpy as np

    from tactcal.result.toolframe import ToolFrame

    ToolFrame(T=np.eye(4), parent_frame="lwr_flange").save(tmp_path / "t.yaml")
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, "verify", "t.yaml", "--sim", "--set",
                           "verify.pivot_angle_rad=nan")
    assert code == 2 and "--set verify.pivot_angle_rad=nan: verify.pivot_angle_rad:" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.yaml"]


# --------------------------------------------------------------------------- helpers

def _builtin_text(folder: str, name: str) -> str:
    from importlib import resources

    return (resources.files("tactcal.profiles") / folder / f"{name}.yaml").read_text()


def load_robot_text() -> str:
    # the built-in LWR profile with its URDF path made absolute, so it loads from tmp_path
    from importlib import resources

    folder = resources.files("tactcal.profiles") / "robots"
    text = (folder / "lwr4plus.yaml").read_text()
    return text.replace("urdf: lwr4plus.urdf", f"urdf: {folder / 'lwr4plus.urdf'}")


def _drop_key(text: str, key: str) -> str:
    """The profile text without the top-level key of ``key`` (and the block nested under it)."""
    top, kept, inside = key.split(".")[0], [], False
    for line in text.splitlines():
        if line.startswith(f"{top}:"):
            inside = True
        elif inside and not line[:1].isspace():
            inside = False
        if not inside:
            kept.append(line)
    return "\n".join(kept)



@pytest.mark.parametrize("override,needle", [
    ("ep2.corners_taxel=[[7.5, 7.5], [3, 30]]", "ep2.corners_taxel: (3, 30) is off the pad"),
    ("ep2.corners_taxel=[[7.5, 7.5], [-1, 3]]", "ep2.corners_taxel: (-1, 3) is off the pad"),
    ("servo.f_des_n=0.05", "servo.f_des_n: 0.05 N is below the sensor's min_contact_force_n"),
])
def test_procedure_must_fit_the_sensor(monkeypatch, capsys, tmp_path, override, needle):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, "calibrate", "--sim", "--set", override)
    assert code == 2 and needle in err and "myrmex16" in err, err
    assert list(tmp_path.iterdir()) == []


def test_unknown_key_lists_the_known_ones():
    with pytest.raises(ProfileError, match=r"--set servo.f_des=1: servo.f_des: not a known key "
                                           r"\(known here: f_des_n, "):
        load_procedure("default", ["servo.f_des=1"])


@pytest.mark.parametrize("value,needle", [
    ("[1", "not valid YAML"),
    ("!!python/object:os.system", "no tags"),
    ("{a: 1, a: 2}", "duplicate key 'a'"),
    ("1\n---\n2", "not valid YAML"),
])
def test_set_value_not_yaml_is_one_line(monkeypatch, capsys, tmp_path, value, needle):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, "calibrate", "--sim", "--set",
                           f"servo.f_des_n={value}")
    assert code == 2 and needle in err and "Traceback" not in err, err
    assert f"--set servo.f_des_n={value.splitlines()[0]}" in err


@pytest.mark.parametrize("old", ["address_layout", "sensor_type_id", "device_id", "board"])
def test_an_agni_key_of_an_older_sensor_profile_names_its_new_place(tmp_path, old):
    # the module's wire format moved out of the pad's physics into the agni: section
    p = tmp_path / "s.yaml"
    value = "channel-major" if old == "address_layout" else "512"
    p.write_text(_builtin_text("sensors", "myrmex16") + f"\n{old}: {value}\n")
    with pytest.raises(ProfileError) as exc:
        load_sensor(str(p))
    assert str(exc.value) == (f"{p}: {old}: moved: it is now agni.{old} (in the agni: section "
                              "of the agni device family, docs/agni.md)")


def test_a_typo_in_a_family_section_is_refused_naming_the_section_keys(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_text(load_robot_text().replace("  damping: 0.4", "  dampin: 0.4"))
    with pytest.raises(ProfileError) as exc:
        load_robot(str(p))
    assert str(exc.value).startswith(f"{p}: fri.dampin: not a known key (known here: "
                                     "min_quality_start, min_quality_run,")
