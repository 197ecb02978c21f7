"""The paper's noise model (Table I) lives in the simulated world, not in the estimators: the
drivers report joints whose flange carries white position noise of the size that gives the
estimators' velocity slope the paper's N(0, 0.001) m/s."""

from __future__ import annotations

import inspect

import numpy as np

from tactcal.estimators.pipeline import CalibrationEstimator
from tactcal.estimators.signals import flange_velocity
from tactcal.profile import load_robot, load_sensor
from tactcal.sim.world import PAPER_SLOPE_HALF, SimWorld, flange_position_sigma


def test_the_estimators_take_no_noise_of_their_own():
    params = inspect.signature(CalibrationEstimator).parameters
    assert not any("noise" in name or "seed" in name for name in params)


def test_the_slope_of_white_position_noise_has_the_papers_size():
    # sum over i = -5..5 of i^2 is 110: sigma_p = sigma_v dt sqrt(110)
    assert flange_position_sigma(0.001, 0.004) == np.float64(0.001 * 0.004 * np.sqrt(110.0))


def test_a_still_arm_reads_the_papers_velocity_noise_through_its_joints():
    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    world = SimWorld(rp, sp, seed=3, noise="paper")
    n = 2000
    t = np.arange(n) * rp.cycle_s
    T = [world.arm.fk(world.measured_q()) for _ in range(n)]  # the arm does not move
    p_e = np.array([x[:3, 3] for x in T])
    R_e = np.array([x[:3, :3] for x in T])
    expected = flange_position_sigma(0.001, rp.cycle_s)
    assert np.allclose(np.std(p_e, axis=0), expected, rtol=0.1)
    # the orientation stays put: the paper's noise is on the linear velocity
    assert max(np.linalg.norm(R - R_e[0]) for R in R_e) < 1e-6  # second order only
    v = np.array([flange_velocity(t, p_e, R_e, m, PAPER_SLOPE_HALF)[0]
                  for m in range(PAPER_SLOPE_HALF, n - PAPER_SLOPE_HALF, 11)])
    assert np.allclose(np.std(v, axis=0), 0.001, rtol=0.15)


def test_realistic_and_no_noise_worlds_have_none_of_it():
    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    for noise in ("none", "realistic"):
        world = SimWorld(rp, sp, seed=3, noise=noise)
        assert world._flange_sigma == 0.0


def test_a_paper_noise_recording_reestimates_to_its_frame_from_the_recorded_joints(tmp_path,
                                                                                 capsys):
    """The noise is in the recorded joints: offline re-estimation needs no seed to redo it."""
    from _verify_helpers import run_cli

    from tactcal.recording import open_session
    from tactcal.result.toolframe import load

    code, _, err = run_cli(["calibrate", "--sim", "--sim-noise", "paper", "--seed", "1",
                            "-o", str(tmp_path / "live.yaml"), "--record",
                            str(tmp_path / "live.mcap"), "--set", "estimators.max_rounds=1"],
                           capsys)
    assert code == 0, err
    meta = open_session(tmp_path / "live.mcap").metadata
    assert "velocity_noise_m_s" not in meta and "noise_seed" not in meta
    code, _, err = run_cli(["calibrate", "--replay", str(tmp_path / "live.mcap"),
                            "-o", str(tmp_path / "offline.yaml")], capsys)
    assert code == 0, err
    assert load(tmp_path / "live.yaml").T.tobytes() == load(tmp_path / "offline.yaml").T.tobytes()
