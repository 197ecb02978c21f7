"""Line features against images of known lines: orientation, offset, the curve fit, the filter."""

from __future__ import annotations

import numpy as np
import pytest

from tactcal.perception.line_features import NO_LINE, LineContact, LineExtractor, LineFilter
from tactcal.perception.tactile import taxel_centres
from tactcal.profile import load_sensor

SIGMA = 0.004  # the simulator's blob width
UNITS_PER_M = 40000.0  # a line carrying 1 N over 50 mm at 0.0005 N/unit


@pytest.fixture(scope="module")
def sensor():
    return load_sensor("myrmex16")


def _image(sensor, curve: np.ndarray) -> np.ndarray:
    """A line drawn as Gaussian elements along ``curve`` (N x 2, 0.5 mm apart), in taxel units."""
    x, y = taxel_centres(sensor)
    s2 = 2 * SIGMA**2
    img = np.zeros(x.shape)
    for p in curve:
        img += np.exp(-((x - p[0]) ** 2 + (y - p[1]) ** 2) / s2)
    return img * UNITS_PER_M * 0.0005 * sensor.pitch_m**2 / (np.pi * s2)


def _straight(angle: float, offset: float, half: float = 0.06) -> np.ndarray:
    d = np.array([np.cos(angle), np.sin(angle)])
    n = np.array([-np.sin(angle), np.cos(angle)])
    a = np.arange(-half, half, 0.0005)
    return offset * n + np.outer(a, d)


@pytest.mark.parametrize(("angle", "offset"), [(0.0, 0.0), (0.3, 0.004), (-0.6, -0.007),
                                               (1.2, 0.002), (np.pi / 2, -0.003)])
def test_a_straight_line_gives_its_angle_and_offset(sensor, angle, offset) -> None:
    line = LineExtractor(sensor)(_image(sensor, _straight(angle, offset)))
    assert line.found
    want = angle if angle <= np.pi / 2 else angle - np.pi
    assert line.angle == pytest.approx(want, abs=0.01)
    # 4 mm blobs on a 5 mm pitch alias a line's position by up to 0.21 mm (0.06 mm rms over
    # angles +-0.8 rad and offsets +-6 mm); centred and aligned, as the servo holds it, far less
    assert line.offset == pytest.approx(offset, abs=2.5e-4)
    assert np.linalg.norm(line.foot - offset * np.array([-np.sin(want), np.cos(want)])) < 2.5e-4
    assert line.elongation > 5


def test_the_same_line_drawn_the_other_way_round_is_the_same_line(sensor) -> None:
    a = LineExtractor(sensor)(_image(sensor, _straight(0.4, 0.003)))
    b = LineExtractor(sensor)(_image(sensor, _straight(0.4 + np.pi, -0.003)))
    assert b.angle == pytest.approx(a.angle, abs=1e-6)
    assert b.offset == pytest.approx(a.offset, abs=1e-7)


def test_a_curved_edge_is_fitted_under_the_centre_not_at_its_mean(sensor) -> None:
    """An arc of 12 cm radius through (0, 2 mm): its pressure mean lies some 3 mm inside it."""
    R, b0 = 0.12, 0.002
    t = np.arange(-0.5, 0.5, 0.0005 / R)
    arc = np.c_[R * np.sin(t), b0 + R * (1 - np.cos(t))]
    img = _image(sensor, arc)
    line = LineExtractor(sensor)(img)
    assert line.found
    assert line.offset == pytest.approx(b0, abs=1.5e-4)
    assert line.angle == pytest.approx(0.0, abs=0.02)  # the tangent under the centre
    assert line.curvature == pytest.approx(1 / R, rel=0.3)
    # the centroid, which moments alone would give, is far off the edge
    x, y = taxel_centres(sensor)
    assert float((img * y).sum() / img.sum()) - b0 > 0.002


def test_a_round_blob_or_nothing_is_no_line(sensor) -> None:
    ext = LineExtractor(sensor)
    assert ext(np.zeros((16, 16))) is NO_LINE
    point = _image(sensor, np.array([[0.001, -0.002]])) * 200  # one heavy element: a tip
    assert not ext(point).found


def test_the_extent_ahead_shrinks_as_the_edge_ends(sensor) -> None:
    a = np.arange(-0.05, 0.01, 0.0005)  # the edge ends 10 mm ahead of the centre
    line = LineExtractor(sensor)(_image(sensor, np.c_[a, np.zeros_like(a)]))
    assert line.found and line.lead < 0.02 and line.tail > 0.03


def test_filter_low_passes_and_keeps_the_angle_continuous() -> None:
    f = LineFilter(0.05)
    base = LineContact(True, 1.5, 0.002, 0.0, 0.03, 0.03, 10.0, 1.0, 20)
    assert f.update(base, 0.004) == base  # the first frame is taken as it is
    # the same line a little further round reads -1.55 rad (angles live in (-pi/2, pi/2])
    flipped = base._replace(angle=-1.55 + 0.0, offset=-0.002)
    out = f.update(flipped, 0.004)
    assert 1.5 < out.angle < 1.6 + 1e-9  # towards pi - 1.55 = 1.59, not through zero
    assert out.offset == pytest.approx(0.002, abs=1e-9)
    # a step in offset is followed with the time constant
    for _ in range(int(0.05 / 0.004)):
        out = f.update(base._replace(angle=out.angle, offset=0.004), 0.004)
    assert out.offset == pytest.approx(0.004 - 0.002 * np.exp(-1), abs=1e-4)
    assert not f.update(NO_LINE, 0.004).found
