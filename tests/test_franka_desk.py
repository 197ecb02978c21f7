"""Desk's end-effector file: the fields Franka's end-effector commissioning manual names (id
without an 'ee-' prefix, name, color, mass, centerOfMass as x, y, z, transformation as the
16 entries of the 4 x 4 flange-to-end-effector transform column by column, inertia as the 9
of the symmetric tensor column by column), the transform from Franka's flange F (fr3_link8)."""

from __future__ import annotations

import json

import numpy as np
from scipy.spatial.transform import Rotation

from tactcal.frames import make_T
from tactcal.result.toolframe import ToolFrame


def _tool(tmp_path, parent="fr3_link8"):
    R = Rotation.from_euler("ZYX", [-45.0, 5.0, 180.0], degrees=True).as_matrix()
    T = make_T(R, np.array([0.01, -0.02, 0.05]))
    ToolFrame(T=T, parent_frame=parent, covariance=np.diag([1e-8] * 3 + [1e-6] * 3)).save(
        tmp_path / "t.yaml")
    return T


def test_the_file_has_desks_fields_column_major(monkeypatch, capsys, tmp_path) -> None:
    from conftest import run_cli

    T = _tool(tmp_path)
    code, out, err = run_cli(monkeypatch, capsys, "export-urdf", str(tmp_path / "t.yaml"),
                             "--for", "franka-desk")
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc) == {"id", "name", "color", "mass", "centerOfMass", "transformation",
                        "inertia"}
    assert not doc["id"].startswith("ee-") and " " not in doc["id"]
    M = np.array(doc["transformation"]).reshape(4, 4, order="F")  # column by column
    assert np.allclose(M, T, rtol=0, atol=1e-12)
    assert np.allclose(doc["transformation"][12:15], [0.01, -0.02, 0.05], rtol=0, atol=1e-15)
    assert len(doc["centerOfMass"]) == 3 and len(doc["inertia"]) == 9
    assert "load_mass_kg is 0" in err  # the shipped fr3 profile sets no load: say so


def test_a_frame_in_another_flange_or_profile_is_refused(monkeypatch, capsys, tmp_path) -> None:
    from conftest import run_cli

    _tool(tmp_path, parent="lwr_flange")
    code, _, err = run_cli(monkeypatch, capsys, "export-urdf", str(tmp_path / "t.yaml"),
                           "--for", "franka-desk")
    assert code == 2 and "from Franka's flange fr3_link8" in err
    code, _, err = run_cli(monkeypatch, capsys, "export-urdf", str(tmp_path / "t.yaml"),
                           "--for", "franka-desk:lwr4plus")
    assert code == 2 and "not a Franka profile" in err


def test_the_load_comes_from_the_profile(monkeypatch, capsys, tmp_path) -> None:
    import shutil
    from importlib.resources import files

    import yaml
    from conftest import run_cli

    _tool(tmp_path)
    robots = files("tactcal.profiles") / "robots"
    shutil.copy(str(robots / "fr3.urdf"), tmp_path / "fr3.urdf")  # the profile names it
    doc = yaml.safe_load((robots / "fr3.yaml").read_text())
    doc.setdefault("franka", {}).update({"load_mass_kg": 0.35, "load_com_m": [0.0, 0.0, 0.03],
                                         "load_inertia_kgm2": [1e-4, 0, 0, 0, 2e-4, 0, 0, 0,
                                                               3e-4]})
    (tmp_path / "fr3_tool.yaml").write_text(yaml.safe_dump(doc))
    code, out, err = run_cli(monkeypatch, capsys, "export-urdf", str(tmp_path / "t.yaml"),
                             "--for", f"franka-desk:{tmp_path / 'fr3_tool.yaml'}")
    assert code == 0, err
    got = json.loads(out)
    assert got["mass"] == 0.35 and got["centerOfMass"] == [0.0, 0.0, 0.03]
    assert got["inertia"][0] == 1e-4 and got["inertia"][4] == 2e-4 and "load_mass_kg" not in err
