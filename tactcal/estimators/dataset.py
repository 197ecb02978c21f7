"""A capture: the contact samples a calibration collected, apart from what solves them.

What the observation path produced (live or from a recording), reduced to what the batch solve,
the grasp-change policy and the gate read: per sample its time, the flange pose, the contact
point in the sensor frame and the phase it was taken in, and the measured joints where known;
and of the run, the phases that ended (the gate gives no frame from a run cut short).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ContactSamples:
    """In-contact samples, one row each (the batch solve's input)."""

    t: np.ndarray  # (n,) s, the run's clock
    p_e: np.ndarray  # (n, 3) flange position g_p_e, m
    R_e: np.ndarray  # (n, 3, 3) flange rotation g_R_e
    c: np.ndarray  # (n, 3) contact point in the sensor frame (x, y, foam depth), m
    phase: np.ndarray  # (n,) the phase's recorded name
    q: np.ndarray | None = None  # (n, joints) measured joints, rad, where the capture has them
    finished: tuple[str, ...] = ()  # the run's phases that ended, in order (recorded names)

    def __len__(self) -> int:
        return len(self.t)

    def select(self, mask: np.ndarray) -> ContactSamples:
        """The samples where ``mask`` is true."""
        return ContactSamples(self.t[mask], self.p_e[mask], self.R_e[mask], self.c[mask],
                              self.phase[mask], None if self.q is None else self.q[mask],
                              self.finished)
