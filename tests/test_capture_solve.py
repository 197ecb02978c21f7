"""Capture apart from solve: the batch solve takes a capture's contact samples and knows nothing
of the online estimators or the live loop."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from _verify_helpers import calibrated

from tactcal.estimators.dataset import ContactSamples
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.estimators.solve import BatchSolve
from tactcal.kinematics import ArmModel
from tactcal.profile import load_procedure, load_robot, load_sensor


def test_the_solve_imports_no_online_estimator_and_no_live_loop():
    code = ("import sys, tactcal.estimators.solve; print(' '.join(m for m in sys.modules if m in "
            "('tactcal.estimators.pipeline', 'tactcal.perception.observation', 'tactcal.run.loop', "
            "'tactcal.run.procedure')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_a_capture_solved_on_its_own_gives_the_runs_frame():
    result, _ = calibrated(3)  # the run test_verify calibrates too (cached per session)
    est = result.estimator
    data = est.dataset()
    assert isinstance(data, ContactSamples) and len(data) >= result.batch.n_samples
    rp, sp, pp = load_robot("lwr4plus"), load_sensor("myrmex16"), load_procedure("default")
    # the same capture, solved again from the online estimate without the estimator
    again = BatchSolve(sp, pp.estimators, est.e_R_s, est.r_es)(
        data, KinematicUncertainty(ArmModel(rp), rp.kinematic_accuracy), pp.object, pp.quality,
        t0=float(est.arrays()["t"][0]))
    assert np.array_equal(again.e_R_s, result.batch.e_R_s)
    assert np.array_equal(again.r_es, result.batch.r_es)
    assert np.array_equal(again.covariance, result.batch.covariance)


def test_the_gate_judges_the_capture_and_its_frame():
    import pytest

    from tactcal.errors import RefusedFrame
    from tactcal.result.gate import check_frame

    result, _ = calibrated(3)
    est, pp = result.estimator, load_procedure("default")
    run = [p["phase"] for p in result.phases]
    whole = est.dataset(run)
    assert whole.finished == tuple(run)
    check_frame(whole, result.batch, pp.quality)  # the run's own capture passes
    # the phases that ended travel with the samples, whichever of them a solve takes
    late = whole.select(whole.t > whole.t[len(whole) // 2])
    assert late.finished == whole.finished
    cut = est.dataset(run[:run.index("ep2")])  # the same samples, the run cut short in EP2
    with pytest.raises(RefusedFrame, match="did not finish EP2"):
        check_frame(cut, result.batch, pp.quality)
