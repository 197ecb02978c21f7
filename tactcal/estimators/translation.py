"""EST3: the translation r_es by the integral adaptive law of paper Eqs. 12-14, signs derived.

The tip p is fixed in the world and touches the pad at c (sensor frame):

    p = p_e + R_e (r_es + e_R_s c).

Differentiating, with v_e = R_e^T dp_e/dt and w = flange angular velocity,
both in the flange frame:

    0 = v_e + w x (r_es + e_R_s c) + e_R_s dc/dt
    =>  w x r_es = y,   y := -e_R_s dc/dt - v_e - w x (e_R_s c).

The paper's Eq. 10 keeps only ``-e_R_s dc/dt`` (it assumes c stays at the
frame's origin and v_e = 0); we keep every term, so the law holds wherever
the contact is and while the flange also translates. With ``[w]x r = y`` the
least-squares normal equations are ``-[w]x^2 r = -[w]x y``, so

    L_k = beta_r L_{k-1} - [w]x [w]x                          (Eq. 13)
    b_k = beta_r b_{k-1} - [w]x y                             (Eq. 14, sign corrected:
                                                               printed with +)
    r_k = r_{k-1} - Gamma_r (L_k r_{k-1} - b_k)               (Eq. 12)

The printed Eq. 14 has ``+[w]x v``: with Eq. 4's ``v_s = v_e + w x r`` that
drives r away from the solution; the minus sign is the one the constraint
gives, and the simulator confirms it (tests/test_estimators.py).
"""

from __future__ import annotations

import numpy as np

from tactcal.frames import skew


def regressor_target(e_R_s: np.ndarray, c: np.ndarray, c_dot: np.ndarray, v_e: np.ndarray,
                     w: np.ndarray) -> np.ndarray:
    """y of ``[w]x r_es = y`` from one sample (all flange frame except c, c_dot: sensor frame)."""
    Rc = e_R_s @ c
    w_x_Rc = np.array([w[1] * Rc[2] - w[2] * Rc[1], w[2] * Rc[0] - w[0] * Rc[2],
                       w[0] * Rc[1] - w[1] * Rc[0]])  # np.cross costs 20x more on 3-vectors
    return -(e_R_s @ c_dot) - v_e - w_x_Rc


class TranslationEstimator:
    def __init__(self, r0: np.ndarray, gamma: float, beta: float) -> None:
        self.r = np.asarray(r0, float).copy()
        self.gamma = gamma
        self.beta = beta
        self.L = np.zeros((3, 3))
        self.b = np.zeros(3)

    def update(self, w: np.ndarray, y: np.ndarray) -> np.ndarray:
        W = skew(w)
        self.L = self.beta * self.L - W @ W
        self.b = self.beta * self.b - W @ y
        self.r = self.r - self.gamma * (self.L @ self.r - self.b)
        return self.r
