"""The run: a calibration, a verification or an edge track on the arm, tick by tick, or a
recorded run estimated again.

``api``           the run API (:func:`calibrate`, :func:`verify`, ...), re-exported here
``procedure``     the calibration's phases in order; ``verification`` and ``tracking`` the others
``loop``          one tick: sense, check, servo, command, record; the safe stop
``primitives``    teach-in, EP1, EP2, EP3 as set-point generators (their names: ``tactcal.phases``)
``servo``         tactile servoing and the joint command
``realtime``, ``stopsignals``   the tick's thread; the safe stop on a signal
``reestimate``    the estimators over a recorded session: a run with no hardware

The API is loaded on first use, so importing a stage module (``tactcal.run.phases``) stays light.
"""

from __future__ import annotations

from typing import Any

_API = ("Setup", "load_setup", "check_seed", "check_noise", "simulate", "open_devices", "command_line",
        "open_recording", "close_run", "CalibrationRun", "calibrate", "truth", "VerificationRun", "verify")

__all__ = list(_API)


def __getattr__(name: str) -> Any:
    if name in _API:
        from tactcal.run import api
        return getattr(api, name)
    raise AttributeError(f"module 'tactcal.run' has no attribute {name!r}")
