"""Batch refinement of e_T_s over every contact sample: the exact point-contact constraint.

Each sample i gives the flange pose ``g_T_e,i`` (forward kinematics of the
measured joints) and the contact ``c_i = (x, y, -compliance * f)`` in the
sensor frame (the tip sits that deep in the foam). The object's tip is a
sphere of radius rho (0: a point) with a fixed centre p; the pad meets it one
radius from the centre along the pad's normal, so the centre sits at
``c_i + rho e_z`` in the sensor frame and

    res_i = p_e,i + R_e,i (r_es + e_R_s (c_i + rho e_z)) - p  = 0.

Unknowns: a small rotation ``phi`` with ``e_R_s = exp(phi) e_R_s0`` (about the
flange's axes), ``r_es``, and the nuisance ``p``. Slides (EP1, EP2) fix e_R_s;
rolls (EP3) separate r_es from p. Solved with ``scipy.optimize.least_squares``
(soft-L1 loss, so a stray centroid does not pull the answer) with the
analytic Jacobian; the covariance is ``s^2 (J^T J)^-1`` with s^2 the residual
variance, marginalised to the six tool parameters in REP-103 order
(x, y, z, rotX, rotY, rotZ).

Consider-covariance: what the fit cannot know is pushed through its normal
equations, ``d_theta = -(J^T J)^-1 J^T G d_kappa`` for residual sensitivities
G per 1-sigma of each unknown: the tip radius' uncertainty and, when given,
the arm's kinematic parameters (:mod:`tactcal.estimators.kinematic_error`), the
foam's compliance and the delay between a contact and the flange pose it is
paired with (a constant transport delay no timestamp shows).
Their covariance ``S S^T`` is added to the frame's, and the part of G the fit
cannot absorb, ``G - J S``, adds to the residual level the noise model
predicts (``expected_rms_kinematic_m``).

The sensor's delay: a frame stamped t shows the pad as it was at ``t - d``
(a moving average in the module's firmware, its transfer: no clock shows
it). With the sample times given, ``d`` is a tenth parameter: the pose a
contact is paired with is the flange's at ``t_i - d`` (interpolated between
the samples around it), linearised about the current estimate by the
velocity of the flange-carried contact point in the pad's plane (along the
normal the contact is the foam's depth, whose error moves with the force
servo's ringing: see ``_delay_column``). Slides, where that velocity is
large and changes direction, pin it; it has its own 1-sigma and its
uncertainty is in the frame's covariance (the frame's 6 x 6 is marginal over
it). A very weak prior (one sample's worth) keeps a run without slides
solvable.

The taxel pitch: a pad whose real pitch is the profile's times ``1 + k`` puts
every contact ``1 / (1 + k)`` of the way from the pad's centre it really is.
``s`` (the eleventh parameter) scales the contacts' pad coordinates,
``c_xy (1 + s)``; slides over the pad pin it (the flange's travel against the
contact's), rolls on one spot do not. It is fitted with the frame, so the
frame's 6 x 6 is marginal over it too (a weak prior of 5 % keeps it solvable).

Excitation: for each primitive the Fisher information of its own rows, with p
marginalised out (Schur complement), tells how well it pins the tool; its
smallest eigenvalues in the rotation and translation blocks are reported and
a weak total excitation raises a warning.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from tactcal.estimators.diagnosis import residual_structure
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.frames import exp_so3


@dataclass
class BatchResult:
    e_R_s: np.ndarray
    r_es: np.ndarray
    tip_world: np.ndarray
    covariance: np.ndarray  # 6 x 6, (x, y, z, rotX, rotY, rotZ)
    rms_m: float
    n_samples: int
    residuals_m: np.ndarray  # per used sample, norm
    excitation: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    # the residual rms the arm's stated kinematic inaccuracy alone should leave (m)
    expected_rms_kinematic_m: float = 0.0
    used_idx: np.ndarray | None = None  # which of the given samples the fit used
    block_samples: int = 100  # of the used samples, per block of the cluster-robust covariance
    # set by the consistency check: the fit uses only the samples from this time on
    used_from_t: float | None = None
    expected_rms_m: float = 0.0  # the residual rms the noise model predicts (all sources)
    consistency: dict = field(default_factory=dict)  # the grasp-change test's figures
    # the share of the residual each unmodelled cause's signature explains (diagnosis)
    structure: dict = field(default_factory=dict)
    refusal: str | None = None  # why the data do not support this frame (None: they do)
    faulty_taxels: str = ""  # the dead or hot taxels whose contacts were left out, said
    # the sensor's delay behind the robot's clock, fitted (s) and its 1-sigma (None: not fitted)
    sensor_delay_s: float = 0.0
    sensor_delay_std_s: float | None = None
    # the taxel pitch's relative error s (contacts scaled by 1 + s) and its 1-sigma (None: not
    # fitted)
    pitch_scale: float = 0.0
    pitch_scale_std: float | None = None


def _residuals(theta: np.ndarray, R0: np.ndarray, p_e: np.ndarray, R_e: np.ndarray,
               c: np.ndarray) -> np.ndarray:
    R = exp_so3(theta[:3]) @ R0
    x = theta[3:6] + c @ R.T  # r + R c, per sample (N, 3)
    world = p_e + np.einsum("nij,nj->ni", R_e, x)
    return (world - theta[6:9]).ravel()


def _jacobian(theta: np.ndarray, R0: np.ndarray, p_e: np.ndarray, R_e: np.ndarray,
              c: np.ndarray) -> np.ndarray:
    R = exp_so3(theta[:3]) @ R0
    Rc = c @ R.T
    n = len(c)
    J = np.empty((n, 3, 9))
    # d(exp(phi) R c)/dphi = -[R c]x  (left perturbation, first order)
    S = np.zeros((n, 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -Rc[:, 2], Rc[:, 1]
    S[:, 1, 0], S[:, 1, 2] = Rc[:, 2], -Rc[:, 0]
    S[:, 2, 0], S[:, 2, 1] = -Rc[:, 1], Rc[:, 0]
    J[:, :, 0:3] = -np.einsum("nij,njk->nik", R_e, S)
    J[:, :, 3:6] = R_e
    J[:, :, 6:9] = -np.eye(3)
    return J.reshape(n * 3, 9)


def _sandwich(J: np.ndarray, res: np.ndarray, block: int,
              ridge: np.ndarray | None = None) -> np.ndarray:
    """Cluster-robust covariance of a least-squares fit, clusters = blocks of ``block`` samples
    (``ridge``: a prior's information, added to the diagonal of ``J^T J``)."""
    H = J.T @ J
    if ridge is not None:
        H = H + np.diag(ridge)
    try:
        H_inv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return np.full((J.shape[1], J.shape[1]), np.inf)
    rows = 3 * block
    n_blocks = max(1, len(res) // rows)
    scores = np.array([J[b * rows:(b + 1) * rows].T @ res[b * rows:(b + 1) * rows]
                       for b in range(n_blocks)])
    B = scores.T @ scores * (n_blocks / max(1, n_blocks - 1))  # small-sample correction
    return H_inv @ B @ H_inv


def _marginal_info(J: np.ndarray) -> np.ndarray:
    """Information of the 6 tool parameters with the tip position marginalised out."""
    H = J.T @ J
    A, B, C = H[:6, :6], H[:6, 6:], H[6:, 6:]
    return A - B @ np.linalg.pinv(C) @ B.T


def excitation(J: np.ndarray, sigma: float) -> dict:
    """Smallest achievable standard deviations (rad, m) from an information matrix."""
    info = _marginal_info(J)  # parameter order: rotation (0:3), translation (3:6)
    rot = np.linalg.eigvalsh(info[:3, :3])
    tra = np.linalg.eigvalsh(info[3:, 3:])
    # information per unit noise; std of the worst direction if the other block were known
    s2 = sigma * sigma
    worst_rot = float(np.sqrt(s2 / rot[0])) if rot[0] > 1e-300 else float("inf")
    worst_tra = float(np.sqrt(s2 / tra[0])) if tra[0] > 1e-300 else float("inf")
    ev = np.linalg.eigvalsh(info)
    cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
    return {"min_info_rotation": float(rot[0]), "min_info_translation": float(tra[0]),
            "worst_std_rotation_rad": worst_rot, "worst_std_translation_m": worst_tra,
            "condition": cond}


def _delay_sensitivity(full: tuple, idx: np.ndarray, x_e: np.ndarray,
                       max_gap_s: float = 0.05) -> np.ndarray:
    """(M, 3): how the world contact of samples ``idx`` moves per second of error in the time
    its flange pose is taken at: the flange-carried point's velocity, from the neighbouring
    samples (zero where they are further apart than ``max_gap_s``: another phase)."""
    p_e, R_e, t = full
    n = len(t)
    a, b = np.clip(idx - 1, 0, n - 1), np.clip(idx + 1, 0, n - 1)
    dt = t[b] - t[a]
    ok = (dt > 0) & (dt < max_gap_s)
    dt = np.where(ok, dt, 1.0)
    v = (p_e[b] - p_e[a]) / dt[:, None] + np.einsum("nij,nj->ni", R_e[b] - R_e[a], x_e) \
        / dt[:, None]
    return v * ok[:, None]

DELAY_PRIOR_S = 0.05  # the delay's prior 1-sigma: worth one sample, it only keeps H invertible
DELAY_PRIOR_SIGMA_M = 1e-4  # ... of one sample's residual scale
SCALE_PRIOR = 0.05  # the pitch scale's prior 1-sigma, as weak
PAD_XY = np.array([1.0, 1.0, 0.0])  # the components of a contact the pitch scales
SAMPLE_GAP_S = 0.05  # samples further apart are not neighbours (another phase, a lost contact)


def pose_rates(p_e: np.ndarray, R_e: np.ndarray, t: np.ndarray, half: int = 3,
               max_gap_s: float = SAMPLE_GAP_S) -> tuple[np.ndarray, np.ndarray]:
    """(dp_e/dt (N, 3), dR_e/dt (N, 3, 3)) at each sample: a central difference over ``half``
    samples each side (1 where fewer are at hand, one-sided at the ends of a stretch of
    samples; zero for a lone sample)."""
    n = len(t)
    i = np.arange(n)
    pd, Rd = np.zeros_like(p_e), np.zeros_like(R_e)
    done = np.zeros(n, bool)
    for lo, hi in ((half, half), (1, 1), (0, 1), (1, 0)):
        a, b = np.clip(i - lo, 0, n - 1), np.clip(i + hi, 0, n - 1)
        dt = t[b] - t[a]
        ok = ~done & (b - a == lo + hi) & (dt > 0) & (dt < max_gap_s)
        pd[ok] = (p_e[b] - p_e[a])[ok] / dt[ok, None]
        Rd[ok] = (R_e[b] - R_e[a])[ok] / dt[ok, None, None]
        done |= ok
    return pd, Rd


def poses_at(p_e: np.ndarray, R_e: np.ndarray, t: np.ndarray, delay_s: float,
             rates: tuple[np.ndarray, np.ndarray] | None = None,
             max_gap_s: float = SAMPLE_GAP_S) -> tuple[np.ndarray, np.ndarray]:
    """The flange poses at ``t - delay_s``: interpolated between the samples around that time
    (linear in position, along the geodesic in rotation), or moved along the pose's rate where
    no neighbours are (the ends of a stretch of samples)."""
    if delay_s == 0.0:
        return p_e, R_e
    n = len(t)
    tq = t - delay_s
    j = np.searchsorted(t, tq, side="right")
    a, b = np.clip(j - 1, 0, n - 1), np.clip(j, 0, n - 1)
    span = t[b] - t[a]
    ok = (j > 0) & (j < n) & (span > 0) & (span < max_gap_s)
    s = np.where(ok, (tq - t[a]) / np.where(span > 0, span, 1.0), 0.0)
    P = p_e[a] + s[:, None] * (p_e[b] - p_e[a])
    rel = Rotation.from_matrix(np.einsum("nji,njk->nik", R_e[a], R_e[b])).as_rotvec()
    Rm = np.einsum("nij,njk->nik", R_e[a], Rotation.from_rotvec(rel * s[:, None]).as_matrix())
    if not ok.all():
        pd, Rd = rates if rates is not None else pose_rates(p_e, R_e, t)
        w = np.einsum("nji,njk->nik", R_e, Rd)  # R^T dR/dt: the body rate, skew
        rv = np.stack([w[:, 2, 1] - w[:, 1, 2], w[:, 0, 2] - w[:, 2, 0],
                       w[:, 1, 0] - w[:, 0, 1]], axis=1) * 0.5 * -delay_s
        bad = ~ok
        P[bad] = p_e[bad] - delay_s * pd[bad]
        Rm[bad] = np.einsum("nij,njk->nik", R_e[bad], Rotation.from_rotvec(rv[bad]).as_matrix())
    return P, Rm


def _delay_column(theta: np.ndarray, R0: np.ndarray, c: np.ndarray, pd: np.ndarray,
                  Rd: np.ndarray, R_e: np.ndarray) -> np.ndarray:
    """(N, 3): the world contact's change per second more of delay, ``-(dp_e + dR_e x)``, in
    the pad's plane. Along the normal the contact is the foam's depth, from the force through
    a compliance known to 10 % and stiffening beyond it; a late force reading makes the force
    servo ring, so that depth error moves with the normal velocity and would pull the delay
    (19 ms fitted as 29 ms on a stiffening foam)."""
    R = exp_so3(theta[:3]) @ R0
    v = -(pd + np.einsum("nij,nj->ni", Rd, theta[3:6] + c @ R.T))
    n = np.einsum("nij,j->ni", R_e, R[:, 2])
    return v - np.sum(v * n, axis=1)[:, None] * n


PRIOR_ROWS = 2  # the delay's and the pitch scale's prior rows, after the samples' rows


def _residuals_delay(theta: np.ndarray, R0: np.ndarray, p_e: np.ndarray, R_e: np.ndarray,
                     c: np.ndarray, pd: np.ndarray, Rd: np.ndarray, shift_s: float,
                     prior_w: tuple[float, float]) -> np.ndarray:
    """The residuals with a 10th parameter, the delay beyond ``shift_s`` (the poses are the
    flange's at ``t - shift_s``), linear in it, and an 11th, the pitch scale (contacts
    ``c_xy (1 + s)``); then the priors' rows."""
    cs = c + theta[10] * (c * PAD_XY)
    res = _residuals(theta[:9], R0, p_e, R_e, cs).reshape(-1, 3)
    res = res + theta[9] * _delay_column(theta, R0, cs, pd, Rd, R_e)
    return np.concatenate([res.ravel(), [prior_w[0] * (shift_s + theta[9]),
                                         prior_w[1] * theta[10]]])


def _jacobian_delay(theta: np.ndarray, R0: np.ndarray, p_e: np.ndarray, R_e: np.ndarray,
                    c: np.ndarray, pd: np.ndarray, Rd: np.ndarray, shift_s: float,
                    prior_w: tuple[float, float]) -> np.ndarray:
    n = len(c)
    d = theta[9]
    cs = c + theta[10] * (c * PAD_XY)
    J = np.zeros((3 * n + PRIOR_ROWS, 11))
    # the delay's term turns R_e into R_e - d dR_e for the contact's flange-frame point
    Rd_e = R_e - d * Rd
    J[:3 * n, :9] = _jacobian(theta[:9], R0, p_e, Rd_e, cs)
    J[:3 * n, 9] = _delay_column(theta, R0, cs, pd, Rd, R_e).ravel()
    R = exp_so3(theta[:3]) @ R0
    J[:3 * n, 10] = np.einsum("nij,nj->ni", Rd_e, (c * PAD_XY) @ R.T).ravel()
    J[3 * n, 9], J[3 * n + 1, 10] = prior_w
    return J


def solve_delay(R0: np.ndarray, r0: np.ndarray, p_e: np.ndarray, R_e: np.ndarray,
                c: np.ndarray, t: np.ndarray, idx: np.ndarray, loss_scale_m: float = 0.0005,
                prior_s: float = DELAY_PRIOR_S, iterations: int = 5,
                ) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, tuple]:
    """(theta (11: the 9, the delay beyond the last re-pairing, the pitch scale), the delay
    (s), the poses of samples ``idx`` at their times minus it, and the pose rates there) for
    all samples' poses ``p_e, R_e`` at ``t`` and the used samples' contacts ``c`` (with the
    tip's radius): the fit with the delay, re-paired at each estimate so that the
    linearisation only covers what is left."""
    rates = pose_rates(p_e, R_e, t)
    pd, Rd = rates[0][idx], rates[1][idx]
    prior_w = (DELAY_PRIOR_SIGMA_M / prior_s, DELAY_PRIOR_SIGMA_M / SCALE_PRIOR)
    shift = 0.0
    theta = None
    P, Rm = p_e[idx], R_e[idx]
    for _ in range(iterations):
        if theta is None:
            tip0 = np.mean(P + np.einsum("nij,nj->ni", Rm, r0 + c @ R0.T), axis=0)
            theta = np.concatenate([np.zeros(3), r0, tip0, [0.0, 0.0]])
        else:
            theta = theta.copy()
            theta[9] = 0.0
        sol = least_squares(_residuals_delay, theta, jac=_jacobian_delay,
                            args=(R0, P, Rm, c, pd, Rd, shift, prior_w), loss="soft_l1",
                            f_scale=loss_scale_m, x_scale="jac", method="trf", xtol=1e-12,
                            ftol=1e-12, gtol=1e-12, max_nfev=200)
        theta = sol.x
        step = float(theta[9])
        if abs(step) < 2e-5 or not np.isfinite(step):
            break
        shift += step
        P, Rm = poses_at(p_e, R_e, t, shift, rates)
        P, Rm = P[idx], Rm[idx]
    return theta, shift + float(theta[9]), P, Rm, (pd, Rd, shift, prior_w)


STRUCTURE_SAMPLES = 2000  # evenly spread samples the residual's structure is judged on
BLOCK_S = 1.2  # successive samples share their errors over about this long (taxel, foam)


def block_samples(t: np.ndarray | None, idx: np.ndarray, minimum: int = 100,
                  block_s: float = BLOCK_S) -> int:
    """Samples per block of the cluster-robust covariance and of the grasp test: at least
    ``minimum`` and at least ``block_s`` of the used samples' time. Blocks shorter than the
    errors' correlation time count correlated errors as independent: an overconfident
    covariance and false grasp-change alarms (a short run uses nearly every sample)."""
    if t is None or len(idx) < 2:
        return minimum
    spacing = float(np.median(np.diff(t[idx])))
    if not spacing > 0:
        return minimum
    return max(minimum, int(np.ceil(block_s / spacing)))


def solve(R0: np.ndarray, r0: np.ndarray, p_e: np.ndarray, R_e: np.ndarray, c: np.ndarray,
          loss_scale_m: float = 0.0005) -> np.ndarray:
    """The least-squares parameters (phi, r_es, p) for samples whose contacts ``c`` already
    carry the tip's radius; ``e_R_s = exp(phi) R0``."""
    tip0 = np.mean(p_e + np.einsum("nij,nj->ni", R_e, r0 + c @ R0.T), axis=0)
    theta0 = np.concatenate([np.zeros(3), r0, tip0])
    sol = least_squares(_residuals, theta0, jac=_jacobian, args=(R0, p_e, R_e, c),
                        loss="soft_l1", f_scale=loss_scale_m, x_scale="jac", method="trf",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    return sol.x


def consider(J: np.ndarray, G: np.ndarray,
             ridge: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(S, leftover) for residual sensitivities G (rows as J's, one column per 1-sigma unknown):
    the parameters move by ``-S d_kappa``, the residuals by ``leftover d_kappa``. Rows of an
    evenly spread subset of the samples stand for all of them (``ridge``: a prior's
    information on the diagonal, scaled to the rows given)."""
    H = J.T @ J
    if ridge is not None:
        H = H + np.diag(ridge)
    try:
        S = np.linalg.solve(H, J.T @ G)
    except np.linalg.LinAlgError:
        S = np.full((J.shape[1], G.shape[1]), np.inf)
    return S, G - J @ S  # the J^T G sum and H both grow with the samples: S needs no scale


def refine(R0: np.ndarray, r0: np.ndarray, p_e: np.ndarray, R_e: np.ndarray, c: np.ndarray,
           phases: np.ndarray | None = None, loss_scale_m: float = 0.0005,
           max_samples: int = 6000, block: int = 100, max_std_m: float = 2e-4,
           max_std_rad: float = 1e-3, radius_m: float = 0.0, radius_std_m: float = 0.0,
           q: np.ndarray | None = None, kinematics: KinematicUncertainty | None = None,
           max_kinematic_samples: int = 300, depth_rel_std: float = 0.0,
           t: np.ndarray | None = None, delay_std_s: float = 0.0,
           region_m: float = 0.02, fit_delay: bool = False) -> BatchResult:
    """Refine (e_R_s, r_es) from N samples: p_e (N,3), R_e (N,3,3), c (N,3); a sphere tip of
    ``radius_m`` (1-sigma ``radius_std_m``); the foam depth ``-c_z`` known to a relative
    ``depth_rel_std``; with ``q`` (N, n) and ``kinematics`` the arm's kinematic uncertainty
    enters the covariance too; with the sample times ``t`` (N,) and ``fit_delay``, the
    sensor's delay is fitted (``BatchResult.sensor_delay_s``); without ``fit_delay``, a
    constant error of ``delay_std_s`` in the time each contact is paired with its flange pose
    is a consider term."""
    n = len(c)
    if n < 30:
        raise ValueError(f"batch refinement needs at least 30 contact samples, got {n}")
    idx = np.linspace(0, n - 1, min(n, max_samples)).astype(int)
    block = block_samples(t, idx, block)
    depth = -c[idx, 2]  # the tip's depth in the foam
    full = (p_e, R_e, t)
    c = c[idx] + np.array([0.0, 0.0, radius_m])
    phases = phases[idx] if phases is not None else None
    fit_delay = fit_delay and t is not None
    ridge = None
    delay, delay_args = 0.0, None
    if fit_delay:
        th, delay, p_e, R_e, delay_args = solve_delay(R0, r0, p_e, R_e, c, t, idx, loss_scale_m)
        pd, Rd, shift, prior_w = delay_args
        res = _residuals_delay(th, R0, p_e, R_e, c, pd, Rd, shift, prior_w)[:-PRIOR_ROWS]
        res = res.reshape(-1, 3)
        J = _jacobian_delay(th, R0, p_e, R_e, c, pd, Rd, shift, prior_w)[:-PRIOR_ROWS]
        ridge = np.zeros(11)
        ridge[9], ridge[10] = prior_w[0] ** 2, prior_w[1] ** 2
        # from here on the contacts are where the fitted pitch puts them
        c = c + th[10] * (c * PAD_XY)
    else:
        p_e, R_e = p_e[idx], R_e[idx]
        th = solve(R0, r0, p_e, R_e, c, loss_scale_m)
        res = _residuals(th, R0, p_e, R_e, c).reshape(-1, 3)
        J = _jacobian(th, R0, p_e, R_e, c)
    R = exp_so3(th[:3]) @ R0
    structure = {}
    if t is not None and phases is not None:
        sub = np.linspace(0, len(c) - 1, min(len(c), STRUCTURE_SAMPLES)).astype(int)
        rows = (3 * sub[:, None] + np.arange(3)).ravel()
        rates = pose_rates(full[0], full[1], t)
        v = rates[0][idx[sub]] + np.einsum("nij,nj->ni", rates[1][idx[sub]],
                                            th[3:6] + c[sub] @ R.T)
        structure = residual_structure(res[sub], J[rows], R_e[sub], R, c[sub], v,
                                       phases[sub] == "ep3")
    dof = max(1, res.size - J.shape[1])
    s2 = float(np.sum(res**2) / dof)
    # Successive samples share their errors (a centroid bias lasts while the contact stays on a
    # taxel, a fixed-pattern gain error while it stays in a region), so the white-noise
    # covariance s^2 (J^T J)^-1 is far too confident. Use the cluster-robust ("sandwich")
    # covariance over contiguous blocks of samples instead: H^-1 (sum_b g_b g_b^T) H^-1, with
    # g_b = J_b^T res_b the block's score; it holds whatever the correlation inside a block.
    cov9 = _sandwich(J, res.ravel(), block, ridge)
    # the tip's radius: the sphere's centre moves along the pad's normal (R e_z in the flange)
    # and a foam compliance off by a factor moves it by that share of each sample's depth (the
    # force varies over the pad: not a constant, it can tilt the frame)
    normal_w = np.einsum("nij,j->ni", R_e, R[:, 2])
    for G1 in (normal_w * radius_std_m, normal_w * (depth * depth_rel_std)[:, None]):
        if np.any(G1):
            S, _ = consider(J, G1.reshape(-1, 1), ridge)
            cov9 = cov9 + S @ S.T
    # ... and foam is not uniform (thickness, stiffness, its hysteresis with the slide's
    # direction): an independent depth error of the same size in each region_m square of the
    # pad, which tilts the frame where a slide crosses regions of different depth error
    if depth_rel_std > 0 and region_m > 0:
        ij = np.floor(c[:, :2] / region_m).astype(int)
        ij -= ij.min(axis=0)
        region = ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1]
        sd = depth_rel_std * float(np.median(depth))
        G3 = np.zeros((len(c), 3, int(region.max()) + 1))
        G3[np.arange(len(c)), :, region] = normal_w * sd
        S, _ = consider(J, G3.reshape(-1, G3.shape[2]), ridge)
        cov9 = cov9 + S @ S.T
    if delay_std_s > 0 and t is not None and not fit_delay:
        G1 = _delay_sensitivity(full, idx, th[3:6] + c @ R.T) * delay_std_s
        S, _ = consider(J, G1.reshape(-1, 1))
        cov9 = cov9 + S @ S.T
    kin_ms = 0.0
    if kinematics is not None and q is not None and kinematics.active:
        sub = np.linspace(0, len(idx) - 1, min(len(idx), max_kinematic_samples)).astype(int)
        x_e = th[3:6] + c[sub] @ R.T  # the contact (sphere centre) in the flange frame
        G = kinematics.point_sensitivity(q[idx][sub], x_e).reshape(-1, kinematics.n_params)
        kin_rows = (3 * sub[:, None] + np.arange(3)).ravel()
        S, left = consider(J[kin_rows], G,
                           None if ridge is None else ridge * (len(sub) / len(idx)))
        cov9 = cov9 + S @ S.T
        kin_ms = float(np.sum(left**2) / len(sub))
    # reorder (rot, trans) -> REP-103 (trans, rot); the frame's 6 x 6 is marginal over the
    # tip, the delay and the pitch
    order = [3, 4, 5, 0, 1, 2]
    cov = cov9[np.ix_(order, order)]
    delay_std = float(np.sqrt(max(cov9[9, 9], 0.0))) if fit_delay else None
    scale_std = float(np.sqrt(max(cov9[10, 10], 0.0))) if fit_delay else None
    cov = 0.5 * (cov + cov.T)
    sigma = np.sqrt(s2)
    exc: dict = {"all": excitation(J, sigma)}
    if phases is not None:
        rows = np.repeat(phases, 3)
        for name in dict.fromkeys(phases):
            exc[str(name)] = excitation(J[rows == name], sigma)
    warnings = []
    tot = exc["all"]
    if tot["worst_std_translation_m"] > max_std_m:
        warnings.append("weak excitation: the rolls did not pin every direction of the "
                        f"translation (worst {tot['worst_std_translation_m'] * 1000:.2f} mm); "
                        "repeat with larger EP3 rolls (ep3.period_s, ep3.amplitude_rad_s)")
    if tot["worst_std_rotation_rad"] > max_std_rad:
        warnings.append("weak excitation: the slides did not pin the rotation (worst "
                        f"{np.degrees(tot['worst_std_rotation_rad']):.3f} deg); repeat with "
                        "longer EP1/EP2 slides")
    return BatchResult(e_R_s=R, r_es=th[3:6].copy(), tip_world=th[6:9].copy(), covariance=cov,
                       rms_m=float(np.sqrt(np.mean(np.sum(res**2, axis=1)))), n_samples=len(c),
                       residuals_m=np.linalg.norm(res, axis=1), excitation=exc, warnings=warnings,
                       expected_rms_kinematic_m=float(np.sqrt(kin_ms)), used_idx=idx,
                       block_samples=block, sensor_delay_s=float(delay),
                       sensor_delay_std_s=delay_std,
                       pitch_scale=float(th[10]) if fit_delay else 0.0,
                       pitch_scale_std=scale_std, structure=structure)

