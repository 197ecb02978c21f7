"""The compiled velocity filters against the plain NumPy formulas they implement."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import medfilt
from scipy.spatial.transform import Rotation

from tactcal.estimators.signals import contact_velocity, flange_velocity


def _slope(t, x):
    tc = t - t.mean()
    return (tc @ (x - x.mean(axis=0))) / (tc @ tc)


@pytest.mark.parametrize("half", [1, 4, 10])
def test_flange_velocity_of_a_screw_motion(half):
    rng = np.random.default_rng(half)
    t = np.cumsum(rng.uniform(0.003, 0.005, 60))
    w_body = np.array([0.3, -0.2, 0.5])  # rad/s, flange frame
    v_world = np.array([0.02, -0.01, 0.005])
    R0 = Rotation.from_rotvec([0.4, 1.0, -0.3])
    R = (R0 * Rotation.from_rotvec(np.outer(t, w_body))).as_matrix()
    p = 0.1 + np.outer(t, v_world) + rng.normal(0, 1e-7, (60, 3))
    m = 30
    v_e, w_e = flange_velocity(t, p, R, m, half)
    sl = slice(m - half, m + half + 1)
    assert np.allclose(v_e, R[m].T @ _slope(t[sl], p[sl]), atol=1e-12)
    assert np.allclose(w_e, w_body, atol=1e-9)  # a constant body rate: exact up to rounding
    assert np.allclose(v_e, R[m].T @ v_world, atol=2e-4)


@pytest.mark.parametrize("window,half", [(1, 3), (5, 3), (6, 2), (9, 8)])
def test_contact_velocity_is_median_then_slope(window, half):
    rng = np.random.default_rng(window)
    t = np.arange(80) * 0.004
    c = np.stack([0.01 + 0.02 * t, -0.03 * t], 1) + rng.normal(0, 1e-5, (80, 2))
    c[rng.integers(0, 80, 6)] += 0.005  # outliers the median takes out
    m = 40
    got_c, got_dot = contact_velocity(t, c, m, window, half)
    w = window if window % 2 else window + 1
    filt = np.stack([medfilt(c[:, d], w) for d in range(2)], 1)
    sl = slice(m - half, m + half + 1)
    assert np.array_equal(got_c, filt[m])
    assert np.allclose(got_dot, _slope(t[sl], filt[sl]), rtol=1e-9, atol=1e-12)


def test_windows_past_the_samples_are_refused():
    t, x = np.arange(10.0), np.zeros((10, 2))
    with pytest.raises(IndexError):
        contact_velocity(t, x, 8, 5, 2)
    with pytest.raises(IndexError):
        flange_velocity(t, np.zeros((10, 3)), np.tile(np.eye(3), (10, 1, 1)), 1, 2)
