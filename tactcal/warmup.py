"""The control loops' compiled kernels, loaded before a loop starts.

numba compiles a kernel on its first call for each kind of argument (or loads it from the
cache, :mod:`tactcal.jit`): tens to hundreds of milliseconds with the interpreter lock held,
which in a 4 ms control cycle (or in an emulator serving one) is a run of missed answers.
:func:`warm_up` calls each kernel once with the argument types the loops use. On a fresh
install it compiles its own part ("control") while a child (``python -m tactcal.warmup
sensing online``) compiles the others in that order, then loads the child's from the cache.

The online estimators' kernels ("online") are first called when the first exploration phase
starts, after teach-in. A run whose robot waits for it (the in-process simulation,
:class:`tactcal.devices.PacedByRun`) starts without them, while the child still compiles
them on the other core: where they are first called (:func:`tactcal.jit.ensure`, so that
their modules need not import this one), :func:`ensure` waits for them and loads them. A
run on a robot that keeps its own time has them all before its first cycle.
"""

from __future__ import annotations

import gc
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from tactcal import jit

_done: set[str] = set()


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


def _sensing() -> None:
    from tactcal.perception.tactile import warm_features

    warm_features()


def _online() -> None:
    from tactcal.estimators.signals import contact_velocity, flange_velocity

    n = 40
    t = np.arange(n) * 0.004
    R = np.tile(np.eye(3), (n, 1, 1))
    flange_velocity(t, np.zeros((n, 3)), R, n // 2, 3)
    contact_velocity(t, np.zeros((n, 3))[:, :2], n // 2, 5, 3)  # a column slice, as passed


# jit.BACKGROUND_PARTS are compiled in a child, in that order; the others here. The split
# keeps both cores busy until the loop can start: this process imports the command first.
PARTS = {"control": _control, "sensing": _sensing, "online": _online}
LATER = ("online",)  # the parts a run paced by its robot may start without


def _load(name: str) -> None:
    _done.add(name)  # first: the part calls the kernels, whose callers call ensure()
    try:
        PARTS[name]()
    except BaseException:
        _done.discard(name)
        raise


@contextmanager
def _collector_paused() -> Iterator[None]:
    """numba's compiler makes a great many short-lived objects, and with the cyclic collector
    on, its full passes walk the whole heap again and again (about a second of a fresh
    install's first run). Paused while kernels compile or load, on again after (not frozen:
    that would make the collector's full passes more frequent in a long-lived process)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def warm_up(later: bool = False) -> None:
    """Compile or load the loop kernels once per process (cheap after the first call).
    ``later``: without the :data:`LATER` parts (a run paced by its robot; :func:`ensure`
    loads them where they are first called). The session reader's kernels run offline only."""
    wanted = [n for n in PARTS if not (later and n in LATER) and n not in _done]
    for name in PARTS:
        if name not in wanted and name not in _done:  # loaded where first needed
            jit.defer(name, lambda name=name: ensure(name))
    if not wanted:
        return
    with _collector_paused():
        _warm(wanted)


def _warm(wanted: list[str]) -> None:
    for name in wanted:  # ours first, while the child compiles the others
        if name not in jit.BACKGROUND_PARTS:
            _load(name)
    theirs = tuple(n for n in wanted if n in jit.BACKGROUND_PARTS)
    jit.wait_for_background(theirs)
    for name in theirs:  # loaded from the cache the child filled
        _load(name)
    jit.mark_cached(tuple(wanted))


def ensure(name: str) -> None:
    """The kernels of part ``name`` are loaded (a no-op once they are): where a part that
    :func:`warm_up` may leave for later is first needed."""
    if name in _done:
        return
    with _collector_paused():
        jit.wait_for_background((name,))
        _load(name)
    jit.mark_cached((name,))


if __name__ == "__main__":  # a background compile: fill the cache part by part, say so, exit
    gc.disable()  # a process that lives for the compile alone: its garbage goes with it
    for part in sys.argv[1:]:
        _load(part)
        jit.mark_cached((part,))
