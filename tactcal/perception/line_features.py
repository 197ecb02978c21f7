"""Taxel image -> the contact line of an edge: orientation, offset, curvature, extent.

An edge pressed into the pad gives an elongated pressure region. Its image
moments (pressure-weighted, over the heaviest 8-connected region above the
threshold, grown like the point contact's region in :mod:`tactcal.perception.tactile`)
give the line's direction: the principal axis of the second central moments,
``theta = atan2(2 mu11, mu20 - mu02) / 2``. A curved edge's mean lies off the
edge by up to the sagitta of the arc on the pad (6 mm for a 12 cm radius over
80 mm), so the offset is not the centroid's: in line coordinates (``a`` along
the axis, ``b`` across it) a weighted fit ``b = b0 + b1 a + b2 a^2`` over the
taxels within ``fit_half_length_m`` of the pad's centre puts the edge at
``(a, b) = (0, b0)``, crossing under the pad's centre at the angle
``theta + atan(b1)``. That point, on the pad's surface, is the traced point.

A line has no sign: the direction is taken with a non-negative x component
(angles in (-pi/2, pi/2]); the filter keeps it continuous from frame to frame.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import ndimage

from tactcal.perception.tactile import taxel_centres
from tactcal.profile import SensorProfile

MIN_ELONGATION = 2.0  # ratio of the principal moments below which the region is no line
_EIGHT = np.ones((3, 3), bool)


class LineContact(NamedTuple):
    """The contact line of one frame (sensor frame, m, rad); ``found`` False without one."""

    found: bool
    angle: float  # the edge's direction under the pad's centre, from pad x, (-pi/2, pi/2]
    offset: float  # signed distance of the edge from the pad's centre along its left normal
    curvature: float  # 1/m, of the fitted curve at the foot (2 b2), sign towards the normal
    lead: float  # m of the region ahead of the foot along +direction
    tail: float  # m behind it (a positive number)
    elongation: float  # ratio of the principal second moments
    force_n: float
    n_taxels: int
    foot_x: float = float("nan")  # the point of the edge under the pad's centre (pad plane, m)
    foot_y: float = float("nan")

    @property
    def direction(self) -> np.ndarray:
        return np.array([np.cos(self.angle), np.sin(self.angle)])

    @property
    def normal(self) -> np.ndarray:
        return np.array([-np.sin(self.angle), np.cos(self.angle)])

    @property
    def foot(self) -> np.ndarray:
        """The point of the edge under the pad's centre (pad plane, m): ``(a, b) = (0, b0)``."""
        return np.array([self.foot_x, self.foot_y])


NO_LINE = LineContact(False, float("nan"), float("nan"), float("nan"), 0.0, 0.0, 0.0, 0.0, 0)


def _wrap_half(angle: float) -> float:
    """An undirected line's angle into (-pi/2, pi/2]."""
    a = (angle + np.pi / 2) % np.pi - np.pi / 2
    return float(np.pi / 2 if a == -np.pi / 2 else a)


class LineExtractor:
    """Line features for one sensor (profile's threshold, growth, force scale)."""

    def __init__(self, profile: SensorProfile, fit_half_length_m: float = 0.025) -> None:
        self.profile = profile
        self.x, self.y = taxel_centres(profile)
        self.half = float(fit_half_length_m)
        self._threshold = float(profile.contact_threshold)
        self._growth = int(profile.region_growth)
        self._newton_per_unit = float(profile.newton_per_unit)
        self._min_force = float(profile.min_contact_force_n)
        self._shape = (profile.rows, profile.cols)

    def __call__(self, pressure: np.ndarray) -> LineContact:
        if pressure.shape != self._shape:
            raise ValueError(f"taxel image of shape {pressure.shape}, the sensor has "
                             f"{self._shape}")
        img = np.asarray(pressure, float)
        above = img > self._threshold
        if not above.any():
            return NO_LINE
        labels, n = ndimage.label(above, structure=_EIGHT)
        sums = ndimage.sum_labels(img, labels, index=np.arange(1, n + 1))
        region = labels == int(np.argmax(sums)) + 1  # the first of equal ones, as tactile.py
        if self._growth:
            region = ndimage.binary_dilation(region, _EIGHT, iterations=self._growth)
        w = np.clip(img[region], 0.0, None)
        p = float(w.sum())
        force = p * self._newton_per_unit
        if p <= 0.0 or force < self._min_force or w.size < 4:
            return NO_LINE
        x, y = self.x[region], self.y[region]
        cx, cy = float(w @ x) / p, float(w @ y) / p
        dx, dy = x - cx, y - cy
        mu20, mu02, mu11 = float(w @ (dx * dx)) / p, float(w @ (dy * dy)) / p, float(w @ (dx * dy)) / p
        theta = 0.5 * np.arctan2(2.0 * mu11, mu20 - mu02)
        spread = np.sqrt((mu20 - mu02) ** 2 + 4.0 * mu11**2)
        l1, l2 = (mu20 + mu02 + spread) / 2, (mu20 + mu02 - spread) / 2
        elongation = float(l1 / l2) if l2 > 0 else float("inf")
        if elongation < MIN_ELONGATION:
            return NO_LINE
        c, s = np.cos(theta), np.sin(theta)
        a = c * x + s * y  # line coordinates about the pad's centre, not the centroid
        b = -s * x + c * y
        fit = np.abs(a) <= self.half
        b0, b1, b2 = self._fit(a[fit], b[fit], w[fit])
        angle = _wrap_half(theta + np.arctan(b1))
        # a angle flipped by pi turns the line coordinates round: keep offset's sign with it
        sign = 1.0 if np.cos(angle - theta) > 0 else -1.0
        return LineContact(True, angle, sign * b0, sign * 2.0 * b2 / (1 + b1 * b1) ** 1.5,
                           float(a.max()) if sign > 0 else float(-a.min()),
                           float(-a.min()) if sign > 0 else float(a.max()),
                           elongation, force, int(w.size), float(-s * b0), float(c * b0))

    def _fit(self, a: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
        """Weighted least squares of b on (1, a, a^2) by its 3 x 3 normal equations (a tick's
        budget, not lstsq's); lower orders when the taxels span too little along the line."""
        if w.sum() <= 0:
            return float("nan"), 0.0, 0.0
        span = float(a.max() - a.min()) if a.size else 0.0
        pitch = self.profile.pitch_m
        order = 0 if span < 0.5 * pitch else (1 if span < 2.5 * pitch else 2)
        wa = w * a
        S = [w.sum(), wa.sum(), (wa * a).sum(), (wa * a * a).sum(), (wa * a * a * a).sum()]
        T = [w @ b, wa @ b, (wa * a) @ b]
        n = order + 1
        A = np.array([[S[i + j] for j in range(n)] for i in range(n)])
        coef = np.linalg.solve(A, np.array(T[:n]))
        coef = np.concatenate([coef, np.zeros(3 - n)])
        return float(coef[0]), float(coef[1]), float(coef[2])


class LineFilter:
    """First-order low-pass of angle, offset and lead, with the angle kept continuous.

    The servo steers with the filtered line (taxel noise and the frame-to-frame
    jitter of the fit, not the edge's motion); the traced points use each
    frame's own features, so the filter's lag does not bend the trace.
    """

    def __init__(self, tau_s: float) -> None:
        self.tau = float(tau_s)
        self.state: LineContact = NO_LINE

    def reset(self) -> None:
        self.state = NO_LINE

    def update(self, line: LineContact, dt: float) -> LineContact:
        if not line.found:
            return NO_LINE if not self.state.found else self.state._replace(found=False)
        prev = self.state
        if not np.isfinite(prev.angle):
            self.state = line
            return line
        angle, offset, curvature = line.angle, line.offset, line.curvature
        lead, tail = line.lead, line.tail
        if abs(angle - prev.angle) > np.pi / 2:  # the same line, the direction flipped by pi
            angle += np.pi if angle < prev.angle else -np.pi
            offset, curvature, lead, tail = -offset, -curvature, tail, lead
        k = 1.0 if self.tau <= 0 else 1.0 - np.exp(-dt / self.tau)
        self.state = line._replace(angle=prev.angle + k * (angle - prev.angle),
                                   offset=prev.offset + k * (offset - prev.offset),
                                   curvature=curvature, tail=tail,
                                   lead=prev.lead + k * (lead - prev.lead))
        return self.state
