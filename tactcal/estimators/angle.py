"""EST1: the rotation angle about the normal, from EP1's contact trajectory (paper Eqs. 8-9).

Derivation in our convention. ``e_R_s = e_R_s' Rz(alpha)``: s' is the virtual
frame built from the normal estimate, s the true sensor frame. EP1 moves the
pad along +x' at constant speed. The object is fixed, so the contact moves
the opposite way, and in the sensor frame its direction is

    d = -Rz(alpha)^T x' = (-cos alpha, +sin alpha).

PCA gives the trajectory's major axis only up to sign, as the slope
``k = d_y / d_x = -tan(alpha)``; the sign of the travel along that axis
(start -> end, here: the sign of d_x) picks the half-plane, which is the
paper's quadrant rule:

    d_x < 0 (alpha in quadrants I, IV):   alpha = arctan(-k)
    d_x > 0 (alpha in quadrants II, III): alpha = arctan(-k) + pi

(the printed Eqs. 8-9 use the opposite sense of alpha and of the slope; the
rule is the same up to those signs). The result is wrapped to (-pi, pi].
"""

from __future__ import annotations

import numpy as np


def principal_axis(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit major axis of points (N, d) by PCA, and how line-like they are (0..1).

    The axis is oriented from the first points towards the last ones.
    """
    pts = np.asarray(points, float)
    centred = pts - pts.mean(axis=0)
    evals, evecs = np.linalg.eigh(centred.T @ centred)
    axis = evecs[:, -1]
    n = max(1, len(pts) // 5)
    if (pts[-n:].mean(axis=0) - pts[:n].mean(axis=0)) @ axis < 0:
        axis = -axis
    linearity = 1.0 - evals[-2] / evals[-1] if evals[-1] > 0 else 0.0
    return axis, float(linearity)


def quadrant_angle(k: float, dx: float) -> float:
    """alpha from the slope ``k`` and the sign of the travel along x (quadrant rule)."""
    alpha = np.arctan(-k) if dx < 0 else np.arctan(-k) + np.pi
    return float((alpha + np.pi) % (2 * np.pi) - np.pi) if alpha > np.pi else float(alpha)


def estimate_alpha(contact_xy: np.ndarray) -> tuple[float, float, float]:
    """alpha (rad) from an EP1 trajectory of contact points (N, 2).

    Returns (alpha, linearity, travel_m).
    """
    pts = np.asarray(contact_xy, float)
    if len(pts) < 10:
        raise ValueError("EP1 gave fewer than 10 contact samples")
    d, linearity = principal_axis(pts)
    travel = float(np.ptp(pts @ d))
    if abs(d[0]) < 1e-12:  # travel along y only: slope infinite
        alpha = np.pi / 2 if d[1] > 0 else -np.pi / 2
        return float(alpha), linearity, travel
    return quadrant_angle(d[1] / d[0], d[0]), linearity, travel
