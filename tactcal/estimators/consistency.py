"""Did the tool move in its grasp? A change-point test on the batch fit.

The batch fit assumes one ``e_T_s`` for the whole run. If the tool slips in
the hand at time t_k, the samples after t_k obey another one, with the same
fixed tip. So for each candidate t_k (a quarter of a block of samples apart)
fit the model with a change ``Delta`` (6 parameters: rotation and
translation) applied to the samples after t_k, sharing the tip:

    res_i = p_e,i + R_e,i (r + R c_i) - p          (i before t_k)
    res_i = p_e,i + R_e,i (r + dr + exp(dphi) R c_i) - p   (i after)

one Gauss-Newton step from the whole fit (the changes are sub-millimetre, the
step is exact to first order). Its covariance is ``k^2 H^-1`` with k^2 the
residual variance per unit of information, over the blocks of samples
(``trace(H^-1 B) / 9``, B the blocks' score outer products: it holds the
errors' correlation within a block), plus what the unknowns do to ``Delta``:
the arm's stated kinematic inaccuracy and the foam's compliance (consider
terms, as in the batch), and the centroid's bias, a function of where the
contact is on the pad: one bias (x, y) per taxel-sized cell, the same before
and after, is a parameter of the fit with the sensor profile's
``centroid_bias_m`` as its prior, marginalised out. Rolls on one spot and
slides over many see different biases, which is no change of the grasp; and
a step during the rolls is judged by the rolls on both sides of it, on the
same spot (as a consider term the biases of the slides' cells hid a 0.23 mm
step in EP3).

k^2 is taken from the residuals with the best-fitting change removed: left
in, a slip's own misfit counts as noise and hides the slip (a 0.37 mm step
in EP2 made k^2 46 times the rigid grasp's). Under a rigid grasp the change
removes only noise, and the scores lose the 6 degrees of freedom it took.

The statistic ``d^2 = Delta^T C^-1 Delta`` is chi-square with 6 degrees of
freedom under a rigid grasp (at most: the consider terms are upper bounds,
and a change no data pin has a weak prior); the largest over the candidates
is tested at a family-wise false-alarm rate ``alpha`` (Bonferroni over the
candidates); the change is placed at the split that explains the data best
(the largest drop of the residuals) among those past the threshold. The
data before a change may be short (a slip in the first seconds of contact,
judged against all that follows); the data after it must span three blocks:
a local misfit near the run's end (a dead taxel on EP2's last slide) would
otherwise look like a change, and the frame the data before hold moves by
only their share of it. Sharing the tip is what gives the test its power:
slides after a slip pin the new translation against the tip the rolls found.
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


def _cell_terms(J: np.ndarray, res: np.ndarray, g: np.ndarray, cells: np.ndarray,
                n_blocks: int, block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A centroid bias (x and y on the pad) per cell as a parameter, ``g`` (m, 3, 2) the world
    shift of each contact per unit bias: (per block its cross information with the fit's,
    (n_blocks, cells, 9, 2); per cell its own, a multiple of the 2 x 2 identity (the samples
    in it: its shift is a unit vector in the world); per cell its score, (cells, 2))."""
    m = n_blocks * block
    n_cells = int(cells.max()) + 1
    P = J.shape[1]
    Js = J[:3 * m].reshape(m, 3, P)
    U = np.zeros((n_blocks, n_cells, P, 2))
    np.add.at(U, (np.arange(m) // block, cells), np.einsum("nki,nkp->nip", Js, g[:m]))
    counts = np.bincount(cells, minlength=n_cells).astype(float)
    score = np.zeros((n_cells, 2))
    np.add.at(score, cells, np.einsum("nkp,nk->np", g[:m], res[:3 * m].reshape(m, 3)))
    return U, counts, score


SPLITS_PER_BLOCK = 4  # candidate splits per block of the covariance: a change mid-block is
# placed within a quarter of it (a block split across a change dilutes the step)
MIN_BEFORE_SPLITS = 1  # the fewest split steps before a candidate
MIN_AFTER_BLOCKS = 3  # the fewest blocks after it
DELTA_PRIOR = 0.01  # the change's prior 1-sigma (m, rad): keeps what no side pins solvable


@dataclass
class _Candidate:
    k: int  # the split step: the change is before step k's first sample
    d2: float
    gain: float  # the residuals' reduction: where the change fits best
    step: np.ndarray  # (15,): the whole fit's parameters' and the change's Gauss-Newton step


class _Scan:
    """The grasp test's sums over steps of samples, and the candidates' statistics."""

    def __init__(self, J: np.ndarray, res: np.ndarray, step_n: int, n_steps: int,
                 prior: np.ndarray | None = None) -> None:
        m = n_steps * step_n * 3
        self.P = P = J.shape[1]  # the whole fit's parameters the test re-fits: 9, or 11
        Jb = J[:m].reshape(n_steps, step_n * 3, P)
        self.Jb = Jb
        # information a prior adds per unit of k^2 (the shared parameters')
        self.prior = np.zeros(P) if prior is None else prior
        self.Hb = np.einsum("bki,bkj->bij", Jb, Jb)
        self.gb = np.einsum("bki,bk->bi", Jb, res[:m].reshape(n_steps, step_n * 3))
        self.H = self.Hb.sum(axis=0)
        self.tail_H = np.cumsum(self.Hb[::-1], axis=0)[::-1]  # sum over steps b >= k
        self.tail_g = np.cumsum(self.gb[::-1], axis=0)[::-1]
        self.K_all = self.tail_K = None
        self.cells = None

    def consider(self, Kb: np.ndarray) -> None:
        """What the unknowns no fit estimates do to each step's score (n_steps, 9, P)."""
        self.K_all = Kb.sum(axis=0)
        self.tail_K = np.cumsum(Kb[::-1], axis=0)[::-1]

    def cell_biases(self, U: np.ndarray, counts: np.ndarray, score: np.ndarray,
                    Kc: np.ndarray | None, bias_m: float) -> None:
        self.cells = (U.sum(axis=0), np.cumsum(U[::-1], axis=0)[::-1], counts, score, Kc,
                      bias_m)

    def candidate(self, k: int, k2: float) -> _Candidate | None:
        P = self.P
        Ht = self.tail_H[k]
        H2 = np.zeros((P + 6, P + 6))
        H2[:P, :P] = self.H + np.diag(self.prior * k2)
        H2[:P, P:] = Ht[:, :6]
        H2[P:, :P] = Ht[:6, :]
        H2[P:, P:] = Ht[:6, :6]
        g2 = np.concatenate([self.tail_g[0], self.tail_g[k][:6]])
        K2 = (np.concatenate([self.K_all, self.tail_K[k][:6]])
              if self.tail_K is not None else None)
        if self.cells is not None:  # the cells' biases marginalised out (Schur complement)
            U_all, tail_U, counts, score, Kc, bias_m = self.cells
            d_inv = 1.0 / (counts + k2 / bias_m**2)  # the cells' own information, inverse
            Bc = np.concatenate([U_all, tail_U[k][:, :6]], axis=1)  # (cells, 15, 2)
            H2 = H2 - np.einsum("c,cip,cjp->ij", d_inv, Bc, Bc)
            g2 = g2 - np.einsum("c,cip,cp->i", d_inv, Bc, score)
            if K2 is not None and Kc is not None:
                K2 = K2 - np.einsum("c,cip,cpq->iq", d_inv, Bc, Kc)
        H2[P:, P:] += np.eye(6) * (k2 / DELTA_PRIOR**2)
        try:
            H2_inv = np.linalg.inv(H2)
        except np.linalg.LinAlgError:
            return None
        step = -(H2_inv @ g2)
        delta = step[P:]
        C = k2 * H2_inv[P:, P:]
        if K2 is not None:
            S = H2_inv @ K2
            C = C + S[P:] @ S[P:].T
        try:
            d2 = float(delta @ np.linalg.solve(C, delta))
        except np.linalg.LinAlgError:
            return None
        try:
            # where: the split that explains the data best (the residuals' reduction); the
            # test's C varies with the split (a roll spot on both sides shares its bias)
            gain = float(delta @ np.linalg.solve(H2_inv[P:, P:], delta))
        except np.linalg.LinAlgError:
            return None
        return _Candidate(k, d2, gain, step)


def _k2(scan: _Scan, n_blocks: int, per_block: int, gb: np.ndarray) -> float:
    """The residual variance per unit information, over whole blocks (their scores ``gb``
    summed per block hold the errors' correlation within a block)."""
    whole = n_blocks * per_block
    try:
        H_inv = np.linalg.inv(scan.Hb[:whole].sum(axis=0))
    except np.linalg.LinAlgError:
        return float("nan")
    scores = gb[:whole].reshape(n_blocks, per_block, scan.P).sum(axis=1)
    return float(np.trace(H_inv @ (scores.T @ scores)) / scan.P)


def grasp_change(whole: BatchResult, p_e: np.ndarray, R_e: np.ndarray, c: np.ndarray,
                 t: np.ndarray, phases: np.ndarray, t0: float = 0.0, block: int | None = None,
                 alpha: float = 0.01, kinematics: KinematicUncertainty | None = None,
                 q: np.ndarray | None = None, max_kinematic_samples: int = 300,
                 centroid_bias_m: float = 0.0, cell_m: float = 0.005,
                 splits_per_block: int = SPLITS_PER_BLOCK,
                 min_before: int = MIN_BEFORE_SPLITS, min_after_blocks: int = MIN_AFTER_BLOCKS,
                 depth_m: np.ndarray | None = None, depth_rel_std: float = 0.0,
                 region_m: float = 0.02, shared: np.ndarray | None = None,
                 shared_std: tuple[float, ...] = ()) -> GraspChange:
    """Test the samples (time order; ``c`` with the tip's radius added) for a change of the
    grasp, around the whole fit ``whole`` (which used the samples ``whole.used_idx``), in
    blocks of ``block`` used samples (default: the whole fit's), each split
    ``splits_per_block`` times; at least ``min_before`` splits' samples before a candidate and
    ``min_after_blocks`` blocks' after it; ``depth_m`` (each sample's foam depth) is known to a
    relative ``depth_rel_std``. ``shared`` (N, 3, E): each contact's world shift per unit of
    the whole fit's further parameters (the sensor's delay, the pitch scale), re-fitted with
    the change and the same before and after it, with prior 1-sigmas ``shared_std``: left
    fixed at the whole fit's values, they keep the share of a slip they took up (a 0.25 mm
    step in EP3 fitted as 3.8 ms of delay scored 19 against a threshold of 26)."""
    idx = whole.used_idx if whole.used_idx is not None else np.arange(len(c))
    block = block or whole.block_samples
    p_e, R_e, c, t, phases = p_e[idx], R_e[idx], c[idx], t[idx], phases[idx]
    q = q[idx] if q is not None else None
    step_n = max(1, block // splits_per_block)  # samples per split step
    per_block = block // step_n
    n_steps = len(c) // step_n
    n_blocks = n_steps // per_block
    min_after = min_after_blocks * per_block
    if n_blocks < 2 or n_steps < min_before + min_after:
        return GraspChange(False, 0.0, float("inf"), 0)
    th = np.concatenate([np.zeros(3), whole.r_es, whole.tip_world])
    R = whole.e_R_s
    world = p_e + np.einsum("nij,nj->ni", R_e, whole.r_es + c @ R.T)
    res = (world - whole.tip_world).ravel()
    J = _jacobian(th, R, p_e, R_e, c)  # columns: rotation, translation, tip
    prior = None
    if shared is not None:
        J = np.hstack([J, shared[idx].reshape(3 * len(idx), -1)])
        prior = np.concatenate([np.zeros(9), 1.0 / np.asarray(shared_std, float) ** 2])
    scan = _Scan(J, res, step_n, n_steps, prior)
    m = n_steps * step_n
    k2 = _k2(scan, n_blocks, per_block, scan.gb)
    if not np.isfinite(k2):
        return GraspChange(False, 0.0, float("inf"), 0)
    # the unknowns no fit estimates, as consider terms: per step their effect on the score
    # (n_steps, 9, P) and per cell on its bias's score (cells, 2, P)
    Ks: list[np.ndarray] = []
    Kcs: list[np.ndarray] = []
    cells = _cells(c[:m], cell_m) if centroid_bias_m > 0 else None
    n_cells = int(cells.max()) + 1 if cells is not None else 0
    basis = np.einsum("nij,jk->nik", R_e[:m], R[:, :2])  # world shift per unit bias (x, y)
    P = J.shape[1]
    Jn = J.reshape(-1, 3, P)[:m]
    if kinematics is not None and q is not None and kinematics.active:
        # the arm's stated inaccuracy, from a spread subset of samples
        sub = np.linspace(0, m - 1, min(m, max_kinematic_samples)).astype(int)
        G = kinematics.point_sensitivity(q[sub], whole.r_es + c[sub] @ R.T)  # (M, 3, P)
        scale = m / len(sub)
        Kb = np.zeros((n_steps, P, G.shape[2]))
        np.add.at(Kb, sub // step_n, np.einsum("mki,mkp->mip", Jn[sub], G) * scale)
        Ks.append(Kb)
        if cells is not None:
            Kc = np.zeros((n_cells, 2, G.shape[2]))
            np.add.at(Kc, cells[sub], np.einsum("mkp,mkq->mpq", basis[sub], G) * scale)
            Kcs.append(Kc)
    if depth_rel_std > 0 and depth_m is not None:
        # the foam's compliance, known to depth_rel_std: the tip's depth is off by that share
        # of it along the normal (a hold at another force than a slide's looks like a step
        # along the normal), and by as much again, independently, in each region_m square
        depth = depth_m[idx][:m]
        normal = np.einsum("nij,j->ni", R_e[:m], R[:, 2])
        region = _cells(c[:m], region_m)
        G = np.zeros((m, 3, 1 + int(region.max()) + 1))
        G[:, :, 0] = normal * (depth * depth_rel_std)[:, None]
        G[np.arange(m), :, 1 + region] = normal * depth_rel_std * float(np.median(depth))
        Kb = np.zeros((n_steps, P, G.shape[2]))
        np.add.at(Kb, np.arange(m) // step_n, np.einsum("mki,mkp->mip", Jn, G))
        Ks.append(Kb)
        if cells is not None:  # along the normal: no cell's bias (in the pad's plane) sees it
            Kcs.append(np.zeros((n_cells, 2, G.shape[2])))
    if Ks:
        scan.consider(np.concatenate(Ks, axis=2))
    # the centroid's bias depends on where the contact is on the pad (the taxels' gain
    # pattern): the same spot has the same bias before and after a change. So each cell's bias
    # is a parameter of both fits, with the profile's figure as its prior: a change is judged
    # by what the data show at the same spots (the rolls' on both sides of a slip in EP3), not
    # by slides over other cells that only their biases could tell apart
    if cells is not None:
        U, counts, score = _cell_terms(J, res, basis, cells, n_steps, step_n)
        scan.cell_biases(U, counts, score, np.concatenate(Kcs, axis=2) if Kcs else None,
                         centroid_bias_m)
    ks = range(min_before, n_steps - min_after + 1)
    n_cand = len(ks)
    threshold = float(chdtri(6, alpha / max(1, n_cand)))  # chi2(6).isf, family-wise (Bonferroni)

    def scan_all(k2: float) -> list[_Candidate]:
        return [row for row in (scan.candidate(k, k2) for k in ks) if row is not None]

    tested = scan_all(k2)
    if tested:
        # the residual level under the change that fits best: a slip's own misfit is no
        # noise, and left in it hides the slip (the scores lose the 6 degrees of freedom the
        # change took from the blocks)
        fit = max(tested, key=lambda row: row.gain)
        Jr = scan.Jb.reshape(-1, P)
        moved = Jr @ fit.step[:P]
        moved[3 * fit.k * step_n:] += Jr[3 * fit.k * step_n:, :6] @ fit.step[P:]
        r2 = res[:3 * m] + moved
        gb2 = np.einsum("bki,bk->bi", scan.Jb, r2.reshape(n_steps, step_n * 3))
        k2_alt = _k2(scan, n_blocks, per_block, gb2) * (P * n_blocks) / (P * n_blocks - 6)
        if np.isfinite(k2_alt) and k2_alt < k2:
            tested = scan_all(k2_alt) or tested
    if not tested:
        return GraspChange(False, 0.0, threshold, n_cand)
    best = max(tested, key=lambda row: row.d2)
    found = best.d2 > threshold
    out = GraspChange(found, max(best.d2, 0.0), threshold, n_cand)
    where = max((row for row in tested if row.d2 > threshold or not found),
                key=lambda row: row.gain)
    if found:
        i = where.k * step_n
        out.t = float(t[i])
        out.t_rel_s = float(t[i] - t0)
        out.phase_before, out.phase_after = str(phases[i - 1]), str(phases[i])
        # small angles about the flange's axes, and the sensor origin's shift
        out.delta_rotation_rad = float(np.linalg.norm(where.step[P:P + 3]))
        out.delta_translation_m = float(np.linalg.norm(where.step[P + 3:P + 6]))
    return out
