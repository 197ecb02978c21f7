"""Contact features (Eq. 1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tactcal.devices import ControlMode
from tactcal.drivers.sim import SimRobot, SimSensor
from tactcal.errors import InputError
from tactcal.perception.tactile import (
    FeatureExtractor,
    load_from_reading,
    polarity_problem,
    pressure_of,
    reading_from_load,
    taxel_centres,
    taxel_to_metres,
)
from tactcal.run.procedure import Calibration
from tactcal.sim.world import SimWorld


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


def reference_features(sp, img):
    """Eq. 1 the plain way (scipy's labelling and dilation), for the compiled pass to match."""
    from scipy import ndimage

    mask = img > sp.contact_threshold
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    if n == 0:
        return None
    sums = ndimage.sum_labels(img.astype(np.float64), labels, index=np.arange(1, n + 1))
    region = labels == int(np.argmax(sums)) + 1
    if sp.region_growth:
        region = ndimage.binary_dilation(region, np.ones((3, 3), bool), sp.region_growth)
    X, Y = taxel_centres(sp)
    w = img[region].astype(np.float64)
    p = w.sum()
    return p, (w @ X[region]) / p, (w @ Y[region]) / p, int(region.sum()), w.max()


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.6), st.sampled_from([0, 1, 2]))
def test_compiled_features_match_the_reference(profiles, seed, density, growth):
    # integer-valued pressures: equal blob sums are exactly equal, so ties break alike; one
    # extractor over several frames: nothing of a frame may leak into the next
    _, sp, _ = profiles
    sp = sp.model_copy(update={"region_growth": growth, "min_contact_force_n": 0.0})
    rng = np.random.default_rng(seed)
    fx = FeatureExtractor(sp)
    for _ in range(4):
        img = np.where(rng.random((16, 16)) < density * rng.random(),
                       rng.integers(0, 4 * int(sp.contact_threshold) + 2, (16, 16)), 0)
        img = img.astype(np.float32)
        ref, c = reference_features(sp, img), fx(img)
        if ref is None:
            assert not c.found
            continue
        p, x, y, n, peak = ref
        assert c.found and c.n_taxels == n and c.peak == peak
        assert c.pressure == pytest.approx(p, rel=1e-12)
        assert c.x == pytest.approx(x, abs=1e-12) and c.y == pytest.approx(y, abs=1e-12)


def test_wrong_image_shape_is_refused(profiles):
    _, sp, _ = profiles
    with pytest.raises(ValueError, match="shape"):
        FeatureExtractor(sp)(np.zeros((8, 8), np.float32))


# --------------------------------------------------------------------------- polarity


def test_pressure_follows_the_profiles_reading_and_mirror_images_agree_bit_for_bit(profiles):
    _, sp, _ = profiles
    assert sp.reading == "falling"  # the module's public polarity (test_agni_public.py)
    rising = sp.model_copy(update={"reading": "rising"})
    rng = np.random.default_rng(3)
    load = rng.uniform(100, 300, (50, 16, 16))
    frames_up = reading_from_load(load, rising)
    frames_down = reading_from_load(load, sp)
    assert np.array_equal(frames_down.astype(int), 4095 - frames_up.astype(int))
    base_up = np.mean(load_from_reading(frames_up, rising, np.float64), axis=0).astype(np.float32)
    base_down = np.mean(load_from_reading(frames_down, sp, np.float64), axis=0).astype(np.float32)
    assert np.array_equal(base_up, base_down)
    pressed = load[0].copy()
    pressed[4, 9] += 700
    p_up = pressure_of(reading_from_load(pressed, rising), base_up, rising)
    p_down = pressure_of(reading_from_load(pressed, sp), base_down, sp)
    assert np.array_equal(p_up, p_down) and np.unravel_index(p_down.argmax(), p_down.shape) == (4, 9)
    assert p_down[4, 9] > 600 and p_down.dtype == np.float32


def test_a_pad_read_the_wrong_way_round_is_named_and_a_press_is_not(profiles):
    _, sp, _ = profiles
    rising = sp.model_copy(update={"reading": "rising"})
    unloaded = np.full((16, 16), 3945.0)  # a falling module, unloaded
    assert polarity_problem(unloaded, sp) is None
    assert polarity_problem(unloaded, rising) == (
        "the pad reads near full scale unloaded and presses lower it: set reading: falling in "
        "sensor profile 'myrmex16'")
    assert "set reading: rising" in polarity_problem(4095 - unloaded, sp)
    pressed = unloaded.copy()
    pressed[:6, :6] = 100.0  # a hand on a corner while it starts: a press, not the polarity
    assert polarity_problem(pressed, sp) is None


def test_calibrate_refuses_a_profile_read_the_wrong_way_round_before_the_arm_moves(profiles):
    rp, sp, pp = profiles
    world = SimWorld(rp, sp, seed=1, noise="realistic")  # the pad reads falling, as the module
    wrong = sp.model_copy(update={"reading": "rising"})
    cal = Calibration(SimRobot(world, rp, 0.004), SimSensor(world, wrong), rp, wrong, pp)
    with pytest.raises(InputError, match="^the pad reads near full scale unloaded and presses "
                                         "lower it: set reading: falling"):
        cal.run()
    assert world.mode is ControlMode.MONITOR and world.time == 0.0
