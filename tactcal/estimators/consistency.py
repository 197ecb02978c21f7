"""Did the tool move in its grasp? A change-point test on the batch fit.

The batch fit assumes one ``e_T_s`` for the whole run. If the tool slips in
the hand at time t_k, the samples after t_k obey another one, with the same
fixed tip. So for each candidate t_k (the boundaries of contiguous blocks of
samples) fit the model with a change ``Delta`` (6 parameters: rotation and
translation) applied to the samples after t_k, sharing the tip:

    res_i = p_e,i + R_e,i (r + R c_i) - p          (i before t_k)
    res_i = p_e,i + R_e,i (r + dr + exp(dphi) R c_i) - p   (i after)

one Gauss-Newton step from the whole fit (the changes are sub-millimetre, the
step is exact to first order). Its covariance is ``k^2 H^-1`` with k^2 the
residual variance per unit of information, estimated over every block of the
whole fit (``trace(H^-1 B) / 9``, B the blocks' score outer products: it
holds the errors' correlation within a block), plus what two unknowns do to
``Delta``: the arm's stated kinematic inaccuracy (a consider-covariance, as in
the batch), and the centroid's bias, a function of where the contact is on the
pad: one bias (x, y) per taxel-sized cell, the same before and after, is a
parameter of the fit with the sensor profile's ``centroid_bias_m`` as its
prior, marginalised out. Rolls on one spot and slides over many see different
biases, which is no change of the grasp; and a step during the rolls is judged
by the rolls on both sides of it, on the same spot (as a consider term the
biases of the slides' cells hid a 0.23 mm step in EP3). The
statistic ``d^2 = Delta^T C^-1 Delta`` is chi-square with 6 degrees of
freedom under a rigid grasp (at most: the consider terms are upper bounds); the largest over the candidates is
tested at a family-wise false-alarm rate ``alpha`` (Bonferroni over the
candidates); the change is placed at the split that explains the data best
(the largest drop of the residuals) among those past the threshold. Sharing
the tip is what gives the test its power: slides after a
slip pin the new translation against the tip the rolls found.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import chdtri  # chi2.isf itself, without loading scipy.stats (0.5 s)

from tactcal.estimators.batch import BatchResult, _jacobian
from tactcal.estimators.kinematic_error import KinematicUncertainty

PHASE_NAMES = {"settle": "the settle", "ep1": "EP1", "ep2": "EP2", "ep3": "EP3",
               "goto": "a move on the pad"}


@dataclass
class GraspChange:
    found: bool
    statistic: float  # the largest d^2 over the candidates
    threshold: float
    candidates: int
    t: float = float("nan")  # robot time of the first sample after the change
    t_rel_s: float = float("nan")  # seconds from the session's first sample
    phase_before: str = ""
    phase_after: str = ""
    delta_translation_m: float = 0.0
    delta_rotation_rad: float = 0.0

    def describe(self) -> str:
        """``at t = 41 s, between EP3 and EP2`` (or ``during EP2``)."""
        a = PHASE_NAMES.get(self.phase_before, self.phase_before)
        b = PHASE_NAMES.get(self.phase_after, self.phase_after)
        where = f"during {b}" if a == b else f"between {a} and {b}"
        return (f"at t = {self.t_rel_s:.0f} s, {where} (by {self.delta_translation_m * 1000:.2f} "
                f"mm, {np.degrees(self.delta_rotation_rad):.3f} deg)")

    def summary(self) -> dict:
        out = {"grasp_change_statistic": self.statistic, "threshold": self.threshold,
               "candidates": self.candidates, "grasp_changed": self.found}
        if self.found:
            out.update({"t_s": self.t_rel_s, "phase_before": self.phase_before,
                        "phase_after": self.phase_after,
                        "delta_translation_m": self.delta_translation_m,
                        "delta_rotation_rad": self.delta_rotation_rad})
        return out


def _cells(c: np.ndarray, cell_m: float) -> np.ndarray:
    """The index of the ``cell_m`` square of the pad each contact falls in."""
    ij = np.floor(c[:, :2] / cell_m).astype(int)
    ij -= ij.min(axis=0)
    return ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1]


def _cell_terms(J: np.ndarray, res: np.ndarray, R_e: np.ndarray, R: np.ndarray,
                cells: np.ndarray, n_blocks: int, block: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A centroid bias (x and y on the pad) per cell as a parameter: (per block its cross
    information with the fit's, (n_blocks, cells, 9, 2); per cell its own, a multiple of the
    2 x 2 identity (the samples in it: its shift is a unit vector in the world); per cell its
    score, (cells, 2))."""
    m = n_blocks * block
    n_cells = int(cells.max()) + 1
    Js = J[:3 * m].reshape(m, 3, 9)
    g = np.einsum("nij,jk->nik", R_e[:m], R[:, :2])  # (m, 3, 2): world shift per unit bias
    U = np.zeros((n_blocks, n_cells, 9, 2))
    np.add.at(U, (np.arange(m) // block, cells), np.einsum("nki,nkp->nip", Js, g))
    counts = np.bincount(cells, minlength=n_cells).astype(float)
    score = np.zeros((n_cells, 2))
    np.add.at(score, cells, np.einsum("nkp,nk->np", g, res[:3 * m].reshape(m, 3)))
    return U, counts, score


def grasp_change(whole: BatchResult, p_e: np.ndarray, R_e: np.ndarray, c: np.ndarray,
                 t: np.ndarray, phases: np.ndarray, t0: float = 0.0, block: int | None = None,
                 min_blocks: int = 3, alpha: float = 0.01,
                 kinematics: KinematicUncertainty | None = None, q: np.ndarray | None = None,
                 max_kinematic_samples: int = 300, centroid_bias_m: float = 0.0,
                 cell_m: float = 0.005) -> GraspChange:
    """Test the samples (time order; ``c`` with the tip's radius added) for a change of the
    grasp, around the whole fit ``whole`` (which used the samples ``whole.used_idx``), in
    blocks of ``block`` used samples (default: the whole fit's)."""
    idx = whole.used_idx if whole.used_idx is not None else np.arange(len(c))
    block = block or whole.block_samples
    p_e, R_e, c, t, phases = p_e[idx], R_e[idx], c[idx], t[idx], phases[idx]
    q = q[idx] if q is not None else None
    n_blocks = len(c) // block
    if n_blocks < 2 * min_blocks:
        return GraspChange(False, 0.0, float("inf"), 0)
    th = np.concatenate([np.zeros(3), whole.r_es, whole.tip_world])
    R = whole.e_R_s
    world = p_e + np.einsum("nij,nj->ni", R_e, whole.r_es + c @ R.T)
    res = (world - whole.tip_world).ravel()
    J = _jacobian(th, R, p_e, R_e, c)  # columns: rotation, translation, tip
    m = n_blocks * block * 3
    Jb = J[:m].reshape(n_blocks, block * 3, 9)
    rb = res[:m].reshape(n_blocks, block * 3)
    Hb = np.einsum("bki,bkj->bij", Jb, Jb)
    gb = np.einsum("bki,bk->bi", Jb, rb)
    H = Hb.sum(axis=0)
    try:
        H_inv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return GraspChange(False, 0.0, float("inf"), 0)
    B = gb.T @ gb
    k2 = float(np.trace(H_inv @ B) / 9.0)  # residual variance per unit information
    Kb = None
    if kinematics is not None and q is not None and kinematics.active:
        # what the arm's inaccuracy does to each block's score, from a spread subset of samples
        sub = np.linspace(0, m // 3 - 1, min(m // 3, max_kinematic_samples)).astype(int)
        x_e = whole.r_es + c[sub] @ R.T
        G = kinematics.point_sensitivity(q[sub], x_e)  # (M, 3, P)
        Jsub = J.reshape(-1, 3, 9)[sub]
        per = np.einsum("mki,mkp->mip", Jsub, G)  # J^T G per subset sample
        scale = (m // 3) / len(sub)
        Kb = np.zeros((n_blocks, 9, G.shape[2]))
        np.add.at(Kb, sub // block, per * scale)
    # the centroid's bias depends on where the contact is on the pad (the taxels' gain
    # pattern): the same spot has the same bias before and after a change. So each cell's bias
    # is a parameter of both fits, with the profile's figure as its prior: a change is judged
    # by what the data show at the same spots (the rolls' on both sides of a slip in EP3), not
    # by slides over other cells that only their biases could tell apart
    cells = _cells(c[:m // 3], cell_m) if centroid_bias_m > 0 else None
    if cells is not None:
        U, counts, score = _cell_terms(J, res, R_e, R, cells, n_blocks, block)
        d_inv = 1.0 / (counts + k2 / centroid_bias_m**2)  # the cells' own information, inverse
        U_all = U.sum(axis=0)
        tail_U = np.cumsum(U[::-1], axis=0)[::-1]
        if Kb is not None:  # the cells' cross information with the arm's unknowns
            gs = np.einsum("nij,jk->nik", R_e[sub], R[:, :2])
            Kc = np.zeros((len(counts), 2, G.shape[2]))
            np.add.at(Kc, cells[sub], np.einsum("mkp,mkq->mpq", gs, G) * scale)
    tail_H = np.cumsum(Hb[::-1], axis=0)[::-1]  # sum over blocks b >= k
    tail_g = np.cumsum(gb[::-1], axis=0)[::-1]
    tail_K = np.cumsum(Kb[::-1], axis=0)[::-1] if Kb is not None else None
    K_all = Kb.sum(axis=0) if Kb is not None else None
    ks = range(min_blocks, n_blocks - min_blocks + 1)
    tested: list[tuple[float, float, int, np.ndarray]] = []
    for k in ks:
        Ht = tail_H[k]
        H2 = np.zeros((15, 15))
        H2[:9, :9] = H
        H2[:9, 9:] = Ht[:, :6]
        H2[9:, :9] = Ht[:6, :]
        H2[9:, 9:] = Ht[:6, :6]
        g2 = np.concatenate([tail_g[0], tail_g[k][:6]])
        K2 = np.concatenate([K_all, tail_K[k][:6]]) if tail_K is not None else None
        if cells is not None:  # the cells' biases marginalised out (Schur complement)
            Bc = np.concatenate([U_all, tail_U[k][:, :6]], axis=1)  # (cells, 15, 2)
            H2 = H2 - np.einsum("c,cip,cjp->ij", d_inv, Bc, Bc)
            g2 = g2 - np.einsum("c,cip,cp->i", d_inv, Bc, score)
            if K2 is not None:
                K2 = K2 - np.einsum("c,cip,cpq->iq", d_inv, Bc, Kc)
        try:
            H2_inv = np.linalg.inv(H2)
        except np.linalg.LinAlgError:
            continue
        step = -H2_inv @ g2
        delta = step[9:]
        C = k2 * H2_inv[9:, 9:]
        if K2 is not None:
            S = H2_inv @ K2
            C = C + S[9:] @ S[9:].T
        try:
            d2 = float(delta @ np.linalg.solve(C, delta))
            # where: the split that explains the data best (the residuals' reduction); the
            # test's C varies with the split (a roll spot on both sides shares its bias)
            gain = float(delta @ np.linalg.solve(H2_inv[9:, 9:], delta))
        except np.linalg.LinAlgError:
            continue
        tested.append((d2, gain, k, delta))
    n_cand = len(ks)
    threshold = float(chdtri(6, alpha / max(1, n_cand)))  # chi2(6).isf
    if not tested:
        return GraspChange(False, 0.0, threshold, n_cand)
    d2_max = max(row[0] for row in tested)
    found = d2_max > threshold
    out = GraspChange(found, max(d2_max, 0.0), threshold, n_cand)
    _, _, k, delta = max((row for row in tested if row[0] > threshold or not found),
                         key=lambda row: row[1])
    if found:
        i = k * block
        out.t = float(t[i])
        out.t_rel_s = float(t[i] - t0)
        out.phase_before, out.phase_after = str(phases[i - 1]), str(phases[i])
        # small angles about the flange's axes, and the sensor origin's shift
        out.delta_rotation_rad = float(np.linalg.norm(delta[:3]))
        out.delta_translation_m = float(np.linalg.norm(delta[3:6]))
    return out
