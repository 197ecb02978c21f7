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


class Settle(Primitive):
    """Hold the force until the servo has it: within ``tolerance`` (a share of ``f_des``) for
    ``steady_s`` on end, at most ``duration_s`` (then it ends anyway, as :class:`Hold`)."""

    name = Phase.SETTLE

    def __init__(self, f_des: float, tolerance: float, steady_s: float,
                 duration_s: float) -> None:
        self.f_des, self.tol, self.steady_s = f_des, tolerance, steady_s
        self.duration = duration_s
        self.max_s = duration_s + 1.0
        self._since: float | None = None

    def step(self, k: Tick) -> ServoGoal | None:
        c = k.contact
        if c.found and abs(c.force_n - self.f_des) <= self.tol * self.f_des:
            self._since = k.t if self._since is None else self._since
            if k.t - self._since >= self.steady_s:
                return None
        else:
            self._since = None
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


# EP1 slides at least this many taxel pitches before its angle counts: the mirrored-map check
# (tactcal.estimators.diagnosis.handedness) needs that much of a first direction beside the
# slide across it that follows
MIN_STEER_PITCHES = 3.0


class EP1(Primitive):
    """Slide the pad along +x of the current estimate until the contact nears the border.

    With ``steer_rad``, the slide ends as soon as its trajectory gives the angle about the
    normal (EST1) to that 1-sigma (after at least ``MIN_STEER_PITCHES`` taxel pitches): enough
    to steer the motions that follow, which pin the rotation themselves.
    """

    name = Phase.EP1

    def __init__(self, p: EP1Params, sensor: SensorProfile, steer_rad: float | None = None) -> None:
        self.p = p
        self.half = np.array(sensor.size_m) / 2.0 - p.border_m
        self.max_s = p.max_travel_m / p.speed_m_s + 3.0
        self._start: np.ndarray | None = None
        self.steer_rad = steer_rad
        self.pitch = sensor.pitch_m
        self._pts: list[np.ndarray] = []
        self.angle_std_rad: float | None = None
        self.last_xy = np.zeros(2)  # the contact of its last tick in contact

    @property
    def first_xy(self) -> np.ndarray:
        """The contact where the slide began (its last tick's if none was seen)."""
        return self.last_xy if self._start is None else self._start

    def step(self, k: Tick) -> ServoGoal | None:
        c = k.contact
        if c.found:
            self.last_xy = c.xy
            if self._start is None:
                self._start = c.xy
            if np.any(np.abs(c.xy) >= self.half):
                return None
            if np.linalg.norm(c.xy - self._start) >= self.p.max_travel_m:
                return None
            if self.steer_rad is not None:
                self._pts.append(c.xy)
                if len(self._pts) % 25 == 0 and self._steered():
                    return None
        ramp = min(1.0, k.t / 0.3)  # no step in velocity
        return ServoGoal(v_s=np.array([self.p.speed_m_s * ramp, 0.0]))

    def _steered(self) -> bool:
        """The trajectory so far fixes its direction to ``steer_rad`` (1-sigma): the
        scatter across the line over its spread along it, one sample per pitch of travel
        counted as independent (the taxels' bias pattern)."""
        pts = np.array(self._pts)
        centred = pts - pts.mean(axis=0)
        evals = np.linalg.eigvalsh(centred.T @ centred / len(pts))
        travel = float(np.linalg.norm(pts[-1] - pts[0]))
        if travel < MIN_STEER_PITCHES * self.pitch or evals[1] <= 0.0:
            return False
        n_eff = travel / self.pitch
        self.angle_std_rad = float(np.sqrt(max(evals[0], 0.0) / evals[1] / n_eff))
        return self.angle_std_rad <= self.steer_rad

    def report(self) -> dict:
        return ({} if self.steer_rad is None or self.angle_std_rad is None
                else {"angle_std_rad": self.angle_std_rad})


class EP2(Primitive):
    """The paper's square: slide the contact through the goal taxels in turn.

    With ``enough`` (asked each time a goal is reached, from ``min_goals`` on), the square ends
    at the first goal after which the data pin what EP2 is there to pin.
    """

    name = Phase.EP2

    def __init__(self, p: EP2Params, sensor: SensorProfile,
                 enough: Callable[[], bool] | None = None, min_goals: int = 1,
                 ramp_s: float = 0.0) -> None:
        self.p = p
        # the speed ramps up over this long: a contact already sliding (active exploration's
        # last slide) turns towards the first goal without a step in velocity
        self.ramp_s = ramp_s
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
            speed = self.p.speed_m_s * (min(1.0, max(k.t / self.ramp_s, 0.05))
                                        if self.ramp_s > 0.0 else 1.0)
            goal = slide_towards(c.xy, self.goals[self.i], speed, self.p.reach_m,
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


class ActiveEP3(Primitive):
    """EP3 as active exploration: each roll cycle, and each slide of the contact to a goal on
    the pad, is chosen when the one before it ends (:mod:`tactcal.run.exploration`); the contact
    slides while the flange rolls. Ends at the end of a cycle (the flange back where the
    cycle began) once ``done()``, at the latest after ``max_cycles`` rolls.

    ``roll(t, contact_xy)`` gives (unit flange axis, signed peak rate rad/s, period s) or None (nothing
    left to roll for: a short still cycle, so that the slides can finish); ``goal(t,
    contact_xy)`` gives the next goal on the pad or None (hold the contact where it is).
    The amplitude ramps up over the first cycle and the roll is scaled down while the force
    strays, as in :class:`EP3`.
    """

    name = Phase.EP3
    STILL_S = 0.5  # a cycle without a roll: how often the end is asked meanwhile

    def __init__(self, p: EP3Params, f_des: float, slide_speed: float, roll_slide_speed: float,
                 reach: float,
                 roll: Callable[[float, np.ndarray], tuple[np.ndarray, float, float] | None],
                 goal: Callable[[float, np.ndarray], np.ndarray | None],
                 done: Callable[[], bool], max_cycles: int) -> None:
        self.p, self.f_des = p, f_des
        self.speed, self.roll_speed, self.reach = slide_speed, roll_slide_speed, reach
        self._roll, self._goal, self._done = roll, goal, done
        self.max_cycles = max_cycles
        self.max_s = 2.0 * max_cycles * p.period_s + 20.0
        self._scale = 1.0
        self._cycle_t0: float | None = None
        self._cycle_s = 0.0
        self._axis, self._rate = np.zeros(3), 0.0
        self._rolls = 0
        self._first = True
        self._set: np.ndarray | None = None  # the moving contact goal (set-point) on the pad
        self._target: np.ndarray | None = None
        self._arrived_t: float | None = None
        self.ended_early = False
        self.slides = 0

    def _next_cycle(self, k: Tick) -> bool:
        """A cycle ended (or none began): choose the next one; False when the primitive ends."""
        if self._cycle_t0 is not None:
            self._cycle_t0 += self._cycle_s
            if self._done():
                self.ended_early = True
                return False
            if self._rolls >= self.max_cycles or k.t >= self.max_s - 2.0 * self.p.period_s:
                return False
        else:
            self._cycle_t0 = k.t
        chosen = self._roll(k.t, k.contact.xy)
        if chosen is None:
            self._axis, self._rate, self._cycle_s = np.zeros(3), 0.0, self.STILL_S
        else:
            self._axis, self._rate = np.asarray(chosen[0], float), float(chosen[1])
            self._cycle_s = float(chosen[2])
            self._first = self._rolls == 0
            self._rolls += 1
        return True

    def _slide(self, k: Tick) -> np.ndarray:
        """The set-point's velocity on the pad; moves it towards the goal."""
        c = k.contact.xy
        if self._set is None:
            self._set = c.copy()
        if self._target is None or (
                np.linalg.norm(self._target - self._set) < 1e-9
                and (np.linalg.norm(c - self._target) < self.reach
                     or k.t - (self._arrived_t or k.t) > 0.5)):
            goal = self._goal(k.t, c)
            self._set = c.copy()  # from where the contact is
            self._target = self._set.copy() if goal is None else np.asarray(goal, float)
            self._arrived_t = None
            self._leg_t0 = k.t
            if goal is not None:
                self.slides += 1
        d = self._target - self._set
        dist = float(np.linalg.norm(d))
        if dist < 1e-9:
            self._arrived_t = self._arrived_t if self._arrived_t is not None else k.t
            return np.zeros(2)
        v = (self.roll_speed if self._rate else self.speed) * min(1.0, (k.t - self._leg_t0) / 0.3)
        step = min(dist, v * k.dt)
        self._set = self._set + d / dist * step
        return d / dist * (step / k.dt)

    def step(self, k: Tick) -> ServoGoal | None:
        c = k.contact
        if not c.found:
            return ServoGoal()
        if (self._cycle_t0 is None or k.t - self._cycle_t0 >= self._cycle_s) \
                and not self._next_cycle(k):
            return None
        v_c = self._slide(k)
        tau = k.t - self._cycle_t0
        w = np.zeros(3)
        if self._rate:
            env = min(1.0, 0.25 + 0.75 * tau / self._cycle_s) if self._first else 1.0
            ferr = abs(self.f_des - c.force_n) / self.f_des
            target = float(np.clip(1.5 - ferr * 1.5, 0.1, 1.0))  # full roll within 1/3 of f_des
            self._scale += (target - self._scale) * min(1.0, k.dt / 0.1)
            w = self._axis * (self._rate * env * self._scale
                              * np.sin(2 * np.pi * tau / self._cycle_s))
        # the contact follows the set-point: the pad moves against it
        return ServoGoal(w_e=w, v_s=-v_c, c_goal=self._set, k_c=self.p.k_contact, pivot=True)

    def progress(self, k: Tick) -> float:
        return min(1.0, self._rolls / max(1, self.max_cycles))

    def report(self) -> dict:
        return {"cycles": self._rolls, "slides": self.slides, "ended_early": self.ended_early}


class Retreat(Primitive):
    """Back the pad ``distance_m`` off the tip along the normal (the speed ramps up and down
    over ``RAMP_S``: the retreat lasts that much longer than ``distance_m / speed_m_s``)."""

    name = Phase.RETREAT
    needs_contact = False
    RAMP_S = 0.3

    def __init__(self, distance_m: float = 0.02, speed_m_s: float = 0.01) -> None:
        self.duration = distance_m / speed_m_s + self.RAMP_S
        self.speed = speed_m_s
        self.max_s = self.duration + 1.0

    def step(self, k: Tick) -> ServoGoal | None:
        if k.t >= self.duration:
            return None
        ramp = min(1.0, k.t / self.RAMP_S, (self.duration - k.t) / self.RAMP_S)
        return ServoGoal(force=False, v_n=-self.speed * max(ramp, 0.0))
