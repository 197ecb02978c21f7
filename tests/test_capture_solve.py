"""Capture apart from solve: the batch solve takes a capture's contact samples and knows nothing
of the online estimators or the live loop."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from _verify_helpers import calibrated

from tactcal.estimators.dataset import ContactSamples
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.estimators.solve import BatchSolve, solve_capture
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
    est, capture = result.estimator, result.capture
    assert capture is est.capture
    data = capture.dataset()
    assert isinstance(data, ContactSamples) and len(data) >= result.batch.n_samples
    rp, sp, pp = load_robot("lwr4plus"), load_sensor("myrmex16"), load_procedure("default")
    kin = KinematicUncertainty(ArmModel(rp), rp.kinematic_accuracy)
    # the same capture, solved again from the online estimate without the estimator
    again = BatchSolve(sp, pp.estimators, est.e_R_s, est.r_es)(
        data, kin, pp.object, pp.quality, t0=float(capture.arrays()["t"][0]))
    assert np.array_equal(again.e_R_s, result.batch.e_R_s)
    assert np.array_equal(again.r_es, result.batch.r_es)
    assert np.array_equal(again.covariance, result.batch.covariance)
    # and through the function the run calls, from the online estimate alone
    once = solve_capture(capture, result.online_e_R_s, result.online_r_es, pp.estimators, kin,
                         pp.object, pp.quality)
    assert np.array_equal(once.e_R_s, result.batch.e_R_s)
    assert np.array_equal(once.covariance, result.batch.covariance)


def test_the_gate_judges_the_capture_and_its_frame():
    import pytest

    from tactcal.errors import RefusedFrame
    from tactcal.result.gate import check_frame

    result, _ = calibrated(3)
    capture, pp = result.capture, load_procedure("default")
    run = [p["phase"] for p in result.phases]
    whole = capture.dataset(run)
    assert whole.finished == tuple(run)
    check_frame(whole, result.batch, pp.quality)  # the run's own capture passes
    # the phases that ended travel with the samples, whichever of them a solve takes
    late = whole.select(whole.t > whole.t[len(whole) // 2])
    assert late.finished == whole.finished
    cut = capture.dataset(run[:run.index("ep2")])  # the same samples, the run cut short in EP2
    with pytest.raises(RefusedFrame, match="did not finish EP2"):
        check_frame(cut, result.batch, pp.quality)


def _contact(x: float, y: float, force: float = 2.0):
    from tactcal.perception.tactile import Contact

    return Contact(True, force, force, x, y, 9, 100.0)


def test_the_capture_keeps_every_sample_with_its_phase_and_grows():
    from tactcal.estimators.capture import Capture
    from tactcal.perception.tactile import NO_CONTACT

    sp = load_sensor("myrmex16")
    capture = Capture(sp, cap=4)
    T = np.eye(4)
    capture.observe(0.0, T, NO_CONTACT, q=np.zeros(7))  # before any phase: no phase name
    capture.begin("ep1")
    for k in range(1, 9):
        T = T.copy()
        T[0, 3] = 0.001 * k
        capture.observe(0.01 * k, T, _contact(0.001 * k, 0.0), q=np.full(7, k))
    capture.end()
    capture.observe(0.09, T, _contact(0.0, 0.0), q=np.ones(7))  # between phases
    capture.begin("ep2")
    capture.observe(0.10, T, _contact(sp.size_m[0] / 2 - 0.001, 0.0), q=np.ones(7))  # at the edge
    a = capture.arrays()
    assert capture.samples == 11 and list(a["phase"]) == [""] + ["ep1"] * 8 + ["", "ep2"]
    assert a["p_e"][8, 0] == 0.008 and a["c"][3, 2] == -sp.compliance_m_per_n * 2.0
    data = capture.dataset(("ep1",))
    # in contact and in a contact phase, well inside the pad: the eight samples of EP1
    assert len(data) == 8 and data.q[-1, 0] == 8 and data.finished == ("ep1",)
    assert capture.t0 == 0.0


def test_the_faulty_taxels_excluded_leave_the_capture_and_say_so():
    from tactcal.estimators.capture import Capture
    from tactcal.perception.taxel_health import FaultyTaxel

    sp = load_sensor("myrmex16")
    capture = Capture(sp)
    capture.begin("ep2")
    dead = FaultyTaxel(8, 8, "dead", 0.0, 100)
    x, y = capture.faulty_xy([dead])[0]
    for k in range(20):
        near = k % 2 == 0
        capture.observe(0.01 * k, np.eye(4), _contact(x if near else x + 0.02, y))
    assert len(capture.dataset()) == 20
    warnings = capture.exclude_faulty([dead])
    assert len(capture.dataset()) == 10 and "the 10 contact samples" in warnings[0]
    assert capture.exclude_faulty([]) == [] and len(capture.dataset()) == 20


def test_contacts_are_left_out_further_from_a_hot_taxel_than_from_a_dead_one():
    # a hot taxel reads the blob's tail many times over: its pull reaches a pitch further
    from tactcal.estimators.capture import Capture
    from tactcal.perception.taxel_health import FaultyTaxel

    sp = load_sensor("myrmex16")
    for kind, kept in (("dead", 20), ("hot", 10)):
        capture = Capture(sp)
        capture.begin("ep2")
        taxel = FaultyTaxel(8, 8, kind, 0.0, 100)
        x, y = capture.faulty_xy([taxel])[0]
        for k in range(20):  # half 2.5 pitches away, half 4
            capture.observe(0.01 * k, np.eye(4), _contact(x + sp.pitch_m * (2.5 + 1.5 * (k % 2)), y))
        warnings = capture.exclude_faulty([taxel])
        assert len(capture.dataset()) == kept, kind
        assert f"within {taxel.exclude_pitches * sp.pitch_m * 1000:.0f} mm of it" in warnings[0]
    both = capture.exclude_faulty([FaultyTaxel(3, 3, "dead", 0.0, 100), taxel])
    assert "within 10 mm of a dead one or 15 mm of a hot one" in both[0]


def test_the_observation_path_fills_the_capture_before_the_estimators_see_a_sample():
    from tactcal.estimators.capture import Capture
    from tactcal.perception.observation import Observer

    sp = load_sensor("myrmex16")
    capture = Capture(sp)
    seen = []

    class Sink:
        def begin(self, phase) -> None:
            seen.append(("begin", capture.phase))

        def observe(self, t, g_T_e, contact, q=None) -> None:
            seen.append(("observe", capture.samples))

        def end(self) -> dict:
            seen.append(("end", capture.phase))
            return {"ended": True}

    obs = Observer(sp, Sink(), capture)
    obs.begin("ep1")
    obs.observe(0.0, np.eye(4), None, _contact(0.0, 0.0))
    obs.observe(0.004, np.eye(4), None, _contact(0.0, 0.0))
    assert obs.end() == {"ended": True}
    assert seen == [("begin", "ep1"), ("observe", 1), ("observe", 2), ("end", "ep1")]
    assert capture.phase == ""
