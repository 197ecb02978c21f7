"""Taxel image -> contact features (paper Eq. 1).

The contact region R is the connected set of taxels above the threshold that
carries the most pressure (a sharp tip makes one blob; a second, weaker blob
is noise or a second contact and is ignored), grown by ``region_growth``
rings of neighbours: the blob's tails lie below the threshold but still above
the baseline, and a region cut at the threshold pulls the centroid towards
the taxel grid by up to 0.1 mm, a bias that no averaging removes (one ring
brings it under 0.01 mm for a 4 mm blob on a 5 mm pitch). A taxel's pressure is its load
(the reading turned the way the sensor profile's ``reading`` says, 0 at the unloaded end of
the scale) above its unloaded baseline's; ``p`` is the sum over R; the centroid is the
pressure-weighted mean of the taxel centres, in metres in the sensor frame (origin at the
centre of the grid, x along the columns, y along the rows, z out of the pad).

The features run on every tick of a 1 ms loop and on every frame of a replay,
so the region search is one compiled pass (numba) over the image: labelling
8-connected blobs, choosing the heaviest, growing it and summing, with no
per-step array allocations. Sums are in float64 whatever the image's dtype.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tactcal import jit
from tactcal.jit import kernel
from tactcal.profile import SensorProfile


def load_from_reading(raw: np.ndarray, profile: SensorProfile,
                      dtype: type = np.float32) -> np.ndarray:
    """Taxel readings -> load units: 0 at the unloaded end of the scale, growing with force.

    The sensor profile's ``reading`` says which way force moves a reading; the AGNI 16 x 16
    module's falls (an unloaded taxel reads near full scale), so its load is full scale minus
    the reading. Integer readings map to integers exactly, so a falling module and the mirror
    image rising one give the same pressure bit for bit.
    """
    if profile.reading == "falling":
        return np.subtract(profile.full_scale, raw, dtype=dtype)
    return np.array(raw, dtype=dtype)  # a copy: callers subtract in place


def reading_from_load(load: np.ndarray, profile: SensorProfile) -> np.ndarray:
    """Load units (clipped to the ADC's range, whole numbers) -> what the device sends, uint16."""
    units = np.clip(np.rint(load), 0, profile.full_scale)
    if profile.reading == "falling":
        units = profile.full_scale - units
    return units.astype(np.uint16)


def pressure_of(raw: np.ndarray, base_load: np.ndarray, profile: SensorProfile) -> np.ndarray:
    """The features' input: a frame's load above the unloaded baseline's, clamped at 0 (float32).

    ``base_load`` is the baseline in load units (:func:`load_from_reading` of the unloaded
    frames' mean), float32.
    """
    pressure = load_from_reading(raw, profile)
    pressure -= base_load
    np.maximum(pressure, 0.0, out=pressure)
    return pressure


def polarity_problem(baseline: np.ndarray, profile: SensorProfile) -> str | None:
    """One line if the unloaded pad reads at the wrong end of its scale for the profile's
    ``reading`` (most taxels more than half the scale from where the profile expects them:
    a press covers a few taxels, a reversed polarity all of them), else None."""
    load = load_from_reading(np.asarray(baseline, dtype=np.float64), profile, np.float64)
    if float(np.median(load)) <= 0.5 * profile.full_scale:
        return None
    if profile.reading == "rising":
        return ("the pad reads near full scale unloaded and presses lower it: set reading: "
                f"falling in sensor profile '{profile.name}'")
    return ("the pad reads near 0 unloaded and presses raise it: set reading: rising in sensor "
            f"profile '{profile.name}'")


class Contact(NamedTuple):
    """Features of one frame. ``found`` is False without a usable contact.

    A named tuple: immutable, and made in a fraction of a frozen dataclass's time.
    """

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


@kernel
def _region_features(img, threshold, growth, xs, ys, labels, stack, grown, spare):
    """(n_taxels, pressure, sum p*x, sum p*y, peak) of the grown heaviest blob; n = 0 without one.

    Blobs are labelled in raster order and the first of equally heavy ones wins,
    as scipy's ``label`` + ``argmax`` would choose. Growing and summing touch only
    the chosen blob's bounding box (widened by a taxel per ring).
    """
    rows, cols = img.shape
    labels[:, :] = 0
    best, best_sum, n_labels = 0, -1.0, 0
    b_i0, b_i1, b_j0, b_j1 = 0, 0, 0, 0
    for i0 in range(rows):
        for j0 in range(cols):
            if labels[i0, j0] != 0 or not img[i0, j0] > threshold:
                continue
            n_labels += 1
            labels[i0, j0] = n_labels
            stack[0] = i0 * cols + j0
            top, s = 1, 0.0
            lo_i, hi_i, lo_j, hi_j = i0, i0, j0, j0
            while top > 0:  # depth-first flood fill over the 8 neighbours
                top -= 1
                i = stack[top] // cols
                j = stack[top] - i * cols
                s += img[i, j]
                lo_i, hi_i = min(lo_i, i), max(hi_i, i)
                lo_j, hi_j = min(lo_j, j), max(hi_j, j)
                for ii in range(max(i - 1, 0), min(i + 2, rows)):
                    for jj in range(max(j - 1, 0), min(j + 2, cols)):
                        if labels[ii, jj] == 0 and img[ii, jj] > threshold:
                            labels[ii, jj] = n_labels
                            stack[top] = ii * cols + jj
                            top += 1
            if s > best_sum:
                best, best_sum = n_labels, s
                b_i0, b_i1, b_j0, b_j1 = lo_i, hi_i, lo_j, hi_j
    if best == 0:
        return 0, 0.0, 0.0, 0.0, 0.0
    # the window the grown region can reach; cleared, then seeded with the blob
    w_i0, w_i1 = max(b_i0 - growth, 0), min(b_i1 + growth, rows - 1)
    w_j0, w_j1 = max(b_j0 - growth, 0), min(b_j1 + growth, cols - 1)
    for i in range(w_i0, w_i1 + 1):
        for j in range(w_j0, w_j1 + 1):
            grown[i, j] = labels[i, j] == best
    for _ in range(growth):  # one ring of 8-neighbours: a 3-row pass, then a 3-column pass
        b_i0, b_i1 = max(b_i0 - 1, 0), min(b_i1 + 1, rows - 1)
        b_j0, b_j1 = max(b_j0 - 1, 0), min(b_j1 + 1, cols - 1)
        for i in range(b_i0, b_i1 + 1):
            for j in range(b_j0, b_j1 + 1):
                spare[i, j] = (grown[i, j] or (i > b_i0 and grown[i - 1, j])
                               or (i < b_i1 and grown[i + 1, j]))
        for i in range(b_i0, b_i1 + 1):
            for j in range(b_j0, b_j1 + 1):
                grown[i, j] = (spare[i, j] or (j > b_j0 and spare[i, j - 1])
                               or (j < b_j1 and spare[i, j + 1]))
    n, p, px, py, peak = 0, 0.0, 0.0, 0.0, -np.inf
    for i in range(w_i0, w_i1 + 1):
        for j in range(w_j0, w_j1 + 1):
            if grown[i, j]:
                w = float(img[i, j])
                n += 1
                p += w
                px += w * xs[i, j]
                py += w * ys[i, j]
                peak = max(peak, w)
    return n, p, px, py, peak


def warm_features() -> None:
    """Compile (or load) the contact features' kernel for the arguments FeatureExtractor
    passes, with no sensor profile at hand (a background compile)."""
    x, y = np.meshgrid(np.zeros(2), np.zeros(2))
    shape = x.shape
    _region_features(np.zeros(shape), 0.0, 1, x, y, np.zeros(shape, np.int32),
                     np.zeros(x.size, np.int64), np.zeros(shape, np.bool_),
                     np.zeros(shape, np.bool_))


class FeatureExtractor:
    """Eq. 1 for one sensor; the work arrays are made once, not per frame (one thread each)."""

    def __init__(self, profile: SensorProfile) -> None:
        self.profile = profile
        self.x, self.y = taxel_centres(profile)
        shape = (profile.rows, profile.cols)
        self._labels = np.zeros(shape, dtype=np.int32)
        self._stack = np.zeros(profile.rows * profile.cols, dtype=np.int64)
        self._grown = np.zeros(shape, dtype=np.bool_)
        self._spare = np.zeros(shape, dtype=np.bool_)
        self._threshold = float(profile.contact_threshold)
        self._growth = int(profile.region_growth)
        self._newton_per_unit = float(profile.newton_per_unit)
        self._min_force = float(profile.min_contact_force_n)
        self._shape = shape
        jit.wait_for_background(("sensing",))  # a fresh install's compile: its result
        self(np.zeros(shape))  # compile (or load the cache) now, not in a loop

    def __call__(self, pressure: np.ndarray) -> Contact:
        if pressure.shape != self._shape:  # the kernel does not check its bounds
            raise ValueError(f"taxel image of shape {pressure.shape}, the sensor has "
                             f"{self._shape}")
        # contiguous float64 whatever the driver delivers (exact for its integers and
        # float32): one compiled variant
        img = np.ascontiguousarray(pressure, np.float64)
        n, p, px, py, peak = _region_features(img, self._threshold, self._growth, self.x,
                                              self.y, self._labels, self._stack, self._grown,
                                              self._spare)
        if n == 0 or p <= 0.0:
            return NO_CONTACT
        force = p * self._newton_per_unit
        if force < self._min_force:
            return NO_CONTACT
        return Contact(True, p, force, px / p, py / p, n, peak)
