"""The running information a primitive's stop rule reads (tactcal.estimators.information)."""

from __future__ import annotations

import numpy as np

from tactcal.estimators.batch import _jacobian, _marginal_info
from tactcal.estimators.information import InformationMonitor, plane_basis
from tactcal.frames import exp_so3


def _samples(n: int, seed: int = 0, roll_axes: str = "xyz"):
    rng = np.random.default_rng(seed)
    R_e = np.array([exp_so3(np.eye(3)["xyz".index(roll_axes[i % len(roll_axes)])]
                            * rng.uniform(-0.2, 0.2)) for i in range(n)])
    c = np.column_stack([rng.uniform(-0.03, 0.03, n), rng.uniform(-0.03, 0.03, n),
                         np.full(n, -3e-4)])
    return R_e, c


def test_the_information_is_the_batch_constraints_with_the_tip_marginalised():
    R_e, c = _samples(200)
    e_R_s = exp_so3(np.array([0.3, -0.2, 1.0]))
    sigma = 2e-4
    mon = InformationMonitor(correlation_s=0.5, correlation_m=0.005)
    for Re, ci in zip(R_e, c, strict=True):
        mon.add(Re, ci, e_R_s, sigma, spacing_s=1.0, spacing_m=0.0)  # each sample independent
    theta = np.concatenate([np.zeros(3), [0.1, 0.0, 0.05], np.zeros(3)])
    J = _jacobian(theta, e_R_s, np.zeros((200, 3)), R_e, c)
    expected = _marginal_info(J) / sigma**2
    assert np.allclose(mon.information(), expected, rtol=1e-9, atol=1e-6 * np.abs(expected).max())


def test_correlated_samples_count_once_per_correlation_time_or_pitch():
    R_e, c = _samples(100)
    full, half, slid = (InformationMonitor(0.5, 0.005) for _ in range(3))
    for Re, ci in zip(R_e, c, strict=True):
        full.add(Re, ci, np.eye(3), 1e-4, spacing_s=0.5, spacing_m=0.0)
        half.add(Re, ci, np.eye(3), 1e-4, spacing_s=0.25, spacing_m=0.0)
        slid.add(Re, ci, np.eye(3), 1e-4, spacing_s=0.25, spacing_m=0.005)  # one pitch on
    assert np.allclose(half.information(), full.information() / 2)
    assert np.allclose(slid.information(), full.information())


def test_a_roll_about_one_axis_pins_the_translation_across_it_only():
    R_e, c = _samples(300, roll_axes="x")
    c[:] = [0.0, 0.0, -3e-4]  # rolls hold the contact on one spot
    mon = InformationMonitor(0.5, 0.005)
    for Re, ci in zip(R_e, c, strict=True):
        mon.add(Re, ci, np.eye(3), 1e-4, spacing_s=0.5, spacing_m=0.0)
    across_x = mon.translation_std(np.array([1.0, 0.0, 0.0]))
    assert np.isfinite(across_x) and across_x < 1e-4
    assert mon.translation_std() > 100 * across_x  # along x the rolls say nothing
    assert mon.rotation_std() > 100 * across_x  # nor about the rotation: nothing slid


def test_plane_basis_is_orthonormal_and_perpendicular():
    for axis in (np.array([1.0, 0, 0]), np.array([0.3, -0.5, 0.8])):
        B = plane_basis(axis)
        assert np.allclose(B.T @ B, np.eye(2)) and np.allclose(axis @ B, 0.0)


def test_an_empty_monitor_knows_nothing():
    mon = InformationMonitor(0.5, 0.005)
    assert mon.translation_std() == float("inf") and mon.rotation_std() == float("inf")


def test_contacts_near_a_faulty_taxel_are_taken_out_as_the_batch_leaves_them_out():
    R_e, c = _samples(200, seed=3)
    every, clear = InformationMonitor(0.5, 0.005), InformationMonitor(0.5, 0.005)
    bad = np.array([[0.01, -0.01]])
    near = np.linalg.norm(c[:, :2] - bad, axis=1) <= 0.01
    assert 0 < near.sum() < 200
    for Re, ci, n in zip(R_e, c, near, strict=True):
        every.add(Re, ci, np.eye(3), 1e-4, spacing_s=0.5, spacing_m=0.0)
        if not n:
            clear.add(Re, ci, np.eye(3), 1e-4, spacing_s=0.5, spacing_m=0.0)
    assert np.allclose(every.information(bad, 0.01), clear.information())
    assert every.rotation_std(bad, 0.01) > every.rotation_std()


def test_both_worst_sigmas_come_from_one_sum_as_from_the_queries_one_by_one():
    R_e, c = _samples(120, seed=5)
    mon = InformationMonitor(0.5, 0.005)
    for Re, ci in zip(R_e, c, strict=True):
        mon.add(Re, ci, np.eye(3), 1e-4, spacing_s=0.5, spacing_m=0.0)
    bad = np.array([[0.0, 0.0]])
    assert mon.pinned(bad, 0.01) == (mon.translation_std(None, bad, 0.01),
                                     mon.rotation_std(bad, 0.01))
