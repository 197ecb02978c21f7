"""Taxel image -> contact features (paper Eq. 1).

The contact region R is the connected set of taxels above the threshold that
carries the most pressure (a sharp tip makes one blob; a second, weaker blob
is noise or a second contact and is ignored), grown by ``region_growth``
rings of neighbours: the blob's tails lie below the threshold but still above
the baseline, and a region cut at the threshold pulls the centroid towards
the taxel grid by up to 0.1 mm, a bias that no averaging removes (one ring
brings it under 0.01 mm for a 4 mm blob on a 5 mm pitch). Pressure ``p`` is the sum over
R; the centroid is the pressure-weighted mean of the taxel centres, in metres
in the sensor frame (origin at the centre of the grid, x along the columns,
y along the rows, z out of the pad).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from tactcal.profile import SensorProfile

_EIGHT = np.ones((3, 3), dtype=bool)  # corner-touching taxels belong to one blob


@dataclass(frozen=True, slots=True)
class Contact:
    """Features of one frame. ``found`` is False without a usable contact."""

    found: bool
    pressure: float  # summed taxel units over the region
    force_n: float  # pressure times the sensor's newton_per_unit
    x: float  # m, sensor frame
    y: float  # m
    n_taxels: int
    peak: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


NO_CONTACT = Contact(False, 0.0, 0.0, float("nan"), float("nan"), 0, 0.0)


def taxel_centres(profile: SensorProfile) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of every taxel centre, each of shape (rows, cols), metres."""
    j = (np.arange(profile.cols) - (profile.cols - 1) / 2.0) * profile.pitch_m
    i = (np.arange(profile.rows) - (profile.rows - 1) / 2.0) * profile.pitch_m
    return np.meshgrid(j, i)  # x varies along a row (with the column), y down the rows


def taxel_to_metres(profile: SensorProfile, col: float, row: float) -> np.ndarray:
    """Taxel coordinates (as the paper's EP2 corners: column, row) -> sensor-frame metres."""
    return np.array([(col - (profile.cols - 1) / 2.0) * profile.pitch_m,
                     (row - (profile.rows - 1) / 2.0) * profile.pitch_m])


def _grow(mask: np.ndarray) -> np.ndarray:
    """One ring of 8-neighbours around a mask (ndimage's dilation costs 10x more on 16 x 16)."""
    g = mask.copy()
    g[1:, :] |= mask[:-1, :]
    g[:-1, :] |= mask[1:, :]
    h = g.copy()
    h[:, 1:] |= g[:, :-1]
    h[:, :-1] |= g[:, 1:]
    return h


class FeatureExtractor:
    """Eq. 1 for one sensor; arrays are made once, not per frame."""

    def __init__(self, profile: SensorProfile) -> None:
        self.profile = profile
        self.x, self.y = taxel_centres(profile)
        self._labels = np.zeros((profile.rows, profile.cols), dtype=np.int32)

    def __call__(self, pressure: np.ndarray) -> Contact:
        prof = self.profile
        mask = pressure > prof.contact_threshold
        if not mask.any():
            return NO_CONTACT
        n = ndimage.label(mask, structure=_EIGHT, output=self._labels)
        if n == 1:
            region = mask
        else:
            sums = ndimage.sum_labels(pressure, self._labels, index=np.arange(1, n + 1))
            region = self._labels == (int(np.argmax(sums)) + 1)
        for _ in range(prof.region_growth):
            region = _grow(region)
        w = pressure[region]
        p = float(w.sum())
        force = p * prof.newton_per_unit
        if force < prof.min_contact_force_n:
            return NO_CONTACT
        cx = float(w @ self.x[region]) / p
        cy = float(w @ self.y[region]) / p
        return Contact(True, p, force, cx, cy, int(w.size), float(w.max()))
