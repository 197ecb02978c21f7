"""EST2: the pad's normal by the integral adaptive law of paper Eqs. 5-7.

While the pad slides on the fixed tip with the force held, its velocity v
lies in the pad's plane: ``n^T v = 0``. The law minimises ``n^T L n`` on the
unit sphere, L being a forgetting-factor sum of ``v v^T / (1 + |v|^2)``:

    L_k = beta_n L_{k-1} + v v^T / (1 + |v|^2)               (Eq. 6, discrete)
    n_k = normalise(n_{k-1} - Gamma_n (1 - n n^T) L_k n_{k-1})    (Eqs. 5, 7)

All vectors are in the flange frame (the answer's frame), so the law also
holds while the flange turns. v is the velocity of the pad, taken here as the
flange's (EP1 and EP2 do not rotate the flange).
"""

from __future__ import annotations

import numpy as np


class NormalEstimator:
    def __init__(self, n0: np.ndarray, gamma: float, beta: float) -> None:
        self.n = np.asarray(n0, float) / np.linalg.norm(n0)
        self.gamma = gamma
        self.beta = beta
        self.L = np.zeros((3, 3))

    def update(self, v: np.ndarray) -> np.ndarray:
        self.L = self.beta * self.L + np.multiply.outer(v, v) / (1.0 + v @ v)
        n = self.n
        Ln = self.L @ n
        n = n - self.gamma * (Ln - n * (n @ Ln))  # (1 - n n^T) L n without forming 1 - n n^T
        self.n = n / np.linalg.norm(n)
        return self.n
