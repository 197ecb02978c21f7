"""Honest results (issue 11): the sphere tip, the consider-covariance, the grasp-change test,
the residual check and the validity gate, each on data with a known answer."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from tactcal.errors import InputError, RefusedFrame
from tactcal.estimators.batch import refine
from tactcal.estimators.capture import Capture
from tactcal.estimators.consistency import grasp_change
from tactcal.estimators.dataset import ContactSamples
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.estimators.solve import solve_capture
from tactcal.frames import exp_so3, make_T, rotation_angle
from tactcal.kinematics import ArmModel
from tactcal.perception.tactile import Contact
from tactcal.profile import (
    KinematicAccuracy,
    ObjectParams,
    QualityParams,
    load_procedure,
    load_robot,
    load_sensor,
)
from tactcal.recording import SessionEvent
from tactcal.result.gate import check_calibration_recording, check_frame, check_session, session_end

R_TRUE = exp_so3([0.4, -1.2, 2.0])
R_TRUE_ES = np.array([0.1, 0.05, 0.18])
TIP = np.array([0.6, 0.1, 0.3])


def sphere_contacts(e_R_s, r_es, tip, radius=0.0, n=900, seed=0, noise=0.0, slip_at=None,
                    slip=None):
    """A calibration-like run in time order: a slide, rolls on one spot, then slides again.

    The tip is a sphere (centre ``tip``): the pad touches it one radius from the centre along
    the pad's normal. ``slip`` (a 4x4 change of e_T_s) applies from sample ``slip_at`` on.
    """
    rng = np.random.default_rng(seed)
    p_e, R_e, c, ph = [], [], [], []
    R0 = exp_so3([2.0, 0.3, -0.4])
    third = n // 3
    for i in range(n):
        if third <= i < 2 * third:  # EP3: rolls with the contact held near the centre
            k = i - third
            axis = np.eye(3)[(3 * k) // third]
            Re = exp_so3(axis * 0.15 * np.sin(2 * np.pi * k / 60)) @ R0
            cc = np.array([0.001, -0.001, -0.0003])
            phase = "ep3"
        else:  # slides: the flange keeps its orientation, the contact moves over the pad
            Re = exp_so3(rng.normal(0, 0.002, 3)) @ R0
            cc = np.array([*rng.uniform(-0.03, 0.03, 2), -0.0003])
            phase = "ep1" if i < third else "ep2"
        T = make_T(e_R_s, r_es)
        if slip_at is not None and i >= slip_at:
            T = T @ slip
        R, r = T[:3, :3], T[:3, 3]
        centre = cc + np.array([0.0, 0.0, radius])  # the sphere's centre, sensor frame
        p_e.append(tip - Re @ (r + R @ centre))
        R_e.append(Re)
        c.append(cc + np.append(rng.normal(0, noise, 2), 0.0))
        ph.append(phase)
    return (np.array(p_e), np.array(R_e), np.array(c), np.array(ph, dtype=object),
            np.arange(n) * 0.02)


# ----------------------------------------------------------------------------- the sphere tip

def test_batch_with_the_sphere_recovers_the_frame():
    p_e, R_e, c, ph, _ = sphere_contacts(R_TRUE, R_TRUE_ES, TIP, radius=0.0004)
    R0, r0 = exp_so3([0.02, 0.0, -0.01]) @ R_TRUE, R_TRUE_ES + [0.003, -0.002, 0.001]
    point = refine(R0, r0, p_e, R_e, c, phases=ph)
    sphere = refine(R0, r0, p_e, R_e, c, phases=ph, radius_m=0.0004)
    # a point-contact model puts the frame one radius off, along the pad's normal
    off = point.r_es - R_TRUE_ES
    assert np.linalg.norm(off) == pytest.approx(0.0004, rel=1e-3)
    assert abs(off @ R_TRUE[:, 2]) == pytest.approx(0.0004, rel=1e-3)
    assert np.linalg.norm(sphere.r_es - R_TRUE_ES) < 1e-9
    assert rotation_angle(sphere.e_R_s, R_TRUE) < 1e-9


def test_tip_radius_uncertainty_enters_the_covariance_along_the_normal():
    p_e, R_e, c, ph, _ = sphere_contacts(R_TRUE, R_TRUE_ES, TIP, noise=1e-5)
    sure = refine(R_TRUE, R_TRUE_ES, p_e, R_e, c, phases=ph)
    unsure = refine(R_TRUE, R_TRUE_ES, p_e, R_e, c, phases=ph, radius_std_m=0.0002)
    added = unsure.covariance[:3, :3] - sure.covariance[:3, :3]
    n = R_TRUE[:, 2]
    assert n @ added @ n == pytest.approx(0.0002**2, rel=1e-3)  # all of it along the normal
    assert np.trace(added) == pytest.approx(0.0002**2, rel=1e-3)


# ----------------------------------------------------------------------------- kinematics

def _perturbed_fk(arm: ArmModel, j: int, kind: str, axis: int, eps: float):
    model = arm.model.copy()
    if kind == "offset":
        return lambda q: _fk(model, arm.flange_id, q + eps * np.eye(arm.n)[j - 1])
    d = np.zeros(3)
    d[axis] = eps
    dM = pin.SE3(np.eye(3), d) if kind == "origin" else pin.SE3(pin.exp3(d), np.zeros(3))
    model.jointPlacements[j] = model.jointPlacements[j] * dM
    return lambda q: _fk(model, arm.flange_id, q)


def _fk(model, fid, q):
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[fid].homogeneous


def test_kinematic_sensitivity_matches_finite_differences():
    rp = load_robot("lwr4plus")
    arm = ArmModel(rp)
    acc = KinematicAccuracy(joint_origin_std_m=0.01, joint_origin_std_rad=0.01,
                            joint_offset_std_rad=0.01)
    ku = KinematicUncertainty(arm, acc)
    q = np.array(rp.home_q) + np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.7])
    x_e = np.array([0.03, -0.02, 0.12])
    G = ku.point_sensitivity(q[None], x_e[None])[0] / 0.01  # per unit of each parameter
    eps = 1e-7
    w0 = (arm.fk(q) @ np.append(x_e, 1.0))[:3]
    for j in (1, 3, 5, 7):
        for kind, col0 in (("origin", 0), ("tilt", 3)):
            for axis in range(3):
                w = (_perturbed_fk(arm, j, kind, axis, eps)(q) @ np.append(x_e, 1.0))[:3]
                assert np.allclose((w - w0) / eps, G[:, 7 * (j - 1) + col0 + axis], atol=1e-6)
        w = (_perturbed_fk(arm, j, "offset", 0, eps)(q) @ np.append(x_e, 1.0))[:3]
        assert np.allclose((w - w0) / eps, G[:, 7 * (j - 1) + 6], atol=1e-6)


def test_kinematic_consider_covariance_predicts_the_error_of_an_inaccurate_arm():
    """Arms off their URDF by drawn errors (the profile's sigmas): the frames fitted through
    the URDF scatter as the consider-covariance says."""
    rp = load_robot("lwr4plus")
    arm = ArmModel(rp)
    s_m, s_r = 1e-4, 2e-4
    ku = KinematicUncertainty(arm, KinematicAccuracy(joint_origin_std_m=s_m,
                                                     joint_origin_std_rad=s_r,
                                                     joint_offset_std_rad=s_r))
    rng = np.random.default_rng(3)
    e_R_s, r_es = exp_so3([0.3, 2.5, -0.4]), np.array([0.01, -0.02, 0.09])
    n = 300
    q = np.array(rp.home_q) + np.array([0.15 * np.sin(np.linspace(0, 9, n) * (1 + 0.3 * k) + k)
                                        for k in range(7)]).T
    g_T_e = np.array([arm.fk(qi) for qi in q])
    tip = (g_T_e[0] @ np.append(r_es, 1.0))[:3]
    errs, stds = [], []
    for _ in range(16):
        model = arm.model.copy()
        for j in range(1, model.njoints):
            dM = pin.SE3(pin.exp3(rng.normal(0, s_r, 3)), rng.normal(0, s_m, 3))
            model.jointPlacements[j] = model.jointPlacements[j] * dM
        off = rng.normal(0, s_r, 7)
        true = np.array([_fk(model, arm.flange_id, qi + off) for qi in q])
        # where the tip is on the pad for the true arm: the contacts the sensor reports
        c = np.array([e_R_s.T @ ((np.linalg.inv(T) @ np.append(tip, 1.0))[:3] - r_es)
                      for T in true])
        res = refine(e_R_s, r_es, g_T_e[:, :3, 3], g_T_e[:, :3, :3], c, q=q, kinematics=ku,
                     block=30)
        errs.append(res.r_es - r_es)
        stds.append(np.sqrt(np.diag(res.covariance)[:3]))
    rms_err = np.sqrt(np.mean(np.square(errs), axis=0))
    std = np.mean(stds, axis=0)
    assert np.all(rms_err < 2.0 * std) and np.all(rms_err > std / 3.0), (rms_err, std)
    # without the profile's accuracy the covariance knows nothing of it: far too confident
    bare = refine(e_R_s, r_es, g_T_e[:, :3, 3], g_T_e[:, :3, :3], c, block=30)
    assert np.all(np.sqrt(np.diag(bare.covariance)[:3]) < std / 3.0)


# ----------------------------------------------------------------------------- the grasp

def _whole_and_change(slip=None, slip_at=None, noise=2e-5, seed=1):
    p_e, R_e, c, ph, t = sphere_contacts(R_TRUE, R_TRUE_ES, TIP, n=1200, seed=seed, noise=noise,
                                         slip_at=slip_at, slip=slip)
    whole = refine(R_TRUE, R_TRUE_ES, p_e, R_e, c, phases=ph, block=40)
    return whole, grasp_change(whole, p_e, R_e, c, t, ph, block=40, centroid_bias_m=2e-5,
                               cell_m=0.005)


def test_a_rigid_grasp_is_not_called_a_change():
    for seed in range(3):
        _, change = _whole_and_change(seed=seed)
        assert not change.found and change.statistic < change.threshold


def test_a_slip_after_the_rolls_is_found_with_its_time_and_phases():
    slip = make_T(exp_so3([0.0, 0.0, 5e-4]), [0.0002, -0.0001, 0.0])
    whole, change = _whole_and_change(slip=slip, slip_at=800)
    assert change.found and change.statistic > change.threshold
    assert abs(change.t - 800 * 0.02) <= 40 * 0.02  # within a block of the slip
    assert change.phase_after == "ep2"
    assert change.delta_translation_m == pytest.approx(np.linalg.norm(slip[:3, 3]), rel=0.3)
    assert "EP2" in change.describe() and "t = 16 s" in change.describe()


def _biased_run(slip=None, slip_at=None, seed=1):
    """The run of :func:`sphere_contacts` read through a pad whose every 5 mm cell biases its
    centroids by its own N(0, 0.03 mm) (x, y: the taxels' gain pattern), tested with the
    profile's bound of 0.1 mm."""
    p_e, R_e, c, ph, t = sphere_contacts(R_TRUE, R_TRUE_ES, TIP, n=1200, seed=seed, noise=2e-5,
                                         slip_at=slip_at, slip=slip)
    field = np.random.default_rng(100 + seed).normal(0, 3e-5, (20, 20, 2))
    ij = np.floor(c[:, :2] / 0.005).astype(int) + 10
    c = c.copy()
    c[:, :2] += field[ij[:, 0], ij[:, 1]]
    whole = refine(R_TRUE, R_TRUE_ES, p_e, R_e, c, phases=ph, block=40)
    return grasp_change(whole, p_e, R_e, c, t, ph, block=40, centroid_bias_m=1e-4,
                        cell_m=0.005)


def test_the_cells_biases_are_no_grasp_change_and_do_not_hide_a_step_in_the_rolls():
    # slides over cells of different biases before and after the rolls: no change
    for seed in range(3):
        assert not _biased_run(seed=seed).found
    # a 0.03 mm step halfway through the rolls: the rolls on both sides, on the same spot
    # (the same bias), show it; the slides' cells, each a bias of up to 0.1 mm, cannot hide it
    # (as a consider term on every cell they did: d^2 under the threshold)
    slip = make_T(np.eye(3), [3e-5, 0.0, 0.0])
    for seed in range(3):
        change = _biased_run(slip=slip, slip_at=600, seed=seed)
        assert change.found and change.phase_after == "ep3" and "during EP3" in change.describe()
        assert abs(change.t - 600 * 0.02) <= 40 * 0.02


def test_a_slip_in_the_first_second_of_contact_is_placed_where_it_happened():
    # 30 samples (0.6 s) into EP1: the data before it are short, all that follows judges it
    slip = make_T(exp_so3([0.0, 0.0, 2e-4]), [1e-4, -5e-5, 0.0])
    for seed in range(3):
        change = _biased_run(slip=slip, slip_at=30, seed=seed)
        assert change.found and change.phase_before == change.phase_after == "ep1"
        assert abs(change.t - 30 * 0.02) <= 10 * 0.02  # within a quarter of a block


def test_a_slips_own_misfit_is_not_counted_as_noise():
    # the residual level is taken with the change removed: four times the step, some sixteen
    # times the statistic (left in, the step's misfit made the level grow with it)
    def d2(size):
        slip = make_T(exp_so3([0.0, 0.0, 2e-4]), [size, -size / 2, 0.0])
        return _biased_run(slip=slip, slip_at=1000, seed=0).statistic

    assert d2(4e-4) > 8 * d2(1e-4)


class _Captured:
    """A synthetic run's capture and the batch over it, started where the primitives would
    have left the online estimate (the truth here: only the batch is under test)."""

    def __init__(self, capture: Capture, pp) -> None:
        self.capture, self.pp = capture, pp

    def refine(self, kinematics, obj, quality):
        return solve_capture(self.capture, R_TRUE.copy(), R_TRUE_ES.copy(), self.pp.estimators,
                             kinematics, obj, quality)

    def dataset(self, finished=()):
        return self.capture.dataset(finished)


def _estimator(noise, seed=0, slip=None, slip_at=None):
    """A capture of a synthetic run, with the batch that solves it."""
    sp = load_sensor("myrmex16")
    pp = load_procedure("default", ["object.tip_radius_m=0", "object.tip_radius_std_m=0"])
    capture = Capture(sp)
    p_e, R_e, c, ph, t = sphere_contacts(R_TRUE, R_TRUE_ES, TIP, n=1500, seed=seed, noise=noise,
                                         slip_at=slip_at, slip=slip)
    depth = -c[:, 2]
    for i in range(len(c)):
        if i == 0 or ph[i] != ph[i - 1]:
            capture.begin(ph[i])
        f = depth[i] / sp.compliance_m_per_n
        capture.observe(t[i], make_T(R_e[i], p_e[i]),
                        Contact(True, f / sp.newton_per_unit, f, c[i, 0], c[i, 1], 9, 100.0))
    return _Captured(capture, pp), pp


def test_residual_above_the_noise_models_prediction_is_a_warning():
    quiet, pp = _estimator(noise=2e-5)
    res = quiet.refine(None, pp.object, pp.quality)
    assert res.rms_m < res.expected_rms_m and not any("residual" in w for w in res.warnings)
    loud, pp = _estimator(noise=6e-4)
    res = loud.refine(None, pp.object, pp.quality)
    assert res.rms_m > 2 * res.expected_rms_m
    assert any("batch residual" in w and "grasp" in w for w in res.warnings)


def test_a_grasp_change_the_later_data_cannot_pin_is_refused():
    slip = make_T(np.eye(3), [0.0004, 0.0002, 0.0])
    est, pp = _estimator(noise=2e-5, slip=slip, slip_at=1000)  # after the rolls: slides only
    res = est.refine(None, pp.object, pp.quality)
    assert res.refusal and "moved in its grasp" in res.refusal and "EP2" in res.refusal
    with pytest.raises(RefusedFrame, match="grip it firmly"):
        check_frame(est.dataset(RUN), res, pp.quality)


def test_a_grasp_change_before_the_rolls_uses_the_later_data_and_warns():
    slip = make_T(np.eye(3), [0.0004, 0.0002, 0.0])
    est, pp = _estimator(noise=2e-5, slip=slip, slip_at=250)  # during EP1: rolls come after
    res = est.refine(None, pp.object, pp.quality)
    assert res.refusal is None and res.used_from_t is not None
    assert "moved in its grasp" in res.warnings[0] and "only the data after" in res.warnings[0]
    # the frame is the grasp after the change
    after = make_T(R_TRUE, R_TRUE_ES) @ slip
    assert np.linalg.norm(res.r_es - after[:3, 3]) < 5e-5
    check_frame(est.dataset(RUN), res, pp.quality)  # it passes the gate


# ----------------------------------------------------------------------------- the gate

def _events(*items):
    return [SessionEvent(t, kind, text, {}) for t, kind, text in items]


RUN = ("teach_in", "settle", "ep1", "ep3", "ep2", "retreat")  # a run's finished phases
FULL = [(1.0, "phase_start", "teach_in"), (2.0, "phase_end", "teach_in"),
        (2.0, "phase_start", "ep1"), (5.0, "phase_end", "ep1"),
        (5.0, "phase_start", "ep3"), (35.0, "phase_end", "ep3"),
        (35.0, "phase_start", "ep2"), (50.0, "phase_end", "ep2"),
        (50.0, "phase_start", "retreat"), (51.0, "phase_end", "retreat")]


def test_session_end_normal_only_when_every_phase_and_the_retreat_finished():
    assert session_end(_events(*FULL)).normal
    cut = session_end(_events(*FULL[:5]), t_start=1.0)
    assert not cut.normal and "during EP3" in cut.problem and "EP2" in cut.problem
    assert "after EP3 before EP2" in session_end(_events(*FULL[:6])).problem
    with pytest.raises(RefusedFrame, match="calibrate again"):
        check_session(cut)
    stopped = session_end(_events(*FULL[:3], (2.8, "fault", "interrupted (Ctrl-C)"), *FULL[3:]),
                          t_start=1.0)
    assert not stopped.normal and "safe stop at t = 1.8 s during EP1" in stopped.problem
    assert "Ctrl-C" in stopped.problem


def test_frame_gate_refuses_missing_primitives_and_too_wide_covariance():
    p_e, R_e, c, ph, t = sphere_contacts(R_TRUE, R_TRUE_ES, TIP, noise=1e-5)
    capture = ContactSamples(t, p_e, R_e, c, ph, finished=RUN)
    res = refine(R_TRUE, R_TRUE_ES, p_e, R_e, c, phases=ph)
    q = QualityParams()
    check_frame(capture, res, q)
    cut = ContactSamples(t, p_e, R_e, c, ph, finished=("teach_in", "ep1", "ep3"))
    with pytest.raises(RefusedFrame, match="did not finish EP2"):
        check_frame(cut, res, q)
    res.covariance[1, 1] = (2 * q.max_std_translation_m) ** 2
    with pytest.raises(RefusedFrame, match="too uncertain: translation 1-sigma 1.000 mm"):
        check_frame(capture, res, q)
    res.covariance[1, 1] = 0.0
    res.covariance[5, 5] = (2 * q.max_std_rotation_rad) ** 2
    with pytest.raises(RefusedFrame, match="rotation 1-sigma"):
        check_frame(capture, res, q)


def test_a_verify_recording_is_not_a_calibration():
    with pytest.raises(InputError, match="tactcal verify"):
        check_calibration_recording({"command": ["tactcal", "verify", "t.yaml"]}, "v.mcap")
    check_calibration_recording({"command": ["tactcal", "calibrate", "--sim"]}, "c.mcap")


def test_kinematic_uncertainty_off_without_figures():
    ku = KinematicUncertainty(ArmModel(load_robot("lwr4plus")), KinematicAccuracy())
    assert not ku.active
    assert ObjectParams().tip_radius_std_m >= 0.0


def test_coverage_counts_flagged_runs_and_frames_within_their_sigma():
    from tactcal.result.coverage import covered, summarize

    def row(verdict, d_t, d_r, mm=0.1, slip=0.0):
        return {"verdict": verdict, "mahalanobis_translation": d_t, "mahalanobis_rotation": d_r,
                "translation_mm": mm, "rotation_deg": 0.01, "slip_m": slip}

    rows = [row("frame", 1.0, 2.0), row("frame", 3.5, 1.0, mm=0.7), row("warned", 9.0, 9.0),
            row("refused", 9.0, 9.0, slip=3e-4), row("frame", 1.0, 1.0, slip=2.5e-4),
            row("stopped", float("nan"), float("nan"))]
    assert [covered(r) for r in rows] == [True, False, True, True, True, True]
    s = summarize(rows)
    assert s["coverage"] == pytest.approx(5 / 6)
    assert s["slips_to_flag"] == 2 and s["slips_flagged"] == 1  # the framed slip was missed
    assert s["frames"] == 3 and s["frames_within_goal"] == 2
    assert s["flagged"] == 3 and s["within_sigma"] == 2


def test_a_refusal_is_judged_by_whether_it_names_a_drawn_cause():
    from tactcal.result.coverage import drawn_cause, drawn_causes, names_cause, summarize

    def world(**h):
        return {"harsh": {"slip": {"applied_m": 0.0}, "taxels": {"dead": [], "hot": []}, **h}}

    slip_and_pitch = world(slip={"applied_m": 3e-4}, pitch_rel_error=0.02)
    assert drawn_cause(slip_and_pitch) == "slip"  # the slip first: re-gripping is the fix
    assert drawn_cause(world(mirror="rows", slip={"applied_m": 5e-4})) == "mirror"
    assert drawn_cause(world(pitch_rel_error=-0.02)) == "pitch"
    assert drawn_causes(world(pitch_rel_error=0.02, sensor_delay_s=0.02)) == ["delay", "pitch"]
    assert drawn_cause(world(sensor_delay_s=0.02)) == "delay"
    assert drawn_cause(world(sensor_delay_s=0.005, pitch_rel_error=0.005)) == ""
    # late by the drawn delay and the transfer no clock shows: 14.6 + 1.9 ms rings the servo
    assert drawn_cause(world(sensor_delay_s=0.0146, latency_base_s=0.0019)) == "delay"
    assert drawn_cause({"noise": "realistic"}) == ""

    def row(verdict, w, why="", warnings=(), d=1.0):
        return {"verdict": verdict, "world": w, "why": why, "warnings": list(warnings),
                "mahalanobis_translation": d, "mahalanobis_rotation": d, "translation_mm": 0.1,
                "rotation_deg": 0.01}

    rows = [row("refused", slip_and_pitch, why="the taxel pitch looks 2 % off"),
            row("refused", world(pitch_rel_error=0.03), why="the tool moved in its grasp"),
            row("warned", world(pitch_rel_error=0.03), warnings=["taxel pitch 3 % off"], d=5.0),
            row("warned", world(sensor_delay_s=0.02), warnings=["(0, 1) looks dead"]),
            row("frame", world(mirror="cols"), d=9.0)]
    # the pitch refused as a slip is not named; a warned frame within its sigma needs no name
    assert [names_cause(r) for r in rows] == [True, False, True, None, None]
    s = summarize(rows)
    assert s["causes_to_name"] == 3 and s["causes_named"] == 2


def test_delay_sensitivity_is_the_contact_points_velocity_and_zero_across_gaps():
    from tactcal.estimators.batch import _delay_sensitivity

    n = 50
    t = np.arange(n) * 0.004
    t[25:] += 1.0  # another phase after a gap
    v = np.array([0.01, -0.02, 0.0])
    w = np.array([0.0, 0.0, 0.3])  # turning about z at 0.3 rad/s too
    p_e = t[:, None] * v
    R_e = np.array([exp_so3(w * ti) for ti in t])
    x_e = np.tile([0.02, 0.0, 0.1], (n, 1))
    G = _delay_sensitivity((p_e, R_e, t), np.arange(n), x_e)
    expect = v + np.cross(w, np.einsum("nij,nj->ni", R_e, x_e))
    inside = [i for i in range(1, n - 1) if i not in (24, 25)]
    assert np.allclose(G[inside], expect[inside], atol=1e-6)
    assert np.allclose(G[[24, 25]], 0.0)


def test_a_change_placed_before_a_late_slip_is_refused_by_the_delays_either_side():
    # seed 28's 0.95 mm step comes at 16.2 s, too late in EP3 for a candidate with three blocks
    # after it: the test places a change 4.5 s early, and the frame from the data after it
    # would fit 21 ms of delay, those before it 0 ms (the world draws none)
    from conftest import simulate

    from tactcal.errors import RefusedFrame

    with pytest.raises(RefusedFrame, match=r"moved in its grasp .*the data after it fit the "
                                           r"sensor's delay as .* ms and those before as"):
        simulate(28, "harsh:slip")
