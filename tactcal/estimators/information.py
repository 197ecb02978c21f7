"""How much the contact data gathered so far pin the tool: the batch constraint's information,
accumulated tick by tick, so a primitive can end when it has shown what it is there to show.

Each contact sample constrains the tool through the batch refinement's point-contact residual
(:mod:`tactcal.estimators.batch`), linearised at the current online estimate:

    J_i = [ -R_e,i [e_R_s c_i]x ,  R_e,i ,  -I ]      (rotation, translation, tip centre)

Its information ``J_i^T J_i / sigma_eff^2`` is summed with the tip's centre marginalised out
(Schur complement; the tip block is the summed weight times ``I``). ``sigma_eff`` is
the per-sample error the batch's noise model predicts (the centroid's bias in the pad's
plane, the foam depth's uncertainty along the normal), inflated because successive samples
share their error: only one sample per ``correlation_s``, or per taxel pitch the contact
travels on the pad (the bias pattern's scale), counts as independent. Kinematic
and other errors no amount of data removes are not here: they are the batch covariance's
consider terms, and the validity gate judges the final sum. This is only the *noise* part,
the part exploring longer shrinks, which is what a stop rule must weigh.

The queries give the 1-sigma the data allow in a set of directions with the other block
(rotation or translation) taken as known, as the batch's per-primitive excitation report does.
:meth:`InformationMonitor.predicted` adds planned samples (a motion not yet made) to the same
sums, so a planner can ask what a motion would teach before making it.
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


def _worst_std(info: np.ndarray, directions: np.ndarray) -> float:
    """The largest 1-sigma an information block allows over the span of ``directions``."""
    sub = directions.T @ info @ directions
    lam = float(np.linalg.eigvalsh(0.5 * (sub + sub.T))[0])
    return float(np.sqrt(1.0 / lam)) if lam > 1e-300 else float("inf")


def sample_terms(R_e: np.ndarray, c_s: np.ndarray, e_R_s: np.ndarray,
                 weight: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The summed (weighted J6^T J6, J6^T, weight) of samples (N,) with flange rotations
    ``R_e`` (N, 3, 3), contacts ``c_s`` (N, 3) and weights ``weight`` (N,) (1 / sigma^2 times
    each sample's independent share)."""
    Rc = np.asarray(c_s, float) @ e_R_s.T  # e_R_s c, per sample
    S = np.zeros((len(Rc), 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -Rc[:, 2], Rc[:, 1]
    S[:, 1, 0], S[:, 1, 2] = Rc[:, 2], -Rc[:, 0]
    S[:, 2, 0], S[:, 2, 1] = -Rc[:, 1], Rc[:, 0]
    J6 = np.empty((len(Rc), 3, 6))
    J6[:, :, :3] = -np.einsum("nij,njk->nik", R_e, S)
    J6[:, :, 3:] = R_e
    w = np.asarray(weight, float)
    A = np.einsum("n,nji,njk->ik", w, J6, J6)
    b = np.einsum("n,nji->ij", w, J6)
    return A, b, float(w.sum())


def marginal(A: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    """6 x 6 information of summed terms with the tip's centre marginalised out."""
    return A - b @ b.T / w if w > 0.0 else np.zeros((6, 6))


def block_eig(info: np.ndarray, block: slice) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and eigenvectors of one block (the other taken as known)."""
    sub = info[block, block]
    return np.linalg.eigh(0.5 * (sub + sub.T))


class InformationMonitor:
    """Running information of the six tool parameters (rotation 0:3, translation 3:6, both in
    the flange's axes) from the contact samples seen so far."""

    def __init__(self, correlation_s: float, correlation_m: float) -> None:
        self.correlation_s = correlation_s
        self.correlation_m = correlation_m
        # per sample (weighted J6^T J6, J6^T, weight, contact on the pad), summed when asked,
        # so that contacts near a taxel found faulty later can be left out
        self._A = np.zeros((256, 6, 6))
        self._b = np.zeros((256, 6, 3))  # the tip's columns are -I
        self._w = np.zeros(256)
        self._xy = np.zeros((256, 2))
        self.samples = 0

    def add(self, R_e: np.ndarray, c_s: np.ndarray, e_R_s: np.ndarray, sigma_m: float,
            spacing_s: float, spacing_m: float) -> None:
        """One contact sample: flange rotation ``R_e``, contact ``c_s`` in the sensor frame,
        the current estimate ``e_R_s``; ``sigma_m`` its error; ``spacing_s`` and ``spacing_m``
        the time and the distance on the pad since the previous sample added."""
        J6 = np.empty((3, 6))
        J6[:, :3] = -R_e @ _skew(e_R_s @ c_s)
        J6[:, 3:] = R_e
        # of the samples within one correlation time, or one correlation length on the pad
        # (the taxels' bias pattern), only one counts as independent
        w = self.weight(sigma_m, spacing_s, spacing_m)
        k = self.samples
        if k == len(self._w):
            self._A, self._b, self._w, self._xy = (np.concatenate([a, np.zeros_like(a)])
                                                   for a in (self._A, self._b, self._w, self._xy))
        self._A[k], self._b[k], self._w[k], self._xy[k] = w * (J6.T @ J6), w * J6.T, w, c_s[:2]
        self.samples = k + 1

    def information(self, exclude_xy: np.ndarray | None = None,
                    radius_m: float | np.ndarray = 0.0) -> np.ndarray:
        """6 x 6 information with the tip's centre marginalised out, without the contacts
        within ``radius_m`` (one, or one per point) of any of the points ``exclude_xy`` (K, 2)
        on the pad (the batch leaves those near a dead or hot taxel out)."""
        return marginal(*self.sums(exclude_xy, radius_m))

    def sums(self, exclude_xy: np.ndarray | None = None,
             radius_m: float | np.ndarray = 0.0) -> tuple[np.ndarray, np.ndarray, float]:
        """The summed terms (see :func:`sample_terms`) of the samples so far, without those
        within ``radius_m`` of ``exclude_xy``."""
        n = self.samples
        keep = np.ones(n, bool)
        if exclude_xy is not None and len(exclude_xy):
            d = np.linalg.norm(self._xy[:n, None, :] - np.asarray(exclude_xy)[None], axis=2)
            keep = ~np.any(d <= radius_m, axis=1)
        w = float(self._w[:n][keep].sum())
        return self._A[:n][keep].sum(axis=0), self._b[:n][keep].sum(axis=0), w

    def weight(self, sigma_m: float, spacing_s: float, spacing_m: float) -> float:
        """A sample's weight: 1 / sigma^2 times its independent share (see :meth:`add`)."""
        share = max(spacing_s / self.correlation_s, spacing_m / self.correlation_m)
        return min(1.0, share) / (sigma_m * sigma_m)

    @staticmethod
    def predicted(base: tuple[np.ndarray, np.ndarray, float],
                  extra: tuple[np.ndarray, np.ndarray, float]) -> np.ndarray:
        """6 x 6 information of the samples so far (``base``, from :meth:`sums`) and planned
        ones (``extra``, from :func:`sample_terms`), the tip marginalised over both."""
        return marginal(base[0] + extra[0], base[1] + extra[1], base[2] + extra[2])

    def std_in(self, block: slice, directions: np.ndarray, exclude_xy: np.ndarray | None = None,
               radius_m: float | np.ndarray = 0.0) -> float:
        """The largest 1-sigma over the span of ``directions`` (3, k) within ``block``
        (rotation ``slice(0, 3)`` or translation ``slice(3, 6)``), the other block known."""
        return _worst_std(self.information(exclude_xy, radius_m)[block, block], directions)

    def pinned(self, exclude_xy: np.ndarray | None = None,
               radius_m: float | np.ndarray = 0.0) -> tuple[float, float]:
        """(translation m, rotation rad): the worst 1-sigma of each, from one sum."""
        info = self.information(exclude_xy, radius_m)
        return _worst_std(info[3:, 3:], np.eye(3)), _worst_std(info[:3, :3], np.eye(3))

    def translation_std(self, roll_axis: np.ndarray | None = None,
                        exclude_xy: np.ndarray | None = None, radius_m: float | np.ndarray = 0.0) -> float:
        """Worst translation 1-sigma; with ``roll_axis``, only in the plane perpendicular to it
        (what rolling about that axis of the flange pins)."""
        dirs = np.eye(3) if roll_axis is None else plane_basis(roll_axis)
        return self.std_in(slice(3, 6), dirs, exclude_xy, radius_m)

    def rotation_std(self, exclude_xy: np.ndarray | None = None, radius_m: float | np.ndarray = 0.0) -> float:
        """Worst rotation 1-sigma (rad), any axis."""
        return self.std_in(slice(0, 3), np.eye(3), exclude_xy, radius_m)
