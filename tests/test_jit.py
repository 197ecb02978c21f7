"""Every compiled kernel a control loop can reach is loaded by warm_up(), before the loop."""

from __future__ import annotations

import importlib

from numba.core.registry import CPUDispatcher

from tactcal.jit import warm_up

# the modules whose kernels run inside the loops (live ticks, emulators)
LOOP_MODULES = ["tactcal.kinematics", "tactcal.estimators.signals", "tactcal.pairing"]
HELPERS = {"_slope_into", "_log_so3"}  # called only from other kernels, compiled within them


def test_warm_up_compiles_every_loop_kernel() -> None:
    warm_up()
    for name in LOOP_MODULES:
        module = importlib.import_module(name)
        kernels = [v for v in vars(module).values() if isinstance(v, CPUDispatcher)]
        assert kernels, name
        for k in kernels:
            if k.py_func.__name__ in HELPERS:
                continue
            assert k.signatures, f"{name}.{k.py_func.__name__} is not compiled by warm_up()"
