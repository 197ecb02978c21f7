"""Dead and hot taxels, found in the run's own images.

A pad wears: a broken line leaves a taxel reading its baseline (dead), a damaged
cell reads many times what it is pressed with (hot). Either pulls the centroid of
every blob that covers it, by up to a millimetre, and the profile's centroid bias
does not cover that.

Over a run the blob slides across each visited taxel and its neighbours alike, so
the sum of a taxel's pressure over the frames in which its neighbours are pressed
matches the sum of its neighbours' median to within the fixed-pattern gain. A dead
taxel sums to nearly nothing, a hot one to several times its neighbours. The median
of the (up to four) neighbours keeps one faulty neighbour from making a healthy
taxel look faulty.

The pad's edge is where the contacts rarely reach (the slides keep clear of it): an edge
taxel's neighbours are pressed together only when the blob is well inside, so a hot taxel
there may never be judged that way, while its healthy neighbours along the edge, with the
hot one and the inner one as two of their three, read a fraction of that median and look
dead. So a taxel the median cannot judge is judged hot over the frames in which any
neighbour is pressed, against the mean of its opposite neighbours (left and right, above and
below: the blob's slope cancels across each pair; on the edge, the one pair along it), and a
taxel beside a hot one is not called dead: the hot one lifts its neighbours' median, and the
contacts near it are left out with the hot one's.

Samples whose contact lies within :data:`EXCLUDE_PITCHES` pitches of a dead taxel, or
:data:`HOT_EXCLUDE_PITCHES` of a hot one, are left out of the batch fit
(:func:`tactcal.estimators.solve.solve_capture`), with a warning that names the taxel.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tactcal.jit import kernel
from tactcal.profile import SensorProfile

DEAD_RATIO = 0.3   # a taxel summing to less than this share of its neighbours is dead
HOT_RATIO = 5.0    # ... to more than this many times them, hot (a dead neighbour alone
                   # lifts a healthy taxel to about 3 times the median of the others)
PAIR_HOT_RATIO = 10.0  # ... against its opposite pairs (a healthy taxel on the edge reads up
                       # to twice their mean, four to five times beside a dead one)
MIN_FRAMES = 25    # frames with its neighbours pressed before a taxel is judged
LOADED = 2.0       # neighbours count as pressed above this many contact thresholds
EXCLUDE_PITCHES = 2.0  # contacts nearer a dead taxel than this are left out of the fit
# ... and nearer a hot one than this: it reads the blob's tail many times over (15 x, a blob
# sigma of 4-5 mm on a 5 mm pitch: 0.3-1.1 mm of pull at 2.5 pitches, at most 0.4 mm at 3,
# where a dead one pulls 0.1-0.2 mm at 2)
HOT_EXCLUDE_PITCHES = 3.0


class FaultyTaxel(NamedTuple):
    row: int
    col: int
    kind: str       # "dead" or "hot"
    ratio: float    # its pressure over its neighbours', summed over the judged frames
    frames: int     # frames it was judged on

    @property
    def exclude_pitches(self) -> float:
        """How near its contacts are left out, in pitches."""
        return HOT_EXCLUDE_PITCHES if self.kind == "hot" else EXCLUDE_PITCHES

    def describe(self) -> str:
        return (f"taxel row {self.row}, column {self.col} looks {self.kind} (it reads "
                f"{self.ratio * 100:.0f} % of its neighbours over {self.frames} frames)")


@kernel
def _accumulate(p, loaded, sum_p, sum_m, count, any_p, any_m, any_count):  # a compiled kernel
    rows, cols = p.shape
    nb = np.empty(4)
    for r in range(rows):
        for c in range(cols):
            # any neighbour pressed: the taxel against its opposite pairs' mean
            pairs = 0
            pair_sum = 0.0
            if 0 < r < rows - 1:
                pair_sum += 0.5 * (p[r - 1, c] + p[r + 1, c])
                pairs += 1
            if 0 < c < cols - 1:
                pair_sum += 0.5 * (p[r, c - 1] + p[r, c + 1])
                pairs += 1
            n = 0
            if r > 0:
                nb[n] = p[r - 1, c]
                n += 1
            if r < rows - 1:
                nb[n] = p[r + 1, c]
                n += 1
            if c > 0:
                nb[n] = p[r, c - 1]
                n += 1
            if c < cols - 1:
                nb[n] = p[r, c + 1]
                n += 1
            for i in range(1, n):  # insertion sort of at most four values, in place
                x = nb[i]
                j = i - 1
                while j >= 0 and nb[j] > x:
                    nb[j + 1] = nb[j]
                    j -= 1
                nb[j + 1] = x
            m = nb[n // 2] if n % 2 == 1 else 0.5 * (nb[n // 2 - 1] + nb[n // 2])
            if pairs > 0 and nb[n - 1] > loaded:
                any_p[r, c] += p[r, c]
                any_m[r, c] += pair_sum / pairs
                any_count[r, c] += 1
            if m > loaded:
                sum_p[r, c] += p[r, c]
                sum_m[r, c] += m
                count[r, c] += 1


def warm_health() -> None:
    """Compile (or load) the kernel for the arguments :meth:`TaxelHealth.add` passes."""
    shape = (2, 2)
    _accumulate(np.zeros(shape), 1.0, np.zeros(shape), np.zeros(shape),
                np.zeros(shape, dtype=np.int64), np.zeros(shape), np.zeros(shape),
                np.zeros(shape, dtype=np.int64))


class TaxelHealth:
    """Sums over the frames of a run; :meth:`faulty` judges each taxel."""

    def __init__(self, profile: SensorProfile) -> None:
        shape = (profile.rows, profile.cols)
        self.profile = profile
        self._loaded = LOADED * float(profile.contact_threshold)
        self._sum_p = np.zeros(shape)
        self._sum_m = np.zeros(shape)
        self._count = np.zeros(shape, dtype=np.int64)
        self._any_p = np.zeros(shape)  # over the frames with any neighbour pressed
        self._any_m = np.zeros(shape)  # ... the mean of the opposite neighbours
        self._any_count = np.zeros(shape, dtype=np.int64)
        warm_health()  # compiled (or loaded from the cache) now, not in a loop

    def add(self, pressure: np.ndarray) -> None:
        """One frame with a contact (baseline-subtracted pressure, the features' input)."""
        # float64 whatever the driver's precision: one compiled variant, and the sums are the
        # same (a float32 reading is exactly a float64 one, and the sums are float64 anyway)
        _accumulate(np.asarray(pressure, dtype=np.float64), self._loaded, self._sum_p,
                    self._sum_m, self._count, self._any_p, self._any_m, self._any_count)

    @property
    def judged(self) -> int:
        """How many taxels had their neighbours pressed often enough to be judged."""
        return int(np.count_nonzero(self._count >= MIN_FRAMES))

    def faulty(self) -> list[FaultyTaxel]:
        judged = self._count >= MIN_FRAMES
        ratio = np.divide(self._sum_p, self._sum_m, out=np.ones_like(self._sum_p),
                          where=self._sum_m > 0)
        frames = self._count.copy()
        # not judged (the edge): hot against its opposite pairs, over the frames with any
        # neighbour pressed
        pair = np.divide(self._any_p, self._any_m, out=np.ones_like(self._any_p),
                         where=self._any_m > 0)
        by_pair = ~judged & (self._any_count >= MIN_FRAMES) & (pair > PAIR_HOT_RATIO)
        ratio[by_pair], frames[by_pair] = pair[by_pair], self._any_count[by_pair]
        hot = (judged & (ratio > HOT_RATIO)) | by_pair
        beside_hot = np.zeros_like(hot)
        beside_hot[1:] |= hot[:-1]
        beside_hot[:-1] |= hot[1:]
        beside_hot[:, 1:] |= hot[:, :-1]
        beside_hot[:, :-1] |= hot[:, 1:]
        out = []
        for kind, bad in (("dead", judged & (ratio < DEAD_RATIO) & ~beside_hot), ("hot", hot)):
            for r, c in zip(*np.nonzero(bad), strict=True):
                out.append(FaultyTaxel(int(r), int(c), kind, float(ratio[r, c]),
                                       int(frames[r, c])))
        return out
