"""Load every compiled kernel before a loop starts, never inside one.

numba compiles a kernel on its first call for each kind of argument (or
loads it from the cache next to the module): tens to hundreds of
milliseconds with the interpreter lock held, which in a 4 ms control cycle
(or in an emulator serving one) is a run of missed answers. ``warm_up()``
calls each kernel once with the argument types the loops use.
"""

from __future__ import annotations

import numpy as np

_done = False


def warm_up() -> None:
    """Compile or load all kernels once per process (cheap after the first call)."""
    global _done
    if _done:
        return
    from tactcal.estimators.signals import contact_velocity, flange_velocity
    from tactcal.kinematics import JointLimits, bound_command, dls_velocity
    from tactcal.pairing import interpolate

    n = 40
    t = np.arange(n) * 0.004
    R = np.tile(np.eye(3), (n, 1, 1))
    c = np.zeros((n, 3))
    flange_velocity(t, np.zeros((n, 3)), R, n // 2, 3)
    contact_velocity(t, c[:, :2], n // 2, 5, 3)  # a column slice, as the estimator passes it
    contact_velocity(t, np.zeros((n, 2)), n // 2, 5, 3)
    J = np.ones((6, 7))
    q = np.zeros(7)
    dls_velocity(J, q, np.zeros(6))
    dls_velocity(J, q, np.zeros(6), q_rest=q)
    bound_command(q, q, q, 0.004, JointLimits(q - 1.0, q + 1.0, 1.0, 1.0))
    interpolate(0.0, np.eye(4), 0.004, np.eye(4), 0.002)
    # the contact features warm themselves per extractor (FeatureExtractor.__init__); the
    # session reader's kernels run offline only
    _done = True
