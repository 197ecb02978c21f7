"""The control loops' compiled kernels, loaded before a loop starts.

numba compiles a kernel on its first call for each kind of argument (or loads it from the
cache, :mod:`tactcal.jit`): tens to hundreds of milliseconds with the interpreter lock held,
which in a 4 ms control cycle (or in an emulator serving one) is a run of missed answers.
:func:`warm_up` calls each kernel once with the argument types the loops use; on a fresh
install it compiles its own part while a child (``python -m tactcal.warmup PART``) compiles
the other, then loads that one from the cache.
"""

from __future__ import annotations

import sys

import numpy as np

from tactcal import jit

_done = False


def _signals() -> None:
    from tactcal.estimators.signals import contact_velocity, flange_velocity
    from tactcal.perception.tactile import warm_features

    n = 40
    t = np.arange(n) * 0.004
    R = np.tile(np.eye(3), (n, 1, 1))
    flange_velocity(t, np.zeros((n, 3)), R, n // 2, 3)
    contact_velocity(t, np.zeros((n, 3))[:, :2], n // 2, 5, 3)  # a column slice, as passed
    warm_features()


def _control() -> None:
    from tactcal.kinematics import JointLimits, bound_command, dls_velocity
    from tactcal.perception.pairing import interpolate
    from tactcal.perception.taxel_health import warm_health

    J = np.ones((6, 7))
    q = np.zeros(7)
    dls_velocity(J, q, np.zeros(6))
    dls_velocity(J, q, np.zeros(6), q_rest=q)
    bound_command(q, q, q, 0.004, JointLimits(q - 1.0, q + 1.0, 1.0, 1.0))
    interpolate(0.0, np.eye(4), 0.004, np.eye(4), 0.002)
    warm_health()  # the observer's, made before the loop: here while the child compiles


PARTS = {"signals": _signals, "control": _control}  # jit.BACKGROUND_PARTS: in a child


def warm_up() -> None:
    """Compile or load all loop kernels once per process (cheap after the first call). The
    session reader's kernels run offline only."""
    global _done
    if _done:
        return
    for name, part in PARTS.items():  # ours first, while a child compiles the others
        if name not in jit.BACKGROUND_PARTS:
            part()
    jit.wait_for_background()
    for name in jit.BACKGROUND_PARTS:  # loaded from the cache the child filled
        PARTS[name]()
    jit.mark_cached(tuple(PARTS))
    _done = True


if __name__ == "__main__":  # a background compile: fill the cache, say so, then exit
    for name in sys.argv[1:]:
        PARTS[name]()
        jit.mark_cached((name,))
