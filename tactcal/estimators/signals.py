"""Velocities from sampled poses and contacts, as the paper filters them (Sec. IV-B).

Contact positions get a median filter (outliers) and then a least-squares
slope over a window (the derivative, smoothed); flange poses get a
least-squares slope over a shorter window. Every slope is taken at the same
sample, the centre of the longest window, so the signals stay aligned in time
(a lag between the contact's and the flange's velocity would bias EST3).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import medfilt
from scipy.spatial.transform import Rotation


def slope(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Least-squares slope of x (N, k) against t (N,)."""
    tc = t - t.mean()
    return (tc @ (x - x.mean(axis=0))) / (tc @ tc)


def median(x: np.ndarray, window: int) -> np.ndarray:
    """Per-column median filter with an odd window."""
    w = window if window % 2 == 1 else window + 1
    if w <= 1:
        return x
    return np.column_stack([medfilt(x[:, j], w) for j in range(x.shape[1])])


def flange_velocity(t: np.ndarray, p_e: np.ndarray, R_e: np.ndarray, m: int,
                    half: int) -> tuple[np.ndarray, np.ndarray]:
    """(v_e, w_e): the flange's linear and angular velocity at sample m, in the flange frame."""
    sl = slice(m - half, m + half + 1)
    Rm = R_e[m]
    v_world = slope(t[sl], p_e[sl])
    phi = Rotation.from_matrix(np.einsum("ji,njk->nik", Rm, R_e[sl])).as_rotvec()  # body frame
    return Rm.T @ v_world, slope(t[sl], phi)


def contact_velocity(t: np.ndarray, c: np.ndarray, m: int, med_window: int,
                     half: int) -> tuple[np.ndarray, np.ndarray]:
    """(c, c_dot) at sample m after the median filter; c is (N, 2)."""
    hm = med_window // 2
    lo, hi = m - half - hm, m + half + hm + 1
    filt = median(c[lo:hi], med_window)[hm:-hm or None]
    tt = t[m - half:m + half + 1]
    return filt[half], slope(tt, filt)
