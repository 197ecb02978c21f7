"""Exploration primitives as setpoint generators with end conditions.

Each primitive gets, per tick, the time since it began, the contact and the
flange pose of the tick (:class:`Tick`), and answers a :class:`ServoGoal` or ``None`` when it is
done. It never touches a device: the procedure does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tactcal.perception.tactile import Contact, taxel_to_metres
from tactcal.phases import Phase
from tactcal.profile import EP1Params, EP2Params, EP3Params, SensorProfile
from tactcal.run.servo import ServoGoal


@dataclass
class Tick:
    t: float  # s since the primitive began
    dt: float
    contact: Contact
    g_T_e: np.ndarray  # this tick's flange pose (measured joints)


class Primitive:
    name: Phase
    max_s = 60.0  # a primitive that runs longer than this is a fault
    needs_contact = True
    gravity = False  # True: the arm is guided by a person (teach-in)

    def step(self, k: Tick) -> ServoGoal | None:
        raise NotImplementedError

    def progress(self, k: Tick) -> float:
        return min(1.0, k.t / self.max_s)

    def report(self) -> dict:
        """What the primitive did, for the phase's summary (recorded, reported)."""
        return {}


class TeachIn(Primitive):
    """Gravity compensation: a person guides the tool to the tip; ends on contact."""

    name = Phase.TEACH_IN
    needs_contact = False
    gravity = True

    def __init__(self, timeout_s: float, confirm_ticks: int = 3) -> None:
        self.max_s = timeout_s
        self._seen = 0
        self._confirm = confirm_ticks

    def step(self, k: Tick) -> ServoGoal | None:
        self._seen = self._seen + 1 if k.contact.found else 0
        return None if self._seen >= self._confirm else ServoGoal(force=False)


class Hold(Primitive):
    """Hold the force along the normal for a while (after teach-in, between primitives)."""

    name = Phase.SETTLE

    def __init__(self, duration_s: float) -> None:
        self.duration = duration_s
        self.max_s = duration_s + 1.0

    def step(self, k: Tick) -> ServoGoal | None:
        return None if k.t >= self.duration else ServoGoal()

    def progress(self, k: Tick) -> float:
        return min(1.0, k.t / max(self.duration, 1e-9))


class GotoContact(Primitive):
    """Slide until the contact sits at a goal point on the pad."""

    name = Phase.GOTO

    def __init__(self, goal_m: np.ndarray, speed: float, reach: float, k_c: float) -> None:
        self.goal = np.asarray(goal_m, float)
        self.speed, self.reach, self.k_c = speed, reach, k_c
        self.max_s = 0.12 / speed + 5.0

    def step(self, k: Tick) -> ServoGoal | None:
        c = k.contact
        if not c.found:
            return ServoGoal()
        return slide_towards(c.xy, self.goal, self.speed, self.reach, self.k_c)


def slide_towards(c: np.ndarray, goal: np.ndarray, speed: float, reach: float,
                  k_c: float) -> ServoGoal | None:
    """Pad velocity that brings the contact to ``goal`` in a straight line, slowing at the end."""
    d = goal - c
    dist = float(np.linalg.norm(d))
    if dist < reach:
        return None
    v = min(speed, 2.0 * k_c * dist + 0.002)
    return ServoGoal(v_s=-(d / dist) * v)  # the contact moves against the pad


class EP1(Primitive):
    """Slide the pad along +x of the current estimate until the contact nears the border."""

    name = Phase.EP1

    def __init__(self, p: EP1Params, sensor: SensorProfile) -> None:
        self.p = p
        self.half = np.array(sensor.size_m) / 2.0 - p.border_m
        self.max_s = p.max_travel_m / p.speed_m_s + 3.0
        self._start: np.ndarray | None = None

    def step(self, k: Tick) -> ServoGoal | None:
        c = k.contact
        if c.found:
            if self._start is None:
                self._start = c.xy
            if np.any(np.abs(c.xy) >= self.half):
                return None
            if np.linalg.norm(c.xy - self._start) >= self.p.max_travel_m:
                return None
        ramp = min(1.0, k.t / 0.3)  # no step in velocity
        return ServoGoal(v_s=np.array([self.p.speed_m_s * ramp, 0.0]))


class EP2(Primitive):
    """The paper's square: slide the contact through the goal taxels in turn.

    With ``enough`` (asked each time a goal is reached, from ``min_goals`` on), the square ends
    at the first goal after which the data pin what EP2 is there to pin.
    """

    name = Phase.EP2

    def __init__(self, p: EP2Params, sensor: SensorProfile,
                 enough: Callable[[], bool] | None = None, min_goals: int = 1) -> None:
        self.p = p
        self.goals = [taxel_to_metres(sensor, col, row) for col, row in p.corners_taxel]
        self.i = 0
        self.enough, self.min_goals = enough, min_goals
        self.ended_early = False
        path = sum(np.linalg.norm(b - a) for a, b in zip(self.goals, self.goals[1:], strict=False))
        self.max_s = (path + 0.06) / p.speed_m_s + 5.0 * len(self.goals)

    def step(self, k: Tick) -> ServoGoal | None:
        c = k.contact
        if not c.found:
            return ServoGoal()
        while self.i < len(self.goals):
            goal = slide_towards(c.xy, self.goals[self.i], self.p.speed_m_s, self.p.reach_m,
                                 self.p.k_contact)
            if goal is not None:
                return goal
            self.i += 1
            if (self.enough is not None and self.min_goals <= self.i < len(self.goals)
                    and self.enough()):
                self.ended_early = True
                return None
        return None

    def progress(self, k: Tick) -> float:
        return self.i / len(self.goals)

    def report(self) -> dict:
        return {"goals_reached": self.i, "ended_early": self.ended_early} if self.enough else {}


class EP3(Primitive):
    """Roll the flange about its own x, y, z axes, one sinusoidal cycle of angular velocity at
    a time (each cycle brings the flange back to where it began).

    The paper rolls each axis for all its cycles in turn (x x y y z z). With ``interleave`` the
    cycles go in passes over the axes (x y z x y z), so that after the first pass every
    direction of the translation has been seen and ``enough`` (asked after each later cycle)
    can end the rolls as soon as the data pin it.

    The contact is held where it was (tangential feedback) and the rotation
    pivots about the estimated contact point. Each axis ramps its amplitude
    up over its first period, and the roll is scaled down while the force
    strays, so an early, poor translation estimate cannot push the pad off
    the tip (the paper: "we manually limit the rolling scale").
    """

    name = Phase.EP3

    def __init__(self, p: EP3Params, f_des: float,
                 enough: Callable[[], bool] | None = None) -> None:
        self.p = p
        self.f_des = f_des
        n = p.cycles_per_axis
        self.schedule = (list(p.axes) * n if p.interleave
                         else [a for a in p.axes for _ in range(n)])
        self.max_s = len(self.schedule) * p.period_s + 2.0
        self._hold: np.ndarray | None = None
        self._scale = 1.0
        self.enough = enough
        self._j = 0  # the cycle running
        self._cycle_t0 = 0.0
        self._axis_t0 = 0.0  # when the current axis began (its amplitude ramps from there)
        self.ended_early = False

    def step(self, k: Tick) -> ServoGoal | None:
        c = k.contact
        if self._hold is None and c.found:
            self._hold = c.xy
        if k.t - self._cycle_t0 >= self.p.period_s:  # a cycle ended: the flange is back
            self._j += 1
            self._cycle_t0 += self.p.period_s
            if self._j >= len(self.schedule):
                return None
            if (self.enough is not None and self._j >= len(self.p.axes) and self.enough()):
                self.ended_early = True
                return None
            if self.schedule[self._j] != self.schedule[self._j - 1]:
                self._axis_t0 = self._cycle_t0
        tau = k.t - self._axis_t0
        env = min(1.0, 0.25 + 0.75 * tau / self.p.period_s)
        ferr = abs(self.f_des - (c.force_n if c.found else 0.0)) / self.f_des
        target = float(np.clip(1.5 - ferr * 1.5, 0.1, 1.0))  # full roll within 1/3 of f_des
        self._scale += (target - self._scale) * min(1.0, k.dt / 0.1)
        w = np.zeros(3)
        w["xyz".index(self.schedule[self._j])] = (self.p.amplitude_rad_s * env * self._scale
                                                  * np.sin(2 * np.pi * tau / self.p.period_s))
        return ServoGoal(w_e=w, c_goal=self._hold, k_c=self.p.k_contact, pivot=True)

    def progress(self, k: Tick) -> float:
        done = (self._j + (k.t - self._cycle_t0) / self.p.period_s) / len(self.schedule)
        return min(1.0, done)

    def report(self) -> dict:
        return {"cycles": self._j, "ended_early": self.ended_early} if self.enough else {}


class Retreat(Primitive):
    """Back the pad off the tip along the normal."""

    name = Phase.RETREAT
    needs_contact = False

    def __init__(self, distance_m: float = 0.02, speed_m_s: float = 0.01) -> None:
        self.duration = distance_m / speed_m_s
        self.speed = speed_m_s
        self.max_s = self.duration + 1.0

    def step(self, k: Tick) -> ServoGoal | None:
        if k.t >= self.duration:
            return None
        ramp = min(1.0, k.t / 0.3, (self.duration - k.t) / 0.3)
        return ServoGoal(force=False, v_n=-self.speed * max(ramp, 0.0))
