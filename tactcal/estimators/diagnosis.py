"""What the data say about causes the fit does not model: a mirrored or transposed taxel map,
a force reading that lags the arm, and the structure of the batch fit's residual.

A module wired with its rows (or columns) in the reverse order of the profile's map, or with
rows and columns swapped, shows every contact mirrored. One slide cannot tell: EST1 takes
the slide's observed direction as the frame's x axis, and a reflection of one line is a
rotation. The next move in another direction goes the mirror way (the contact runs away from
the goal, and the run ends as a lost contact). Over two or more directions the map from the
contact's predicted motion on the pad (the flange's, seen in the estimated sensor frame) to
its observed motion is a 2 x 2 matrix A: a rotation (det +1) for a right map, a reflection
(det -1) for a mirrored or transposed one. Which of the three it is the motion cannot tell (a
reversal of the columns is one of the rows turned half a turn about the normal, and the frame
absorbs the turn); the live view can.

A lag: along the pad's normal the contact's depth (the force through the foam's compliance)
follows the flange's travel into the tip at once, and the sensor shows it ``d`` later. The
lag that best lines the two up (their correlation, both high-passed) is the sensor's delay;
a delay makes the force servo ring, which is also what makes it plain. It needs no slide, so
it can explain an over-force early in the run, before the batch fit sees the delay.

The residual's structure: what is left after the batch fit (frame, tip, delay, pitch) is
regressed on the signature of each cause it does not model, each made orthogonal to what
the fit already absorbed; the share of the residual each explains ranks the causes. Along
the normal, growing with the distance from the pad's centre: a curved or sagging pad. In
the pad's plane, following the contact's motion (its direction: a lag that trails the
motion; its speed in the rolls: a delay that is not constant): timing. Along one taxel axis
only: the rows' and the columns' pitch off by different amounts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_SPEED_M_S = 0.005  # the contact's predicted motion on the pad: slower samples are left out
MIN_SPREAD = 0.2  # the second direction's share of the motion (eigenvalue ratio) to judge


@dataclass
class Handedness:
    det: float  # of the 2 x 2 map, predicted -> observed contact motion on the pad, scaled
    spread: float  # smaller / larger eigenvalue of the predicted motions' scatter
    samples: int

    @property
    def judged(self) -> bool:
        return self.samples >= 50 and self.spread >= MIN_SPREAD

    @property
    def mirrored(self) -> bool:
        return self.judged and self.det < -0.5


def handedness(t: np.ndarray, p_e: np.ndarray, R_e: np.ndarray, c: np.ndarray,
               ok: np.ndarray, e_R_s: np.ndarray, r_es: np.ndarray,
               max_gap_s: float = 0.05) -> Handedness:
    """The map between the contact's motion on the pad predicted from the flange's (with the
    frame ``e_R_s, r_es`` so far) and the one the taxels show, over the in-contact samples."""
    i = np.flatnonzero(ok[1:-1]) + 1
    i = i[ok[i - 1] & ok[i + 1]]
    dt = t[i + 1] - t[i - 1]
    i, dt = i[(dt > 0) & (dt < max_gap_s)], dt[(dt > 0) & (dt < max_gap_s)]
    if len(i) < 3:
        return Handedness(0.0, 0.0, 0)
    x_e = r_es + c[i] @ e_R_s.T  # the contact, a point on the tool, in the flange frame
    v = ((p_e[i + 1] - p_e[i - 1]) + np.einsum("nij,nj->ni", R_e[i + 1] - R_e[i - 1], x_e)) \
        / dt[:, None]
    # the pad moves by v over a fixed tip: the contact moves by -v, in the sensor frame
    pred = -np.einsum("ji,nj->ni", e_R_s, np.einsum("nji,nj->ni", R_e[i], v))[:, :2]
    seen = (c[i + 1, :2] - c[i - 1, :2]) / dt[:, None]
    fast = np.linalg.norm(pred, axis=1) > MIN_SPEED_M_S
    pred, seen = pred[fast], seen[fast]
    if len(pred) < 3:
        return Handedness(0.0, 0.0, int(len(pred)))
    S = pred.T @ pred
    ev = np.linalg.eigvalsh(S)
    spread = float(ev[0] / ev[1]) if ev[1] > 0 else 0.0
    try:
        A = np.linalg.solve(S, pred.T @ seen).T  # seen ~ A pred
    except np.linalg.LinAlgError:
        return Handedness(0.0, spread, int(len(pred)))
    # scaled to unit size (the root mean square of its singular values): a contact that moves
    # less than the flange's travel predicts (foam that sticks, a pitch off) is no less
    # mirrored, and a reflection is -1 whatever its scale
    size2 = float(np.sum(A**2)) / 2.0
    if not size2 > 0:
        return Handedness(0.0, spread, int(len(pred)))
    return Handedness(float(np.linalg.det(A)) / size2, spread, int(len(pred)))


MIRRORED = ("the taxel map looks mirrored: over its moves in {n} directions the contact moved "
            "on the pad as the mirror image of the flange's motion (det {det:+.2f} of the map from "
            "the one to the other, +1 for a right map). The module's rows or its columns are in "
            "the reverse order of the sensor profile's taxel_map, or rows and columns are "
            "swapped (the motion cannot tell which: they differ by a turn about the normal). "
            "Check it on `tactcal doctor --sensor URL --watch`: press near one corner and "
            "slide along the pad's edge; the lit taxels must follow your finger the same way, "
            "not the other; then fix taxel_map and calibrate again")


def mirrored_message(h: Handedness) -> str:
    return MIRRORED.format(n="two or more", det=h.det)


LEFT_HANDED = ("the taxel map looks mirrored: no right-handed frame fits the run (the batch "
               "residual is {rms:.3f} mm rms, {ratio:.0f} x the noise model's {expected:.3f} mm), "
               "and the same fit with the map's y axis reversed (its rows in the reverse order) "
               "explains it ({mirrored_rms:.3f} mm rms). The columns reversed (x) or rows and "
               "columns swapped fit it as well: they differ from the rows reversed by a turn "
               "about the pad's normal, which the frame takes up. Check it on `tactcal doctor "
               "--sensor URL --watch`: press near one corner and slide along the pad's edge, "
               "then along the other edge; the lit taxels must follow your finger the same way, "
               "not the other; then fix taxel_map (or the module's wiring) and calibrate again")


def left_handed_message(rms_m: float, expected_m: float, mirrored_rms_m: float) -> str:
    """Why a run that only a mirrored taxel map fits is refused, with the figures."""
    return LEFT_HANDED.format(rms=rms_m * 1000, ratio=rms_m / expected_m,
                              expected=expected_m * 1000, mirrored_rms=mirrored_rms_m * 1000)


LAGS_S = np.arange(-0.010, 0.0605, 0.0005)  # the lags tried
HIGH_PASS_S = 0.3  # slower changes of depth or travel (the servo's set-point) are left out
MIN_STRETCH = 50  # samples of a contiguous stretch worth lining up


@dataclass
class NormalLag:
    lag_s: float  # the sensor's readings behind the flange's travel along the normal
    correlation: float  # of the depth with the travel at that lag (0: nothing to line up)

    def plain(self, min_correlation: float = 0.8, min_lag_s: float = 0.008) -> bool:
        """A lag the data show clearly and large enough to matter to the force servo."""
        return self.correlation >= min_correlation and self.lag_s >= min_lag_s


def _high_pass(x: np.ndarray, k: int) -> np.ndarray:
    return (x - np.convolve(x, np.ones(k) / k, mode="same"))[k:-k]


def normal_lag(t: np.ndarray, p_e: np.ndarray, R_e: np.ndarray, c: np.ndarray, ok: np.ndarray,
               e_R_s: np.ndarray, r_es: np.ndarray, max_gap_s: float = 0.05) -> NormalLag:
    """The lag between the flange-carried contact's travel along the pad's normal and the
    contact's depth (``-c_z``), over the ``ok`` samples (contiguous stretches of them)."""
    i = np.flatnonzero(ok)
    if len(i) < MIN_STRETCH:
        return NormalLag(0.0, 0.0)
    t, p_e, R_e, c = t[i], p_e[i], R_e[i], c[i]
    n = np.einsum("nij,j->ni", R_e, e_R_s[:, 2]).mean(axis=0)
    n /= np.linalg.norm(n)
    x_e = r_es + (c * np.array([1.0, 1.0, 0.0])) @ e_R_s.T  # the pad's point at the contact
    travel = (p_e + np.einsum("nij,nj->ni", R_e, x_e)) @ n
    depth = -c[:, 2]
    stretches = [s for s in np.split(np.arange(len(t)), np.flatnonzero(np.diff(t) > max_gap_s) + 1)
                 if len(s) >= MIN_STRETCH]
    if not stretches:
        return NormalLag(0.0, 0.0)
    k = max(3, int(HIGH_PASS_S / float(np.median(np.diff(t)))) | 1)
    r = np.zeros(len(LAGS_S))
    for j, d in enumerate(LAGS_S):
        num = den_a = den_b = 0.0
        for s in stretches:
            ts = t[s]
            m = (ts - d >= ts[0]) & (ts - d <= ts[-1])
            if m.sum() < 2 * k + 3:
                continue
            a = _high_pass(np.interp(ts[m] - d, ts, travel[s]), k)
            b = _high_pass(depth[s][m], k)
            num, den_a, den_b = num + a @ b, den_a + a @ a, den_b + b @ b
        r[j] = num / np.sqrt(den_a * den_b) if den_a > 0 and den_b > 0 else 0.0
    best = int(np.argmax(r))
    return NormalLag(float(LAGS_S[best]), float(max(r[best], 0.0)))


LAGGING = ("the force reading lags the arm's travel along the pad's normal by about {ms:.0f} ms "
           "(correlation {r:.2f}): a late force reading makes the force servo overshoot. Check "
           "the module's filter (a moving average delays it by half its length) and the serial "
           "link's buffering (a USB adapter's latency timer)")


def lagging_message(lag: NormalLag) -> str:
    return LAGGING.format(ms=lag.lag_s * 1000, r=lag.correlation)


# the causes the residual's structure can point to, and what to say and check for each
STRUCTURES = {
    "curved pad": ("the residual along the pad's normal grows with the distance from its "
                   "centre: most likely the pad is curved or sags on its mount; check that it "
                   "lies flat and is glued down over its whole face"),
    "timing": ("the residual follows the contact's motion over the pad: most likely the "
               "sensor's delay is not constant (a filter or a serial link's buffering that "
               "changes with the load); check the module's filter and the link"),
    "pitch per axis": ("the residual grows along one taxel axis only: most likely the rows' "
                       "pitch and the columns' differ from the sensor profile's by different "
                       "amounts; check the module's model and its taxel_map"),
}
MIN_SHARE = 0.25  # of the residual's sum of squares a structure must explain to be named


def residual_structure(res: np.ndarray, J: np.ndarray, R_e: np.ndarray, e_R_s: np.ndarray,
                       c: np.ndarray, v: np.ndarray, rolls: np.ndarray) -> dict[str, float]:
    """The share of the residual ``res`` (N, 3) each structure of :data:`STRUCTURES` explains
    beyond what the fit's columns ``J`` (3N, P) absorb; ``c`` (N, 3) the contacts, ``v``
    (N, 3) the flange-carried contact's velocity in the world, ``rolls`` (N,) the samples of
    the rolls."""
    r = res.ravel()
    total = float(r @ r)
    if total <= 0 or len(c) < 30:
        return dict.fromkeys(STRUCTURES, 0.0)
    n_w = np.einsum("nij,j->ni", R_e, e_R_s[:, 2])
    rho2 = np.sum(c[:, :2] ** 2, axis=1)
    speed = np.linalg.norm(v, axis=1)
    moving = speed > 1e-4
    along = np.where(moving[:, None], v / np.where(moving, speed, 1.0)[:, None], 0.0)
    along = along - np.sum(along * n_w, axis=1)[:, None] * n_w  # in the pad's plane
    columns = {
        "curved pad": [n_w * (rho2 - rho2.mean())[:, None]],
        "timing": [along, v * rolls[:, None]],
        "pitch per axis": [np.einsum("nij,j->ni", R_e, e_R_s[:, 0]) * c[:, :1]],
    }
    try:
        Q, _ = np.linalg.qr(J)
    except np.linalg.LinAlgError:
        return dict.fromkeys(STRUCTURES, 0.0)
    out = {}
    for name, cols in columns.items():
        G = np.column_stack([g.ravel() for g in cols])
        G = G - Q @ (Q.T @ G)  # what the fit's own parameters cannot take up
        beta, *_ = np.linalg.lstsq(G, r, rcond=None)
        fit = G @ beta
        out[name] = float(fit @ fit / total)
    return out


def structure_message(shares: dict[str, float]) -> str | None:
    """The structure that explains the most of the residual, said (None: none explains a
    quarter of it)."""
    if not shares:
        return None
    name = max(shares, key=shares.get)
    if shares[name] < MIN_SHARE:
        return None
    return f"{STRUCTURES[name]} ({100 * shares[name]:.0f} % of the residual)"
