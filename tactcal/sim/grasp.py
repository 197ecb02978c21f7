"""The tool in the hand (or the gripper): rigid, or slipping under the contact's lateral force.

The pad sliding over the tip feels friction along the tip's motion relative
to the pad; a grip that is not firm gives way to it. From a drawn time on,
at the first loaded slide, the tool steps in the hand and/or creeps while
loaded slides go on, along the friction's direction (in the pad's plane),
with a small rotation about a drawn axis, until the drawn size is reached.
Half the slipping grasps give way under the load alone, in any phase (the
rolls' torque, the force's own push): from the drawn time on, at the first
loaded sample, along a drawn direction in the pad's plane.

``e_T_s0`` is the grasp before any slip: the truth a calibration is judged
against. ``e_T_s`` is where the tool is now.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tactcal.frames import exp_so3, make_T

SLIP_PROBABILITY = 0.5  # of a seed's harsh world having a slipping grasp
SLIDING_M_S = 0.002  # the contact moves over the pad faster than this: friction is up
LOADED_N = 0.3  # ... and presses at least this hard
# The contact of the harsh world's median run (bench accuracy --sim-noise harsh, 20 seeds):
# teach-in touches at 1.7 s; settle 0.2, EP1 1.0, goto 0.7, EP3 17.0 and EP2 1.0 s after it.
# A slip drawn in this span finds the tool pressed in whichever phase runs then.
SLIP_FROM_S = 1.7
SLIP_UNTIL_S = 21.6


@dataclass(frozen=True)
class SlipPlan:
    """What the harsh world drew for the grasp (``kind`` 'none': it holds)."""

    kind: str  # none | step | creep | step+creep
    time_s: float = 0.0  # world time from which it may slip
    size_m: float = 0.0  # total translation in the hand
    rotation_rad: float = 0.0  # total rotation with it
    axis_s: tuple[float, float, float] = (0.0, 0.0, 1.0)  # rotation axis, sensor axes
    creep_m_s_per_n: float = 0.0  # creep speed per newton of contact force
    anywhere: bool = False  # gives way under load in any phase, not only on slides
    direction_rad: float = 0.0  # ... then along this direction (sensor x, y)

    @property
    def step_share(self) -> float:
        return {"step": 1.0, "creep": 0.0, "step+creep": 0.5}.get(self.kind, 0.0)

    def summary(self) -> dict:
        return {"kind": self.kind, "time_s": self.time_s, "size_m": self.size_m,
                "rotation_rad": self.rotation_rad, "axis_s": list(self.axis_s),
                "creep_m_s_per_n": self.creep_m_s_per_n, "anywhere": self.anywhere,
                "direction_rad": self.direction_rad}


def draw_slip(rng: np.random.Generator, probability: float = SLIP_PROBABILITY) -> SlipPlan:
    """Half the seeds slip: 0.05-1 mm (log-uniform), a rotation of size / (0.2-1 m), from a time
    drawn uniformly over a typical run's contact (:data:`SLIP_FROM_S` to :data:`SLIP_UNTIL_S`),
    as a step, a creep (0.1-1 mm/s per newton) or both; half of those under load in any phase."""
    draws = rng.uniform(size=8)  # one fixed-size draw: the plan does not shift other streams
    if draws[0] >= probability:
        return SlipPlan("none")
    size = float(np.exp(np.log(0.05e-3) + draws[1] * (np.log(1e-3) - np.log(0.05e-3))))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return SlipPlan(kind=("step", "creep", "step+creep")[int(draws[2] * 3) % 3],
                    time_s=float(SLIP_FROM_S + (SLIP_UNTIL_S - SLIP_FROM_S) * draws[3]), size_m=size,
                    rotation_rad=float(size / (0.2 + 0.8 * draws[4])),
                    axis_s=(float(axis[0]), float(axis[1]), float(axis[2])),
                    creep_m_s_per_n=float((0.1 + 0.9 * draws[5]) * 1e-3),
                    anywhere=bool(draws[6] < 0.5), direction_rad=float(2 * np.pi * draws[7]))


class Grasp:
    """The tool's pose in the hand over time."""

    def __init__(self, e_T_s0: np.ndarray, plan: SlipPlan) -> None:
        self.e_T_s0 = np.array(e_T_s0, float)
        self.e_T_s = self.e_T_s0.copy()
        self.plan = plan
        self.moved_m = 0.0  # translation applied so far
        self._offset = np.zeros(3)  # in the original sensor axes
        self.started_s: float | None = None  # first slip
        self.ended_s: float | None = None  # the drawn size reached
        self.step_done = plan.step_share == 0.0

    def update(self, t: float, dt: float, slide_s: np.ndarray, force_n: float) -> None:
        """``slide_s``: the tip's velocity over the pad (sensor x, y), m/s; ``force_n``: the
        contact force. Moves the tool in the hand if the plan says so now."""
        p = self.plan
        if p.kind == "none" or self.ended_s is not None or t < p.time_s:
            return
        speed = float(np.hypot(slide_s[0], slide_s[1]))
        if force_n < LOADED_N or (speed < SLIDING_M_S and not p.anywhere):
            return
        if p.anywhere:
            direction = np.array([np.cos(p.direction_rad), np.sin(p.direction_rad), 0.0])
        else:
            direction = np.array([slide_s[0] / speed, slide_s[1] / speed, 0.0])
        move = 0.0
        if not self.step_done:
            move += p.step_share * p.size_m
            self.step_done = True
        creep_total = (1.0 - p.step_share) * p.size_m
        creep_left = creep_total - (self.moved_m - p.step_share * p.size_m)
        if creep_total > 0 and move == 0.0:
            move = min(creep_left, p.creep_m_s_per_n * force_n * dt)
        if move <= 0.0:
            return
        if self.started_s is None:
            self.started_s = t
        self.moved_m += move
        self._offset = self._offset + direction * move
        if self.moved_m >= p.size_m * (1 - 1e-9):
            self.ended_s = t
        rot = exp_so3(np.asarray(p.axis_s) * p.rotation_rad * self.moved_m / p.size_m)
        self.e_T_s = self.e_T_s0 @ make_T(rot, self._offset)

    def summary(self) -> dict:
        """The plan and what happened of it."""
        e = self.e_T_s0[:3, :3].T @ self.e_T_s[:3, :3]
        angle = float(np.arccos(np.clip((np.trace(e) - 1) / 2, -1.0, 1.0)))
        return {**self.plan.summary(), "started_s": self.started_s, "ended_s": self.ended_s,
                "path_m": self.moved_m,  # a creep along changing slides: more than applied_m
                "applied_m": float(np.linalg.norm(self._offset)), "applied_rad": angle,
                "e_T_s_now": self.e_T_s.tolist()}
