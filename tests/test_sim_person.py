"""The simulated person of teach-in: a hand on a contact is a spring, not a stage.

Over FRI the switch from gravity compensation to position control takes half a
second of handshake (friStop, the KRL's new $STIFFNESS, friStart) while the
person still holds the tool on the tip. A hand that moved the tool exactly as its
tremor moved pressed that tremor's millimetre into the foam: 4-21 N within 1.5 s
on 10 seeds, and the run met an over-force stop on its first position tick.
"""

from __future__ import annotations

import numpy as np

from tactcal.devices import ControlMode
from tactcal.profile import load_robot, load_sensor
from tactcal.sim.world import HAND_STIFFNESS_N_M, SimWorld

RP, SP = load_robot("lwr4plus"), load_sensor("myrmex16")
DT = 0.004


def _press_while_holding(seed: int, hold_s: float = 1.5) -> float:
    """The highest contact force while the person holds the tool on the tip for ``hold_s``."""
    world = SimWorld(RP, SP, seed=seed, noise="realistic")
    world.set_mode(ControlMode.GRAVITY)
    t_touch, peak = None, 0.0
    for _ in range(int(12.0 / DT)):
        world.step(DT)
        f = world.contact_force()
        if f > 0.0 and t_touch is None:
            t_touch = world.time
        if t_touch is not None:
            peak = max(peak, f)
            if world.time - t_touch > hold_s:
                return peak
    raise AssertionError(f"seed {seed}: the person never reached the tip")


def test_a_person_holding_the_tool_on_the_tip_presses_lightly():
    # a hand's stiffness in series with the foam's (0.3 mm/N): the tool moves by 8 % of the
    # hand's tremor along the normal, a few tenths of a newton
    assert 200.0 <= HAND_STIFFNESS_N_M <= 1000.0  # a relaxed human arm's end-point stiffness
    peaks = np.array([_press_while_holding(seed) for seed in range(10)])
    assert peaks.max() < 2.5, peaks  # half the over-force stop; a rigid hand: up to 21 N
    assert np.median(peaks) > 0.3  # and still a touch the pad feels
