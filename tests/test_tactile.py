"""Contact features (Eq. 1)."""

from __future__ import annotations

import numpy as np
import pytest

from tactcal.tactile import FeatureExtractor, taxel_centres, taxel_to_metres


def blob(profile, x, y, units=2000.0, sigma=0.004):
    X, Y = taxel_centres(profile)
    s2 = 2 * sigma**2
    return (units * profile.pitch_m**2 / (np.pi * s2)
            * np.exp(-((X - x) ** 2 + (Y - y) ** 2) / s2)).astype(np.float32)


def test_taxel_geometry(profiles):
    _, sp, _ = profiles
    X, Y = taxel_centres(sp)
    assert X[0, 0] == pytest.approx(-0.0375) and Y[15, 0] == pytest.approx(0.0375)
    assert np.allclose(taxel_to_metres(sp, 7.5, 7.5), 0.0)
    assert np.allclose(taxel_to_metres(sp, 3, 12.5), [-0.0225, 0.025])


@pytest.mark.parametrize("x,y", [(0.0, 0.0), (0.0123, -0.0041), (-0.021, 0.017), (0.0025, 0.0025)])
def test_centroid_is_accurate(profiles, x, y):
    _, sp, _ = profiles
    c = FeatureExtractor(sp)(blob(sp, x, y))
    assert c.found
    assert abs(c.x - x) < 2e-5 and abs(c.y - y) < 2e-5
    assert c.force_n == pytest.approx(2000 * sp.newton_per_unit, rel=0.02)


def test_no_contact_below_threshold(profiles):
    _, sp, _ = profiles
    fx = FeatureExtractor(sp)
    assert not fx(np.zeros((16, 16), np.float32)).found
    assert not fx(blob(sp, 0, 0, units=100.0)).found  # peak under the threshold


def test_strongest_blob_wins(profiles):
    _, sp, _ = profiles
    img = blob(sp, -0.02, -0.02, units=2000) + blob(sp, 0.02, 0.02, units=800)
    c = FeatureExtractor(sp)(img)
    assert abs(c.x + 0.02) < 1e-4 and abs(c.y + 0.02) < 1e-4
