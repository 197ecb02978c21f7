"""Velocities from sampled poses and contacts, as the paper filters them (Sec. IV-B).

Contact positions get a median filter (outliers) and then a least-squares
slope over a window (the derivative, smoothed); flange poses get a
least-squares slope over a shorter window. Every slope is taken at the same
sample, the centre of the longest window, so the signals stay aligned in time
(a lag between the contact's and the flange's velocity would bias EST3).

They run on every online update, live and in a replay, over windows of a few
dozen samples: compiled loops (numba), so no temporary arrays per update.
"""

from __future__ import annotations

import numpy as np

from tactcal import jit
from tactcal.jit import kernel


@kernel
def _slope_into(t, x, lo, hi, out):
    """Least-squares slope of each column of x[lo:hi] against t[lo:hi], into out."""
    n = hi - lo
    tm = 0.0
    for k in range(lo, hi):
        tm += t[k]
    tm /= n
    tt = 0.0
    for k in range(lo, hi):
        tt += (t[k] - tm) ** 2
    for d in range(x.shape[1]):
        xm = 0.0
        for k in range(lo, hi):
            xm += x[k, d]
        xm /= n
        s = 0.0
        for k in range(lo, hi):
            s += (t[k] - tm) * (x[k, d] - xm)
        out[d] = s / tt


@kernel
def _log_so3(R, out, k):
    """Rotation vector of R (well below pi: a few ticks' turn) into out[k]."""
    tr = min(max((R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0, -1.0), 1.0)
    theta = np.arccos(tr)
    if theta > 1e-6:
        f = theta / (2.0 * np.sin(theta))
    else:  # theta / (2 sin theta) -> 1/2 as theta -> 0 (series, so no 0/0)
        f = 0.5 + theta * theta / 12.0
    out[k, 0] = (R[2, 1] - R[1, 2]) * f
    out[k, 1] = (R[0, 2] - R[2, 0]) * f
    out[k, 2] = (R[1, 0] - R[0, 1]) * f


@kernel
def _flange_velocity(t, p_e, R_e, m, half):
    lo, hi = m - half, m + half + 1
    Rm = R_e[m]
    v_world = np.empty(3)
    _slope_into(t, p_e, lo, hi, v_world)
    phi = np.empty((hi, 3))  # rows lo..hi-1 used: body-frame rotation vectors
    rel = np.empty((3, 3))
    for k in range(lo, hi):
        Rk = R_e[k]
        for a in range(3):
            for b in range(3):
                rel[a, b] = Rm[0, a] * Rk[0, b] + Rm[1, a] * Rk[1, b] + Rm[2, a] * Rk[2, b]
        _log_so3(rel, phi, k)
    w = np.empty(3)
    _slope_into(t, phi, lo, hi, w)
    v = np.empty(3)
    for a in range(3):
        v[a] = Rm[0, a] * v_world[0] + Rm[1, a] * v_world[1] + Rm[2, a] * v_world[2]
    return v, w


@kernel
def _contact_velocity(t, c, m, hm, half):
    lo, hi = m - half, m + half + 1
    filt = np.empty((hi, c.shape[1]))  # rows lo..hi-1: the median of 2 hm + 1 samples
    win = np.empty(2 * hm + 1)
    for k in range(lo, hi):
        for d in range(c.shape[1]):
            for i in range(2 * hm + 1):  # insertion sort: the window is a few samples, and
                v = c[k - hm + i, d]        # np.median would take seconds more to compile
                j = i
                while j > 0 and win[j - 1] > v:
                    win[j] = win[j - 1]
                    j -= 1
                win[j] = v
            filt[k, d] = win[hm]  # the middle of an odd count: the median
    c_dot = np.empty(c.shape[1])
    _slope_into(t, filt, lo, hi, c_dot)
    return filt[m].copy(), c_dot


def flange_velocity(t: np.ndarray, p_e: np.ndarray, R_e: np.ndarray, m: int,
                    half: int) -> tuple[np.ndarray, np.ndarray]:
    """(v_e, w_e): the flange's linear and angular velocity at sample m, in the flange frame.

    Slopes over samples m - half .. m + half of the times t (N,), positions
    p_e (N, 3) and rotations R_e (N, 3, 3), all in the world frame.
    """
    if m - half < 0 or m + half >= len(t):
        raise IndexError("the velocity window runs past the samples")
    jit.ensure("online")  # a run paced by its robot starts before they are compiled
    return _flange_velocity(t, p_e, R_e, m, half)


def contact_velocity(t: np.ndarray, c: np.ndarray, m: int, med_window: int,
                     half: int) -> tuple[np.ndarray, np.ndarray]:
    """(c, c_dot) at sample m after a median filter of ``med_window`` samples; c is (N, 2).

    An even window is widened by one (a median needs a middle sample).
    """
    hm = med_window // 2
    lo, hi = m - half - hm, m + half + hm + 1
    if lo < 0 or hi > len(t):
        raise IndexError("the filter window runs past the samples")
    jit.ensure("online")
    # the window alone, contiguous: one compiled variant for every caller (a column slice
    # of a wider buffer would be a second one to compile), and a few dozen rows to copy
    return _contact_velocity(np.ascontiguousarray(t[lo:hi], np.float64),
                             np.ascontiguousarray(c[lo:hi], np.float64), m - lo, hm, half)
