"""How much the contact data gathered so far pin the tool: the batch constraint's information,
accumulated tick by tick, so a primitive can end when it has shown what it is there to show.

Each contact sample constrains the tool through the batch refinement's point-contact residual
(:mod:`tactcal.estimators.batch`), linearised at the current online estimate:

    J_i = [ -R_e,i [R_es c_i]x ,  R_e,i ,  -I ]      (rotation, translation, tip centre)

Its information ``J_i^T J_i / sigma_eff^2`` is summed with the tip's centre marginalised out
(Schur complement; the tip block is ``N I``, so two running sums suffice). ``sigma_eff`` is
the per-sample error the batch's noise model predicts (the centroid's bias in the pad's
plane, the foam depth's uncertainty along the normal), inflated because successive samples
share their error: only one sample per ``correlation_s``, or per taxel pitch the contact
travels on the pad (the bias pattern's scale), counts as independent. Kinematic
and other errors no amount of data removes are not here: they are the batch covariance's
consider terms, and the validity gate judges the final sum. This is only the *noise* part,
the part exploring longer shrinks, which is what a stop rule must weigh.

The queries give the 1-sigma the data allow in a set of directions with the other block
(rotation or translation) taken as known, as the batch's per-primitive excitation report does.
"""

from __future__ import annotations

import numpy as np


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def plane_basis(axis: np.ndarray) -> np.ndarray:
    """(3, 2): two unit vectors perpendicular to ``axis`` and to each other."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return np.column_stack([u, np.cross(a, u)])


class InformationMonitor:
    """Running information of the six tool parameters (rotation 0:3, translation 3:6, both in
    the flange's axes) from the contact samples seen so far."""

    def __init__(self, correlation_s: float, correlation_m: float) -> None:
        self.correlation_s = correlation_s
        self.correlation_m = correlation_m
        self._A = np.zeros((6, 6))  # sum of w J6^T J6
        self._b = np.zeros((6, 3))  # sum of w J6^T (the tip columns are -I)
        self._w = 0.0  # sum of w (the tip block is this times I)
        # per sample, so that contacts near a taxel found faulty later can be taken out again
        self._each_A = np.zeros((256, 6, 6))
        self._each_b = np.zeros((256, 6, 3))
        self._each_w = np.zeros(256)
        self._xy = np.zeros((256, 2))
        self.samples = 0

    def add(self, R_e: np.ndarray, c_s: np.ndarray, R_es: np.ndarray, sigma_m: float,
            spacing_s: float, spacing_m: float) -> None:
        """One contact sample: flange rotation ``R_e``, contact ``c_s`` in the sensor frame,
        the current estimate ``R_es``; ``sigma_m`` its error; ``spacing_s`` and ``spacing_m``
        the time and the distance on the pad since the previous sample added."""
        J6 = np.empty((3, 6))
        J6[:, :3] = -R_e @ _skew(R_es @ c_s)
        J6[:, 3:] = R_e
        # of the samples within one correlation time, or one correlation length on the pad
        # (the taxels' bias pattern), only one counts as independent
        share = max(spacing_s / self.correlation_s, spacing_m / self.correlation_m)
        w = min(1.0, share) / (sigma_m * sigma_m)
        k = self.samples
        if k == len(self._each_w):
            self._each_A = np.concatenate([self._each_A, np.zeros_like(self._each_A)])
            self._each_b = np.concatenate([self._each_b, np.zeros_like(self._each_b)])
            self._each_w = np.concatenate([self._each_w, np.zeros_like(self._each_w)])
            self._xy = np.concatenate([self._xy, np.zeros_like(self._xy)])
        self._each_A[k] = w * (J6.T @ J6)
        self._each_b[k] = w * J6.T
        self._each_w[k] = w
        self._xy[k] = c_s[:2]
        self._A += self._each_A[k]
        self._b += self._each_b[k]
        self._w += w
        self.samples = k + 1

    def information(self, exclude_xy: np.ndarray | None = None,
                    radius_m: float = 0.0) -> np.ndarray:
        """6 x 6 information with the tip's centre marginalised out, without the contacts
        within ``radius_m`` of any of the points ``exclude_xy`` (K, 2) on the pad (the batch
        leaves those near a dead or hot taxel out)."""
        A, b, w = self._A, self._b, self._w
        if exclude_xy is not None and len(exclude_xy):
            xy = self._xy[:self.samples]
            d = np.linalg.norm(xy[:, None, :] - np.asarray(exclude_xy)[None], axis=2)
            out = np.any(d <= radius_m, axis=1)
            if out.any():
                A = A - self._each_A[:self.samples][out].sum(axis=0)
                b = b - self._each_b[:self.samples][out].sum(axis=0)
                w = w - float(self._each_w[:self.samples][out].sum())
        if w <= 0.0:
            return np.zeros((6, 6))
        return A - b @ b.T / w

    def std_in(self, block: slice, directions: np.ndarray, exclude_xy: np.ndarray | None = None,
               radius_m: float = 0.0) -> float:
        """The largest 1-sigma over the span of ``directions`` (3, k) within ``block``
        (rotation ``slice(0, 3)`` or translation ``slice(3, 6)``), the other block known."""
        info = self.information(exclude_xy, radius_m)[block, block]
        sub = directions.T @ info @ directions
        lam = float(np.linalg.eigvalsh(0.5 * (sub + sub.T))[0])
        return float(np.sqrt(1.0 / lam)) if lam > 1e-300 else float("inf")

    def translation_std(self, roll_axis: np.ndarray | None = None,
                        exclude_xy: np.ndarray | None = None, radius_m: float = 0.0) -> float:
        """Worst translation 1-sigma; with ``roll_axis``, only in the plane perpendicular to it
        (what rolling about that axis of the flange pins)."""
        dirs = np.eye(3) if roll_axis is None else plane_basis(roll_axis)
        return self.std_in(slice(3, 6), dirs, exclude_xy, radius_m)

    def rotation_std(self, exclude_xy: np.ndarray | None = None, radius_m: float = 0.0) -> float:
        """Worst rotation 1-sigma (rad), any axis."""
        return self.std_in(slice(0, 3), np.eye(3), exclude_xy, radius_m)
