"""Velocities from sampled poses and contacts, as the paper filters them (Sec. IV-B).

Contact positions get a median filter (outliers) and then a least-squares
slope over a window (the derivative, smoothed); flange poses get a
least-squares slope over a shorter window. Every slope is taken at the same
sample, the centre of the longest window, so the signals stay aligned in time
(a lag between the contact's and the flange's velocity would bias EST3).
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


def log_so3_many(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of (N, 3, 3) rotations well below pi (here: within a few ticks)."""
    tr = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(tr)
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    s = np.sin(theta)
    # theta / (2 sin theta) -> 1/2 as theta -> 0 (series, so no 0/0)
    k = np.where(theta > 1e-6, theta / (2.0 * np.where(s == 0, 1.0, s)), 0.5 + theta**2 / 12.0)
    return vee * k[:, None]


def slope(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Least-squares slope of x (N, k) against t (N,)."""
    tc = t - t.mean()
    return (tc @ (x - x.mean(axis=0))) / (tc @ tc)


def median(x: np.ndarray, window: int) -> np.ndarray:
    """Per-column median filter with an odd window."""
    w = window if window % 2 == 1 else window + 1
    if w <= 1:
        return x
    # zero-padded like scipy's medfilt, but one vectorised call over all columns
    pad = np.pad(x, ((w // 2, w // 2), (0, 0)))
    return np.median(sliding_window_view(pad, w, axis=0), axis=-1)


def flange_velocity(t: np.ndarray, p_e: np.ndarray, R_e: np.ndarray, m: int,
                    half: int) -> tuple[np.ndarray, np.ndarray]:
    """(v_e, w_e): the flange's linear and angular velocity at sample m, in the flange frame."""
    sl = slice(m - half, m + half + 1)
    Rm = R_e[m]
    v_world = slope(t[sl], p_e[sl])
    phi = log_so3_many(np.einsum("ji,njk->nik", Rm, R_e[sl]))  # body-frame rotation vectors
    return Rm.T @ v_world, slope(t[sl], phi)


def contact_velocity(t: np.ndarray, c: np.ndarray, m: int, med_window: int,
                     half: int) -> tuple[np.ndarray, np.ndarray]:
    """(c, c_dot) at sample m after the median filter; c is (N, 2)."""
    hm = med_window // 2
    lo, hi = m - half - hm, m + half + hm + 1
    filt = median(c[lo:hi], med_window)[hm:-hm or None]
    tt = t[m - half:m + half + 1]
    return filt[half], slope(tt, filt)
