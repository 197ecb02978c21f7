"""Refusals that name the real cause: a mirrored taxel map, a lagging force reading
(tactcal.estimators.diagnosis)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import simulate

from tactcal.errors import ContactLost, SafetyStop
from tactcal.estimators.diagnosis import handedness, normal_lag
from tactcal.frames import exp_so3


def _slides(mirror: bool):
    """A flange sliding the pad along x, then along y (no rotation), over a fixed tip."""
    t = np.arange(0.0, 4.0, 0.004)
    v = np.where((t < 2.0)[:, None], [0.02, 0.0, 0.0], [0.0, 0.02, 0.0])
    e_R_s = exp_so3([0.2, -0.1, 0.7])
    p_e = np.cumsum(v * 0.004, axis=0)
    R_e = np.repeat(np.eye(3)[None], len(t), axis=0)
    r_es = np.array([0.0, 0.0, 0.1])
    tip = r_es + e_R_s @ [0.0, 0.0, 0.0]
    c = np.einsum("ji,nj->ni", e_R_s, tip - p_e - r_es)  # the tip in the sensor frame
    if mirror:
        c[:, 1] = -c[:, 1]
    return t, p_e, R_e, c, np.ones(len(t), bool), e_R_s, r_es


def test_a_right_map_is_a_rotation_and_a_mirrored_one_a_reflection():
    right = handedness(*_slides(False))
    mirrored = handedness(*_slides(True))
    assert right.judged and not right.mirrored and right.det == pytest.approx(1.0, abs=1e-6)
    assert mirrored.mirrored and mirrored.det == pytest.approx(-1.0, abs=1e-6)


def test_a_contact_that_moves_less_than_predicted_is_no_less_mirrored():
    # foam that sticks, a pitch off: the contact covers 60 % of the predicted travel; the map is
    # judged by its sign, not its size (unscaled, a reflection of 0.6 had det -0.36)
    t, p_e, R_e, c, ok, e_R_s, r_es = _slides(True)
    c0 = c[0]
    short = c0 + 0.6 * (c - c0)
    h = handedness(t, p_e, R_e, short, ok, e_R_s, r_es)
    assert h.mirrored and h.det == pytest.approx(-1.0, abs=1e-6)
    t, p_e, R_e, c, ok, e_R_s, r_es = _slides(False)
    right = handedness(t, p_e, R_e, c[0] + 0.6 * (c - c[0]), ok, e_R_s, r_es)
    assert not right.mirrored and right.det == pytest.approx(1.0, abs=1e-6)


def test_one_direction_alone_cannot_tell():
    t, p_e, R_e, c, ok, e_R_s, r_es = _slides(True)
    ok[len(t) // 2:] = False
    assert not handedness(t, p_e, R_e, c, ok, e_R_s, r_es).judged


def test_a_mirrored_map_is_named_not_the_object():
    # seed 3 of the harsh world reverses the module's rows: the move after EP1 goes the
    # mirror way and the contact is lost
    with pytest.raises(ContactLost, match=r"contact lost during goto .*not the object, most "
                                          r"likely: the taxel map looks mirrored.*doctor "
                                          r"--sensor URL --watch"):
        simulate(3, "harsh:mirror")


def _pressing(lag_s: float, seed: int = 0):
    """A flange pressing the pad along its normal with a servo's ringing (3-9 Hz) over 4 s, and
    the depth the sensor shows ``lag_s`` after the travel (0.01 mm of noise)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 4.0, 0.004)
    e_R_s = exp_so3([0.2, -0.1, 0.7])
    n = e_R_s[:, 2]
    travel = 3e-4 + 5e-5 * np.sin(2 * np.pi * 3.0 * t) + 3e-5 * np.sin(2 * np.pi * 9.0 * t + 1)
    p_e = travel[:, None] * n + 1e-3 * t[:, None] * e_R_s[:, 0]  # and a slow slide
    R_e = np.repeat(np.eye(3)[None], len(t), axis=0)
    c = np.zeros((len(t), 3))
    c[:, 2] = -(np.interp(t - lag_s, t, travel) + rng.normal(0, 1e-5, len(t)))
    return t, p_e, R_e, c, np.ones(len(t), bool), e_R_s, np.zeros(3)


@pytest.mark.parametrize("lag_s", [0.0, 0.012, 0.025])
def test_the_force_readings_lag_is_found_from_the_travel_along_the_normal(lag_s):
    lag = normal_lag(*_pressing(lag_s))
    assert lag.lag_s == pytest.approx(lag_s, abs=1e-3) and lag.correlation > 0.9
    assert lag.plain() == (lag_s > 0.01)


def test_a_depth_that_does_not_follow_the_travel_shows_no_lag():
    t, p_e, R_e, c, ok, e_R_s, r_es = _pressing(0.0)
    c[:, 2] = -np.random.default_rng(1).normal(3e-4, 1e-5, len(t))  # noise alone
    assert not normal_lag(t, p_e, R_e, c, ok, e_R_s, r_es).plain()


def test_an_over_force_from_a_lagging_sensor_names_the_lag():
    # seed 14 of the harsh world: a sensor 19.2 ms late (about 20 ms with its transfer) makes
    # the force servo overshoot early in EP3
    with pytest.raises(SafetyStop, match=r"over-force: .*most likely the force reading lags the "
                                         r"arm's travel along the pad's normal by about 2\d ms"):
        simulate(14, "harsh")


def _sagging(sag_m_per_m2: float, seed: int = 0):
    """The slides and rolls of test_honesty's run on a pad whose face sags by
    ``sag_m_per_m2`` times the squared distance from its centre (the contacts read flat)."""
    from test_honesty import R_TRUE, R_TRUE_ES, TIP, sphere_contacts

    from tactcal.estimators.batch import refine

    p_e, R_e, c, ph, t = sphere_contacts(R_TRUE, R_TRUE_ES, TIP, n=1200, seed=seed, noise=2e-5)
    rho2 = np.sum(c[:, :2] ** 2, axis=1)
    # the tip touches the face where it is: below the flat pad the reading assumes
    p_e = p_e + np.einsum("nij,j->ni", R_e, R_TRUE[:, 2]) * (sag_m_per_m2 * rho2)[:, None]
    return refine(R_TRUE, R_TRUE_ES, p_e, R_e, c, phases=ph, t=t, block=40)


def test_a_sagging_pad_is_named_from_the_residuals_structure():
    from tactcal.estimators.diagnosis import structure_message

    flat = _sagging(0.0)
    assert max(flat.structure.values()) < 0.1 and structure_message(flat.structure) is None
    sag = _sagging(0.5)  # 0.45 mm lower at 30 mm from the centre
    assert sag.structure["curved pad"] > 0.5
    assert sag.structure["curved pad"] > 3 * max(sag.structure["timing"],
                                                 sag.structure["pitch per axis"])
    said = structure_message(sag.structure)
    assert said.startswith("the residual along the pad's normal grows with the distance")
    assert "curved or sags" in said and "% of the residual" in said


def test_a_pitch_off_along_one_axis_only_is_named():
    from test_honesty import R_TRUE, R_TRUE_ES, TIP, sphere_contacts

    from tactcal.estimators.batch import refine
    from tactcal.estimators.diagnosis import structure_message

    p_e, R_e, c, ph, t = sphere_contacts(R_TRUE, R_TRUE_ES, TIP, n=1200, seed=0, noise=2e-5)
    c = c.copy()
    c[:, 0] /= 1.03  # the columns 3 % wider apart than the profile says, the rows right
    res = refine(R_TRUE, R_TRUE_ES, p_e, R_e, c, phases=ph, t=t, block=40)
    assert res.structure["pitch per axis"] > 0.5
    assert structure_message(res.structure).startswith("the residual grows along one taxel axis")


@pytest.mark.parametrize("flip", [(1.0, -1.0, 1.0), (-1.0, 1.0, 1.0)], ids=["rows", "columns"])
def test_a_capture_that_only_a_mirrored_map_fits_is_refused_at_the_batch_naming_it(flip):
    # the run's own capture with the rows (or the columns) reversed, as a module wired the
    # other way would give it: the right-handed fit blames a delay; the refusal names the map
    from dataclasses import replace

    from _verify_helpers import calibrated

    from tactcal.estimators.kinematic_error import KinematicUncertainty
    from tactcal.estimators.solve import BatchSolve
    from tactcal.kinematics import ArmModel
    from tactcal.profile import load_procedure, load_robot, load_sensor

    result, _ = calibrated(3)
    est = result.estimator
    data = result.capture.dataset()
    rp, sp, pp = load_robot("lwr4plus"), load_sensor("myrmex16"), load_procedure("default")
    solve = BatchSolve(sp, pp.estimators, est.e_R_s, est.r_es)
    kin = KinematicUncertainty(ArmModel(rp), rp.kinematic_accuracy)
    mirrored = solve(replace(data, c=data.c * np.array(flip)), kin, pp.object, pp.quality,
                     t0=float(data.t[0]))
    assert mirrored.refusal.startswith("the taxel map looks mirrored: no right-handed frame")
    assert "rows in the reverse order" in mirrored.refusal
    assert "doctor --sensor URL --watch" in mirrored.refusal
    # the figures: the mirrored fit at the clean run's residual
    assert f"{result.batch.rms_m * 1000:.3f} mm rms)" in mirrored.refusal
    assert result.batch.refusal is None
