"""Shared by test_verify.py and test_report.py: one simulated calibration per seed per session."""

from __future__ import annotations

import functools
import sys

import numpy as np
from conftest import simulate

from tactcal.profile import load_procedure, load_robot, load_sensor
from tactcal.registry import DeviceContext, open_robot, open_sensor
from tactcal.result.toolframe import ToolFrame
from tactcal.run.procedure import CalibrationResult
from tactcal.run.verification import Verification, VerificationResult
from tactcal.sim.world import SimWorld

ROBOT, SENSOR = "lwr4plus", "myrmex16"


def sim_devices(seed: int):
    rp, sp = load_robot(ROBOT), load_sensor(SENSOR)
    world = SimWorld(rp, sp, seed=seed, noise="realistic")
    ctx = DeviceContext(rp, sp, world)
    return rp, sp, world, open_robot("sim://", ctx), open_sensor("sim://", ctx)


@functools.cache
def calibrated(seed: int) -> tuple[CalibrationResult, np.ndarray]:
    """(result, true e_T_s) of ``calibrate --sim --seed SEED``, the same world as the command's."""
    result, world = simulate(seed)
    return result, world.e_T_s.copy()


def verified(seed: int, T: np.ndarray) -> VerificationResult:
    """``verify --sim --seed SEED`` of the frame T, in process, with the truth added."""
    rp, sp, world, robot, sensor = sim_devices(seed)
    pp = load_procedure("default")
    frame = ToolFrame(T=np.array(T, float), parent_frame=rp.flange_link)
    try:
        result = Verification(frame, robot, sensor, rp, sp, pp).run()
    finally:
        robot.close()
        sensor.close()
    result.add_truth(world.e_T_s, pp.verify)
    return result


@functools.cache
def verified_calibrated(seed: int) -> VerificationResult:
    """The verification of ``calibrated(seed)``'s frame in its own world (cached)."""
    return verified(seed, calibrated(seed)[0].frame.T)


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    """The real entry point (error mapping included) in process: (exit code, stdout, stderr)."""
    from tactcal.cli import main

    old = sys.argv
    sys.argv = ["tactcal", *args]
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = old
    out = capsys.readouterr()
    return code, out.out, out.err
