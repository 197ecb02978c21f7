"""The compiled control-tick arithmetic against the plain NumPy formulas."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tactcal.kinematics import ArmModel, JointLimits, bound_command, dls_velocity


def _bound_reference(q_next, q_prev, dq_prev, dt, lim):
    dq = (q_next - q_prev) / dt
    cut = False
    dv = dq - dq_prev
    peak = np.max(np.abs(dv))
    if peak > lim.a_max * dt:
        dq = dq_prev + dv * (lim.a_max * dt / peak)
        cut = True
    peak = np.max(np.abs(dq))
    if peak > lim.v_max:
        dq = dq * (lim.v_max / peak)
        cut = True
    q = q_prev + dq * dt
    clamped = np.clip(q, lim.lower, lim.upper)
    if np.any(clamped != q):
        cut = True
        dq = (clamped - q_prev) / dt
    return clamped, dq, cut


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(1e-3, 0.1), st.floats(1e-4, 0.05))
def test_bound_command_matches_the_reference(seed, step, dt):
    rng = np.random.default_rng(seed)
    lim = JointLimits(np.full(7, -2.0), np.full(7, 2.0), 1.5, 8.0)
    q_prev = rng.uniform(-2.0, 2.0, 7)
    dq_prev = rng.uniform(-1.5, 1.5, 7)
    q_next = q_prev + rng.normal(0, step, 7)
    got = bound_command(q_next, q_prev, dq_prev, dt, lim)
    ref = _bound_reference(q_next, q_prev, dq_prev, dt, lim)
    assert np.allclose(got[0], ref[0], rtol=0, atol=1e-12)
    assert np.allclose(got[1], ref[1], rtol=1e-9, atol=1e-9)
    assert got[2] == ref[2]
    assert np.all(got[0] >= lim.lower) and np.all(got[0] <= lim.upper)


def test_a_command_that_is_not_a_number_is_cut():
    lim = JointLimits(np.full(7, -2.0), np.full(7, 2.0), 1.5, 8.0)
    q, _, cut = bound_command(np.full(7, np.nan), np.zeros(7), np.zeros(7), 0.001, lim)
    assert cut


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_damped_least_squares_matches_a_direct_solve(profiles, seed):
    rp, _, _ = profiles
    arm = ArmModel(rp)
    rng = np.random.default_rng(seed)
    q = np.array(rp.home_q) + rng.normal(0, 0.4, 7)
    _, J = arm.fk_jacobian(q)
    J = J.copy()
    twist, q_rest = rng.normal(0, 0.05, 6), q + rng.normal(0, 0.2, 7)
    A = J @ J.T + 0.02**2 * np.eye(6)
    assert np.allclose(dls_velocity(J, q, twist), J.T @ np.linalg.solve(A, twist), atol=1e-10)
    z = 0.2 * (q_rest - q)
    ref = J.T @ np.linalg.solve(A, twist) + z - J.T @ np.linalg.solve(A, J @ z)
    assert np.allclose(dls_velocity(J, q, twist, q_rest=q_rest), ref, atol=1e-10)
