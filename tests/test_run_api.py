"""The run API as a Python user calls it (the README's example): calibrate, then verify."""

from __future__ import annotations

import numpy as np

from tactcal import run
from tactcal.recording import open_session


def test_calibrate_then_verify_in_python(tmp_path):
    setup = run.load_setup("lwr4plus", "myrmex16", "default", ["estimators.max_rounds=1"])
    run.simulate(setup, seed=3)
    out = run.calibrate(setup, "sim://", "sim://", recording=tmp_path / "s3.mcap",
                        command=["python"])
    assert out.recording == str(tmp_path / "s3.mcap") and out.recording_problem is None
    prov = out.frame.provenance
    assert prov["simulation"]["seed"] == 3 and prov["devices"] == {"robot": "sim://",
                                                                   "sensor": "sim://"}
    assert np.linalg.norm(out.frame.T[:3, 3] - setup.world.e_T_s[:3, 3]) < 0.5e-3
    meta = open_session(tmp_path / "s3.mcap").metadata
    assert meta["command"] == ["python"] and meta["cycle_s"] == setup.robot.cycle_s
    again = run.load_setup("lwr4plus", "myrmex16", "default")
    run.simulate(again, seed=3)
    check = run.verify(again, out.frame, "sim://", "sim://", recording=None)
    assert check.recording is None and check.result.passed
