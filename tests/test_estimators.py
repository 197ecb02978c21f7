"""Each estimator on synthetic data with a known answer."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tactcal.estimators.angle import estimate_alpha, principal_axis, quadrant_angle
from tactcal.estimators.batch import refine
from tactcal.estimators.normal import NormalEstimator
from tactcal.estimators.translation import TranslationEstimator, regressor_target
from tactcal.frames import Rz, exp_so3, rotation_angle, skew


def ep1_trajectory(alpha: float, n: int = 200, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """Contact points when the pad slides along x' of a frame turned by -alpha from s."""
    rng = np.random.default_rng(seed)
    x_prime_in_s = Rz(alpha).T @ np.array([1.0, 0.0, 0.0])
    s = np.linspace(0, 0.03, n)
    pts = np.array([0.004, -0.003]) - np.outer(s, x_prime_in_s[:2])
    return pts + rng.normal(0, noise, pts.shape)


@pytest.mark.parametrize("alpha", [0.3, 2.0, -2.5, -0.7, 0.0, np.pi / 2, -np.pi / 2, 3.1])
def test_quadrant_rule_all_quadrants(alpha):
    est, linearity, travel = estimate_alpha(ep1_trajectory(alpha))
    assert abs(np.angle(np.exp(1j * (est - alpha)))) < 1e-9
    assert linearity > 0.999 and travel == pytest.approx(0.03, rel=1e-6)


@given(st.floats(-np.pi + 1e-3, np.pi - 1e-3))
def test_quadrant_rule_matches_atan2(alpha):
    d = np.array([-np.cos(alpha), np.sin(alpha)])  # contact direction for this alpha
    if abs(d[0]) > 1e-9:
        assert quadrant_angle(d[1] / d[0], d[0]) == pytest.approx(np.arctan2(d[1], -d[0]), abs=1e-9)


def test_alpha_with_noise_in_each_quadrant():
    for alpha in (0.8, 2.3, -2.3, -0.8):
        est, _, _ = estimate_alpha(ep1_trajectory(alpha, noise=0.0003, seed=1))
        assert abs(np.angle(np.exp(1j * (est - alpha)))) < 0.03


def test_principal_axis_orientation_follows_travel():
    pts = np.column_stack([np.linspace(1, 0, 50), np.zeros(50)])
    axis, _ = principal_axis(pts)
    assert axis[0] == pytest.approx(-1.0)


def test_normal_estimator_converges_to_plane_normal():
    rng = np.random.default_rng(2)
    n_true = np.array([0.2, -0.3, 0.93])
    n_true /= np.linalg.norm(n_true)
    basis = np.linalg.svd(np.outer(n_true, n_true))[0][:, 1:]  # two in-plane directions
    est = NormalEstimator(n_true + np.array([0.3, 0.2, 0.0]), gamma=2.0, beta=0.99)
    for k in range(3000):
        phase = (k // 300) % 4  # square-like: four directions in turn
        d = basis @ [[1, 0], [0, 1], [-1, 0], [0, -1]][phase]
        est.update(0.02 * d + rng.normal(0, 1e-5, 3))
    assert np.arccos(min(1.0, abs(est.n @ n_true))) < 0.01


def test_translation_estimator_sign_and_convergence():
    """Synthetic EP3: rolls about x, y, z with the exact regressor; r must converge."""
    r_true = np.array([0.05, -0.12, 0.2])
    e_R_s = exp_so3([0.3, -0.2, 1.0])
    est = TranslationEstimator(np.zeros(3), gamma=1.5, beta=0.9)
    rng = np.random.default_rng(3)
    for k in range(600):
        axis = np.eye(3)[(k // 200)]
        w = 0.15 * np.sin(2 * np.pi * k / 50) * axis
        c = rng.uniform(-0.01, 0.01, 3) * [1, 1, 0]
        v_e = rng.normal(0, 0.01, 3)
        # the constraint: 0 = v_e + w x (r + R c) + R c_dot  ->  c_dot
        c_dot = -e_R_s.T @ (v_e + np.cross(w, r_true + e_R_s @ c))
        y = regressor_target(e_R_s, c, c_dot, v_e, w)
        assert np.allclose(skew(w) @ r_true, y)
        est.update(w, y)
    assert np.linalg.norm(est.r - r_true) < 1e-4


def test_translation_with_printed_eq14_sign_diverges():
    """The printed '+' of Eq. 14 does not converge: the sign we derived is the right one."""
    r_true = np.array([0.05, -0.12, 0.2])
    L, b, r = np.zeros((3, 3)), np.zeros(3), np.zeros(3)
    for k in range(600):
        w = 0.15 * np.sin(2 * np.pi * k / 50) * np.eye(3)[k // 200]
        W = skew(w)
        L = 0.9 * L - W @ W
        b = 0.9 * b + W @ (W @ r_true)  # printed sign
        r = r - 1.5 * (L @ r - b)
    assert np.linalg.norm(r - r_true) > 0.1


def synthetic_contacts(e_R_s, r_es, tip, n=600, seed=0, noise=0.0):
    rng = np.random.default_rng(seed)
    p_e, R_e, c = [], [], []
    for _ in range(n):
        Re = exp_so3(rng.normal(0, 0.1, 3)) @ exp_so3([2.0, 0.3, -0.4])
        cc = np.array([*rng.uniform(-0.03, 0.03, 2), -0.0003])
        pe = tip - Re @ (r_es + e_R_s @ cc)
        p_e.append(pe)
        R_e.append(Re)
        c.append(cc + np.append(rng.normal(0, noise, 2), 0.0))
    return np.array(p_e), np.array(R_e), np.array(c)


def test_batch_recovers_exact_transform():
    R_true, r_true, tip = exp_so3([0.4, -1.2, 2.0]), np.array([0.1, 0.05, 0.18]), np.array([0.6, 0.1, 0.3])
    p_e, R_e, c = synthetic_contacts(R_true, r_true, tip)
    res = refine(exp_so3([0.05, 0.0, -0.04]) @ R_true, r_true + [0.01, -0.02, 0.015], p_e, R_e, c)
    assert np.linalg.norm(res.r_es - r_true) < 1e-9
    assert rotation_angle(res.e_R_s, R_true) < 1e-9
    assert np.linalg.norm(res.tip_world - tip) < 1e-9
    assert res.rms_m < 1e-9


def test_batch_covariance_matches_scatter():
    R_true, r_true, tip = exp_so3([0.4, -1.2, 2.0]), np.array([0.1, 0.05, 0.18]), np.array([0.6, 0.1, 0.3])
    errs = []
    for seed in range(8):
        p_e, R_e, c = synthetic_contacts(R_true, r_true, tip, seed=seed, noise=0.0002)
        res = refine(R_true, r_true, p_e, R_e, c)
        errs.append(res.r_es - r_true)
    std_emp = np.std(errs, axis=0)
    std_cov = np.sqrt(np.diag(res.covariance)[:3])
    assert np.all(std_emp < 4 * std_cov) and np.all(std_emp > std_cov / 4)


def test_batch_warns_on_translation_only_data():
    """Slides alone (no rotation) cannot separate r_es from the tip: a warning says so."""
    R_true, r_true, tip = exp_so3([0.4, -1.2, 2.0]), np.array([0.1, 0.05, 0.18]), np.zeros(3)
    Re = exp_so3([2.0, 0.3, -0.4])
    cs = np.column_stack([np.random.default_rng(0).uniform(-0.03, 0.03, (200, 2)), np.zeros(200)])
    p_e = np.array([tip - Re @ (r_true + R_true @ cc) for cc in cs])
    res = refine(R_true, r_true, p_e, np.repeat(Re[None], 200, axis=0), cs)
    assert res.warnings and "weak excitation" in res.warnings[0]
