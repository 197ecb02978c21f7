"""The whole procedure in simulation, on several seeds and arms."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import pose_errors, simulate


@pytest.mark.parametrize("seed", [5, 11])
def test_calibration_meets_accuracy_on_seeds(seed):
    res, world = simulate(seed)
    dt, dr = pose_errors(res.frame.T, world.e_T_s)
    assert dt < 0.5e-3 and np.degrees(dr) < 0.3
    # the online EST3 only steers the rolls' pivot here (its accuracy on the paper's sequence:
    # tests/test_explore.py); what the rolls need of it, the contact kept on the pad, is
    # tests/test_active_explore.py's
    names = [p["phase"] for p in res.phases]
    # active exploration: the goto is its first slide, across EP1's
    assert names[:6] == ["teach_in", "settle", "ep1", "goto", "ep3", "ep2"] and names[-1] == "retreat"
    assert res.frame.parent_frame == "lwr_flange"
    # the reported covariance is honest: the error lies within a few of its sigmas
    err = res.frame.T[:3, 3] - world.e_T_s[:3, 3]
    sd = np.sqrt(np.diag(res.frame.covariance)[:3])
    assert np.all(np.abs(err) < 4 * sd), (err, sd)


def test_calibration_on_panda():
    res, world = simulate(2, robot="panda")
    dt, dr = pose_errors(res.frame.T, world.e_T_s)
    assert dt < 0.5e-3 and np.degrees(dr) < 0.3
    assert res.frame.parent_frame == "panda_link8"


def test_estimators_never_see_the_truth():
    """The procedure's inputs are the drivers' outputs only: no world object reaches them."""
    import tactcal.estimators.pipeline as pipeline
    import tactcal.run.exploration as exploration
    import tactcal.run.procedure as procedure

    for mod in (pipeline, procedure, exploration):
        src = open(mod.__file__).read()
        assert "tactcal.sim" not in src and "e_T_s =" not in src


def test_later_rounds_start_where_the_procedure_profile_says():
    """ep1.start_offset_m places the contact before each later round's EP1 (it was a constant;
    the paper's rounds: with explore a round is EP2 alone)."""
    from tactcal.profile import load_procedure, load_robot, load_sensor
    from tactcal.run.procedure import Calibration

    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    pp = load_procedure("paper", ["ep1.start_offset_m=0.007", "estimators.max_rounds=2"])
    goals: list[np.ndarray] = []

    class Dry(Calibration):  # the sequence's decisions only: no devices, no primitives
        def _set_mode(self, mode) -> None:
            pass

        def _run(self, prim) -> dict:
            return {}

        def _goto(self, goal: np.ndarray) -> None:
            goals.append(goal)

    cal = Dry(None, None, rp, sp, pp)
    cal.est.e_R_s = np.eye(3)
    cal._sequence()
    assert np.allclose(goals[1], [sp.size_m[0] / 2 - pp.ep1.border_m - 0.007, 0.0])
