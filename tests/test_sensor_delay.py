"""Temporal calibration: the sensor's delay behind the robot's clock, fitted with the frame.

A frame stamped t that shows the pad as it was at t - d (a firmware moving average, a serial
link's buffering: no clock shows it) pairs each contact with the wrong flange pose; around
EP2's square that reads as a rotation about the pad's normal. The batch fit estimates d with
the frame, gives it a 1-sigma, refuses one beyond the sensor profile's bound, and the YAML
carries it for later runs on the cell.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import pose_errors, simulate

from tactcal.devices import TactileFrame
from tactcal.errors import RefusedFrame
from tactcal.estimators.batch import poses_at, refine
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.estimators.solve import solve_capture
from tactcal.frames import exp_so3, make_T
from tactcal.kinematics import ArmModel
from tactcal.perception.pairing import PosePairing
from tactcal.result.gate import check_frame
from tactcal.result.toolframe import ToolFrame, ToolFrameError, from_dict


@pytest.fixture(scope="module")
def delayed():
    """Seed 1 of the harsh world with only its sensor delay (19 ms): result and world."""
    return simulate(1, "harsh:delay")


def test_the_fitted_delay_is_the_drawn_one_and_the_frame_is_within_its_sigma(delayed):
    result, world = delayed
    true = world.harsh.sensor_delay_s
    assert true > 0.015  # the seed draws a delay an unfitted pairing turns into 0.6 deg
    f = result.frame
    assert f.sensor_delay_std_s is not None and 0 < f.sensor_delay_std_s < 0.002
    assert abs(f.sensor_delay_s - true) < 0.002
    assert abs(f.sensor_delay_s - true) < 4 * f.sensor_delay_std_s
    d_t, d_r = pose_errors(f.T, world.e_T_s)
    std = np.sqrt(np.diag(f.covariance))
    assert d_t < 3.37 * np.linalg.norm(std[:3]) and d_r < 3.37 * np.linalg.norm(std[3:])
    assert np.degrees(d_r) < 0.06 and not result.warnings


def test_the_yaml_carries_the_delay_and_reads_it_back(delayed):
    f = delayed[0].frame
    d = f.to_dict()
    assert d["sensor_delay_s"] == f.sensor_delay_s and d["sensor_delay_std_s"] > 0
    back = from_dict(d)
    assert back.sensor_delay_s == f.sensor_delay_s
    assert back.sensor_delay_std_s == f.sensor_delay_std_s


def test_a_delay_beyond_the_profiles_bound_is_refused_with_its_figure(delayed, profiles):
    result, _ = delayed
    rp, sp, pp = profiles
    est, capture = result.estimator, result.capture
    capture.sensor = sp.model_copy(update={"max_sensor_delay_s": 0.01})
    batch = solve_capture(capture, est.e_R_s, est.r_es, pp.estimators,
                          KinematicUncertainty(ArmModel(rp), rp.kinematic_accuracy), pp.object,
                          pp.quality)
    with pytest.raises(RefusedFrame, match=r"lag the robot's clock by 1\d\.\d \+- 0\.\d ms, "
                                           r"more than the 10 ms"):
        check_frame(capture.dataset(("teach_in", "ep1", "ep3", "ep2", "retreat")), batch,
                    pp.quality)


def test_a_clean_world_fits_no_delay():
    result, _ = simulate(2)
    f = result.frame
    assert abs(f.sensor_delay_s) < 3 * f.sensor_delay_std_s + 2e-4


def test_the_fit_recovers_a_delay_from_a_synthetic_square_and_rolls():
    """No simulator: a flange sliding a square (with a turn) and rolling about the contact,
    the contacts computed exactly and then delayed by 12 ms."""
    rng = np.random.default_rng(0)
    e_R_s = exp_so3([0.3, -0.2, 0.5])
    r_es = np.array([0.01, -0.02, 0.12])
    tip = np.array([0.5, 0.1, 0.3])
    dt, delay = 0.004, 0.012
    t = np.arange(0.0, 24.0, dt)
    # the contact's path on the pad: a 30 mm square at 25 mm/s, then rolls on the centre
    corners = np.array([[-15, -15], [15, -15], [15, 15], [-15, 15], [-15, -15]]) * 1e-3
    side = 30e-3 / 25e-3
    u = (t % (4 * side)) / side
    k = np.minimum(u.astype(int), 3)
    xy = corners[k] + (u - k)[:, None] * (corners[k + 1] - corners[k])
    roll = np.where(t > 12.0, 0.15 * np.sin(2 * np.pi * (t - 12.0) / 4.0), 0.0)
    xy[t > 12.0] = 0.0
    c = np.column_stack([xy, np.full(len(t), -3e-4)])
    axis = np.array([1.0, 0.5, 0.0]) / np.sqrt(1.25)
    R_e = np.empty((len(t), 3, 3))
    p_e = np.empty((len(t), 3))
    for i in range(len(t)):
        R_e[i] = exp_so3(axis * roll[i] + np.array([0, 0, 0.1 * np.sin(t[i] / 3.0)]))
        p_e[i] = tip - R_e[i] @ (r_es + e_R_s @ c[i])
    # the sensor shows the contact of 12 ms before its stamp
    c_seen = np.array([np.interp(t - delay, t, c[:, j]) for j in range(3)]).T
    c_seen[:, :2] += rng.normal(0, 2e-5, (len(t), 2))
    keep = t > 0.1
    res = refine(e_R_s @ exp_so3([0.0, 0.0, 0.01]), r_es + 1e-3, p_e[keep], R_e[keep],
                 c_seen[keep], t=t[keep], fit_delay=True)
    assert res.sensor_delay_s == pytest.approx(delay, abs=3e-4)
    assert res.sensor_delay_std_s < 1e-3
    e_t, e_r = pose_errors(make_T(res.e_R_s, res.r_es), make_T(e_R_s, r_es))
    assert e_t < 5e-5 and np.degrees(e_r) < 0.01
    without = refine(e_R_s, r_es, p_e[keep], R_e[keep], c_seen[keep], t=t[keep])
    assert pose_errors(make_T(without.e_R_s, without.r_es), make_T(e_R_s, r_es))[1] > 3 * e_r


def test_poses_at_interpolates_between_samples():
    t = np.arange(10) * 0.004
    p = np.column_stack([t * 0.02, np.zeros(10), np.zeros(10)])
    R = np.array([exp_so3([0.0, 0.0, 0.5 * ti]) for ti in t])
    P, Rm = poses_at(p, R, t, 0.006)
    assert P[5, 0] == pytest.approx((t[5] - 0.006) * 0.02)
    assert np.allclose(Rm[5], exp_so3([0.0, 0.0, 0.5 * (t[5] - 0.006)]))
    assert P[0, 0] == pytest.approx(-0.006 * 0.02)  # before the first: along the rate


def test_later_runs_pair_frames_with_the_cells_delay():
    pairing = PosePairing(sensor_delay_s=0.008)
    for k in range(20):
        pairing.add(k * 0.004, make_T(np.eye(3), [k * 1e-3, 0.0, 0.0]))
    raw = np.zeros((16, 16), np.uint16)
    frame = TactileFrame(19 * 0.004, 19 * 0.004, 0, raw, raw.astype(np.float32))
    t, pose = pairing.pair(frame)
    assert t == pytest.approx(17 * 0.004) and pose[0, 3] == pytest.approx(17e-3)


@pytest.mark.parametrize("bad, match", [
    ({"sensor_delay_s": 0.01}, "both sensor_delay_s and sensor_delay_std_s"),
    ({"sensor_delay_s": "0.01", "sensor_delay_std_s": 0.001}, "finite number"),
    ({"sensor_delay_s": 0.5, "sensor_delay_std_s": 0.001}, "not plausible"),
    ({"sensor_delay_s": 0.01, "sensor_delay_std_s": -0.001}, "within 0-0.2 s"),
])
def test_a_bad_delay_in_a_tool_frame_is_refused_in_one_line(bad, match):
    d = ToolFrame(T=make_T(np.eye(3), [0.0, 0.0, 0.1]), parent_frame="flange").to_dict()
    assert "sensor_delay_s" not in d  # a frame without a fitted delay says nothing of one
    d.update(bad)
    with pytest.raises(ToolFrameError, match=match):
        from_dict(d, "t.yaml")


# ----------------------------------------------------------------------- the taxel pitch


def _square_and_rolls(pitch_rel_error: float, delay: float = 0.012, spot=(0.01, 0.005)):
    """A flange sliding a 30 mm square (with a turn) then rolling about a contact off the pad's
    centre; the contacts computed exactly, delayed, and read on a grid whose real pitch is the
    profile's times ``1 + pitch_rel_error``. (p_e, R_e, c_seen, t, e_R_s, r_es)."""
    rng = np.random.default_rng(0)
    e_R_s = exp_so3([0.3, -0.2, 0.5])
    r_es = np.array([0.01, -0.02, 0.12])
    tip = np.array([0.5, 0.1, 0.3])
    t = np.arange(0.0, 24.0, 0.004)
    corners = np.array([[-15, -15], [15, -15], [15, 15], [-15, 15], [-15, -15]]) * 1e-3
    side = 30e-3 / 25e-3
    u = (t % (4 * side)) / side
    k = np.minimum(u.astype(int), 3)
    xy = corners[k] + (u - k)[:, None] * (corners[k + 1] - corners[k])
    roll = np.where(t > 12.0, 0.15 * np.sin(2 * np.pi * (t - 12.0) / 4.0), 0.0)
    xy[t > 12.0] = spot
    c = np.column_stack([xy, np.full(len(t), -3e-4)])
    axis = np.array([1.0, 0.5, 0.0]) / np.sqrt(1.25)
    R_e = np.array([exp_so3(axis * roll[i] + np.array([0, 0, 0.1 * np.sin(t[i] / 3.0)]))
                    for i in range(len(t))])
    p_e = tip - np.einsum("nij,nj->ni", R_e, r_es + c @ e_R_s.T)
    c_seen = np.array([np.interp(t - delay, t, c[:, j]) for j in range(3)]).T
    c_seen[:, :2] /= 1.0 + pitch_rel_error  # a larger grid: every contact nearer the centre
    c_seen[:, :2] += rng.normal(0, 2e-5, (len(t), 2))
    keep = t > 0.1
    return p_e[keep], R_e[keep], c_seen[keep], t[keep], e_R_s, r_es


def test_the_fit_estimates_the_taxel_pitch_from_the_slides():
    p_e, R_e, c, t, e_R_s, r_es = _square_and_rolls(0.025)
    res = refine(e_R_s @ exp_so3([0.0, 0.0, 0.01]), r_es + 1e-3, p_e, R_e, c, t=t,
                 fit_delay=True)
    assert res.pitch_scale == pytest.approx(0.025, abs=2e-4) and res.pitch_scale_std < 2e-4
    assert res.sensor_delay_s == pytest.approx(0.012, abs=3e-4)
    e_t, e_r = pose_errors(make_T(res.e_R_s, res.r_es), make_T(e_R_s, r_es))
    assert e_t < 5e-5 and np.degrees(e_r) < 0.01
    # the rolls' spot sits 11 mm off the centre: an unfitted pitch moves the frame by 2.5 % of it
    clean = refine(e_R_s, r_es, p_e, R_e, _square_and_rolls(0.0)[2], t=t, fit_delay=True)
    assert abs(clean.pitch_scale) < 3 * clean.pitch_scale_std + 1e-4


def test_a_pitch_off_the_profile_is_fitted_and_said():
    result, world = simulate(2, "harsh:pitch")  # the real pitch 2.5 % under the profile's
    true = world.harsh.pitch_rel_error
    assert true < -0.02
    b = result.batch
    assert abs(b.pitch_scale - true) < max(0.002, 4 * b.pitch_scale_std)
    d_t, d_r = pose_errors(result.frame.T, world.e_T_s)
    assert d_t < 2e-4 and np.degrees(d_r) < 0.05
    said = [w for w in result.warnings if "taxel pitch looks" in w]
    assert len(said) == 1 and "-2." in said[0] and "set pitch_m" in said[0], result.warnings


@pytest.mark.parametrize("run", ["verify", "track-edge"])
def test_verify_and_track_edge_pair_their_frames_with_the_calibrated_delay(profiles, run):
    from tactcal.drivers.sim import robot_from_url, sensor_from_url
    from tactcal.registry import DeviceContext
    from tactcal.run.tracking import EdgeTracking
    from tactcal.run.verification import Verification
    from tactcal.sim.world import SimWorld

    rp, sp, pp = profiles
    ctx = DeviceContext(rp, sp, SimWorld(rp, sp, seed=0))
    frame = ToolFrame(T=make_T(np.eye(3), [0.0, 0.0, 0.1]), parent_frame="flange",
                      sensor_delay_s=0.0123, sensor_delay_std_s=0.0004)
    cls = Verification if run == "verify" else EdgeTracking
    r = cls(frame, robot_from_url("sim://", ctx), sensor_from_url("sim://", ctx), rp, sp, pp)
    assert r.observer._pairing.sensor_delay_s == 0.0123
