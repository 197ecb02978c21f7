"""Shared fixtures: profiles, and one simulated calibration per seed for the session."""

from __future__ import annotations

import os
from collections.abc import Callable

from tactcal.cli import BLAS_THREAD_VARS

for _var in BLAS_THREAD_VARS:  # as the command line does, before NumPy loads
    os.environ.setdefault(_var, "1")

import numpy as np
import pytest

from tactcal.profile import load_procedure, load_robot, load_sensor


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: a real-time run of tens of seconds (deselect with "
                            "-m 'not slow')")


@pytest.fixture(autouse=True, scope="session")
def _session_dir(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Runs without --record write their recording here, not into the user's data folder."""
    os.environ["TACTCAL_SESSION_DIR"] = str(tmp_path_factory.mktemp("sessions"))


@pytest.fixture(scope="session")
def profiles():
    return load_robot("lwr4plus"), load_sensor("myrmex16"), load_procedure("default")


def simulate(seed: int, noise: str = "realistic", robot: str = "lwr4plus",
             procedure: str = "default"):
    """Run a whole calibration on the in-process simulation; returns (result, world)."""
    from tactcal.drivers.sim import robot_from_url, sensor_from_url
    from tactcal.registry import DeviceContext
    from tactcal.run.procedure import Calibration
    from tactcal.sim.world import SimWorld

    rp, sp, pp = load_robot(robot), load_sensor("myrmex16"), load_procedure(procedure)
    world = SimWorld(rp, sp, seed=seed, noise=noise)
    ctx = DeviceContext(rp, sp, world)
    cal = Calibration(robot_from_url("sim://", ctx), sensor_from_url("sim://", ctx), rp, sp, pp)
    return cal.run(), world


def pose_errors(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    from tactcal.frames import rotation_angle

    return (float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
            rotation_angle(T[:3, :3], T_true[:3, :3]))


def run_cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """Run ``tactcal ARGS`` in-process: (exit code, stdout, stderr with line wraps joined)."""
    import sys

    from tactcal import cli

    monkeypatch.setattr(sys, "argv", ["tactcal", *args])
    code = 0
    try:
        cli.main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, " ".join(err.split())  # the console may wrap a long line


def wait_for(cond: Callable[[], bool], timeout: float = 3.0) -> bool:
    """Poll ``cond`` every 5 ms until it holds or ``timeout`` s pass; its last value."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()
