"""Active exploration: choose each next motion by what it would teach, per second, within the
bounds (docs/procedure.md).

Two kinds of decision, each made when the motion before it ends:

- a **roll** (one sinusoidal cycle of angular velocity about a flange axis, the cycle ending
  where it began): which axis, x, y, z or a combination of them, and how fast. Rolls pin the
  translation: a roll of angle theta about the unit axis ``a`` adds ``theta^2 (I - a a^T)`` to
  its information, so the axis that helps the weakest direction most lies across it;
- a **slide** of the contact to a goal on the pad: where. Slides pin the rotation: a contact
  displacement ``dc`` on the pad adds ``[dc]x^T [dc]x`` to its information, so the goal that
  helps the weakest direction most lies across that direction's axis, far from where the
  contacts have been.

Both run at once (the contact slides while the flange rolls), so the samples of a roll are
also more independent: a contact that moves a taxel pitch on the pad sees another part of the
taxels' bias pattern (:mod:`tactcal.estimators.information`).

Each candidate is scored by the information its planned samples would add, through the same
sums the stop rules read (:meth:`InformationMonitor.predicted`): the objective is the sum over
the directions of a block of ``log(std^2 / target^2)`` where positive (what is still missing,
in nats), and a candidate's score is the drop of that sum per second of robot time. Every
candidate is first cut to the bounds: the roll's peak rate to the profile's roll amplitude, the
arm's angular and linear speed caps, the joints' speed (T1's where the profile has it) and
acceleration, and the joints' travel inside their limits; the slide's goal to the pad inside
``ep1.border_m`` of its edge and within the paper's square (``ep2.corners_taxel``: nearer
the edge, the taxel health check has too few neighbours of a taxel pressed to judge it), and
away from faulty taxels (their contacts do not count).

The decisions read only the data (the information so far, the online estimate, the measured
joints), so replaying a recording makes the same ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tactcal.estimators.information import (
    InformationMonitor,
    block_eig,
    marginal,
    sample_terms,
)
from tactcal.kinematics import ArmModel, dls_velocity
from tactcal.perception.tactile import taxel_to_metres
from tactcal.profile import ProcedureProfile, RobotProfile, SensorProfile, joint_speed_bound

ROT, TRA = slice(0, 3), slice(3, 6)
PLAN_DT_S = 0.1  # the planned samples' spacing (s): fine enough for a 4 s cycle
EIG_FLOOR = 1e-3  # of the target's information: a direction not seen at all counts this much
PERIOD_SHARES = np.array([0.5, 0.75, 1.0, 1.5, 2.0])  # a roll's period, of ep3.period_s
ROLL_SLIDE_SHARE = 0.5  # of the slide speed, while a roll runs
SPEED_MARGIN = 0.9  # a plan uses at most this share of a joint's speed and acceleration bound


def _axes() -> np.ndarray:
    """The candidate roll axes: x, y, z, the six face and the four body diagonals."""
    out = [np.eye(3)[i] for i in range(3)]
    for i, j in ((0, 1), (1, 2), (0, 2)):
        for s in (1.0, -1.0):
            v = np.zeros(3)
            v[i], v[j] = 1.0, s
            out.append(v / np.sqrt(2.0))
    for sy in (1.0, -1.0):
        for sz in (1.0, -1.0):
            out.append(np.array([1.0, sy, sz]) / np.sqrt(3.0))
    return np.array(out)


CANDIDATE_AXES = _axes()


def exp_so3_many(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for many rotation vectors (N, 3) at once: (N, 3, 3)."""
    th = np.linalg.norm(phi, axis=1)
    k = np.where(th[:, None] > 1e-12, phi / np.maximum(th, 1e-300)[:, None], 0.0)
    K = np.zeros((len(phi), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3)[None] + s * K + (1.0 - c) * (K @ K)


def axis_name(a: np.ndarray) -> str:
    """``x``, ``x+y``, ``x-y+z``...: a candidate axis by its components."""
    parts = []
    for k, c in zip("xyz", a, strict=True):
        if abs(c) > 1e-9:
            parts.append(("-" if c < 0 else ("+" if parts else "")) + k)
    return "".join(parts) or "-"


def deficit(info: np.ndarray, block: slice, target: float) -> float:
    """What a block still misses: sum over its directions of log(std^2 / target^2) > 0."""
    lam = block_eig(info, block)[0] * target * target
    return float(np.sum(np.maximum(0.0, -np.log(np.maximum(lam, EIG_FLOOR)))))


def worst(info: np.ndarray, block: slice) -> tuple[float, np.ndarray]:
    """The worst 1-sigma of a block and its direction."""
    lam, vec = block_eig(info, block)
    return (float(1.0 / np.sqrt(lam[0])) if lam[0] > 1e-300 else float("inf")), vec[:, 0]


@dataclass
class Roll:
    axis: np.ndarray  # unit, flange frame
    rate: float  # peak angular speed (rad/s), signed: the direction of the swing
    period_s: float


@dataclass
class Decision:
    """One choice and why: recorded in the phase's summary, shown by bench accuracy."""

    t: float
    kind: str  # "roll" or "slide"
    what: str
    gain_nats: float  # the predicted drop of the block's deficit
    per_s: float
    std_before: float  # the block's worst 1-sigma before the motion (m or rad)
    std_after: float  # ... as predicted after it
    bound: str = ""  # what cut the roll's rate, if anything

    def as_dict(self) -> dict:
        return {"t": round(float(self.t), 3), "kind": self.kind, "what": self.what,
                "gain_nats": round(float(self.gain_nats), 3), "per_s": round(float(self.per_s), 3),
                "std_before": float(self.std_before), "std_after": float(self.std_after),
                "bound": self.bound}


@dataclass
class PlannerState:
    """What the planner reads: the run's data now."""

    q: np.ndarray  # measured joints
    g_T_e: np.ndarray  # flange pose
    e_R_s: np.ndarray  # online estimate
    r_es: np.ndarray
    contact_xy: np.ndarray  # sensor frame (m)


@dataclass
class ExplorationPlanner:
    """Chooses the rolls and the slides of active exploration (see the module)."""

    robot: RobotProfile
    sensor: SensorProfile
    procedure: ProcedureProfile
    arm: ArmModel
    monitor: InformationMonitor
    targets: tuple[float, float]  # (translation m, rotation rad)
    excluded: Callable[[], tuple[np.ndarray, np.ndarray]]  # (faulty taxels' xy, radii) now
    decisions: list[Decision] = field(default_factory=list)

    def __post_init__(self) -> None:
        pp, sp = self.procedure, self.sensor
        depth = sp.compliance_m_per_n * pp.servo.f_des_n
        self.sigma = float(np.sqrt(2.0 * sp.centroid_bias_m**2
                                   + (sp.compliance_rel_error * depth) ** 2))
        self.depth = depth
        self.half = np.array(sp.size_m) / 2.0 - pp.ep1.border_m
        self.slide_speed = pp.ep2.speed_m_s
        # while the flange rolls the contact slides slower: the roll's pivot needs most of the
        # arm's linear speed
        self.roll_slide_speed = ROLL_SLIDE_SHARE * self.slide_speed
        lim = self.arm.limits
        self.joint_speed = min(lim.v_max, joint_speed_bound(self.robot))
        self.joint_acc = lim.a_max
        # the goals: a grid over the paper's square (EP2's goals), inside the border
        corners = np.array([taxel_to_metres(sp, col, row) for col, row in pp.ep2.corners_taxel])
        lo = np.maximum(corners.min(axis=0), -self.half)
        hi = np.minimum(corners.max(axis=0), self.half)
        g = np.linspace(0.0, 1.0, 5)
        self.goals = np.array([lo + (hi - lo) * (x, y) for x in g for y in g])

    # ------------------------------------------------------------------ the state of knowledge

    def _base(self) -> tuple[np.ndarray, np.ndarray, float]:
        xy, radius = self.excluded()
        return self.monitor.sums(xy, radius)

    def _weights(self, t: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Planned samples' weights: their spacing in time and on the pad, as the monitor
        counts them; none near a faulty taxel or past the pad's usable part."""
        dt = np.diff(t, prepend=t[0] - PLAN_DT_S)
        ds = np.linalg.norm(np.diff(c[:, :2], axis=0, prepend=c[:1, :2]), axis=1)
        share = np.minimum(1.0, np.maximum(dt / self.monitor.correlation_s,
                                           ds / self.monitor.correlation_m))
        w = share / self.sigma**2
        xy, radius = self.excluded()
        if len(xy):
            d = np.linalg.norm(c[:, None, :2] - np.asarray(xy)[None], axis=2)
            w = np.where(np.any(d <= radius, axis=1), 0.0, w)
        return w

    def known(self) -> tuple[bool, bool]:
        """(translation, rotation) pinned to the targets."""
        info = marginal(*self._base())
        return (worst(info, TRA)[0] <= self.targets[0], worst(info, ROT)[0] <= self.targets[1])

    # ------------------------------------------------------------------ slides

    def _path(self, c0: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Planned sample times and contacts (N, 3) of a slide, and its duration (s)."""
        length = float(np.linalg.norm(goal - c0))
        dur = length / self.slide_speed + 0.3  # the slow-down at the goal
        n = max(2, int(np.ceil(dur / PLAN_DT_S)))
        s = np.linspace(0.0, 1.0, n)
        xy = c0[None] + s[:, None] * (goal - c0)[None]
        return np.linspace(0.0, dur, n), np.column_stack([xy, np.full(n, -self.depth)]), dur

    def next_goal(self, t: float, s: PlannerState,
                  across: np.ndarray | None = None) -> np.ndarray | None:
        """The pad goal the contact should slide to next (None: nothing left to slide for);
        with ``across`` (a direction on the pad), only goals at least 60 degrees off it.

        Once the rotation is pinned while the translation is not, the contact still slides,
        to the goal furthest away: the rolls' samples count as independent sooner."""
        base = self._base()
        info = marginal(*base)
        std0, _ = worst(info, ROT)
        if std0 <= self.targets[1]:
            if worst(info, TRA)[0] <= self.targets[0]:
                return None
            c0 = np.asarray(s.contact_xy, float)
            goal = self.goals[int(np.argmax(np.linalg.norm(self.goals - c0, axis=1)))]
            self.decisions.append(Decision(t, "slide", f"({goal[0] * 1000:+.0f}, "
                                           f"{goal[1] * 1000:+.0f}) mm", 0.0, 0.0, std0, std0,
                                           "furthest: for the rolls"))
            return goal.copy()
        d0 = deficit(info, ROT, self.targets[1])
        R_e = np.broadcast_to(s.g_T_e[:3, :3], (1, 3, 3))
        best = None
        c0 = np.asarray(s.contact_xy, float)
        for goal in self.goals:
            d = goal - c0
            if np.linalg.norm(d) < 2.0 * self.sensor.pitch_m:
                continue
            if across is not None and abs(d @ across) > 0.5 * np.linalg.norm(d) * np.linalg.norm(
                    across):
                continue
            ts, c, dur = self._path(c0, goal)
            extra = sample_terms(np.repeat(R_e, len(ts), axis=0), c, s.e_R_s, self._weights(ts, c))
            after = InformationMonitor.predicted(base, extra)
            gain = d0 - deficit(after, ROT, self.targets[1])
            if best is None or gain / dur > best[0]:
                best = (gain / dur, goal, gain, worst(after, ROT)[0])
        if best is None:
            return None
        per_s, goal, gain, std1 = best
        self.decisions.append(Decision(t, "slide", f"({goal[0] * 1000:+.0f}, "
                                       f"{goal[1] * 1000:+.0f}) mm", gain, per_s, std0, std1))
        return goal.copy()

    # ------------------------------------------------------------------ rolls

    def _rate_bounds(self, axis: np.ndarray, s: PlannerState, period: float
                     ) -> list[tuple[float, str]]:
        """For a roll about ``axis`` swinging each way (+, -): the highest peak rate the bounds
        allow, and the bound that sets it."""
        pp, rp = self.procedure, self.robot
        R_e = s.g_T_e[:3, :3]
        c = np.array([s.contact_xy[0], s.contact_xy[1], -self.depth])
        d = R_e @ (s.r_es + s.e_R_s @ c)  # flange to contact, world axes
        w = R_e @ axis
        twist = np.concatenate([-np.cross(w, d), w])  # per rad/s, pivoting about the contact
        _, J = self.arm.fk_jacobian(s.q)
        dq = dls_velocity(J, s.q, twist)  # joint speed per rad/s of roll
        slide = np.concatenate([R_e @ s.e_R_s[:, :2] @ np.array([self.roll_slide_speed, 0.0]),
                                np.zeros(3)])
        dq_slide = np.abs(dls_velocity(J, s.q, slide))  # a slide in any direction, about
        bounds = {"ep3.amplitude_rad_s": pp.ep3.amplitude_rad_s,
                  "max_angular_speed_rad_s": rp.max_angular_speed_rad_s}
        lin = float(np.linalg.norm(twist[:3]))
        if lin > 1e-9:
            bounds["max_linear_speed_m_s"] = max(
                0.0, SPEED_MARGIN * rp.max_linear_speed_m_s - self.roll_slide_speed) / lin
        big = float(np.abs(dq).max())
        if big > 1e-9:
            room = max(0.0, SPEED_MARGIN * self.joint_speed - float(dq_slide.max()))
            bounds["joint speed"] = room / big
            # a sinusoid's peak acceleration is 2 pi / period times its peak rate
            bounds["joint acceleration"] = SPEED_MARGIN * self.joint_acc * period / (
                2.0 * np.pi * big)
        # the swing: one cycle turns by up to rate * period / pi, one way; the joints' travel
        # must stay inside their limits (margins applied) on the side it goes, with half the
        # room left for what the contact servo adds
        lim = self.arm.limits
        out = []
        for sign in (1.0, -1.0):
            step = sign * dq * period / np.pi  # joint travel per rad/s of peak rate
            room = np.where(step > 0, lim.upper - s.q, s.q - lim.lower)
            with np.errstate(divide="ignore"):
                r = np.where(np.abs(step) > 1e-12, room / np.abs(step), np.inf)
            each = {**bounds, "joint limits": 0.5 * float(max(0.0, r.min()))}
            key = min(each, key=each.get)
            out.append((sign * float(each[key]), key))
        return out

    def _roll_terms(self, axis: np.ndarray, rate: float, period: float, s: PlannerState
                    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Planned samples of one roll cycle (the translation's rows do not depend on where
        the contact is; the contact slides meanwhile, which makes its samples independent
        sooner, as the monitor counts them)."""
        ts = np.arange(0.0, period, PLAN_DT_S) + PLAN_DT_S
        theta = rate * period / (2.0 * np.pi) * (1.0 - np.cos(2.0 * np.pi * ts / period))
        R_e = s.g_T_e[:3, :3] @ exp_so3_many(axis[None] * theta[:, None])
        c = np.tile([s.contact_xy[0], s.contact_xy[1], -self.depth], (len(ts), 1))
        share = min(1.0, max(PLAN_DT_S / self.monitor.correlation_s,
                             self.roll_slide_speed * PLAN_DT_S / self.monitor.correlation_m))
        return sample_terms(R_e, c, s.e_R_s, np.full(len(ts), share / self.sigma**2))

    def next_roll(self, t: float, s: PlannerState) -> Roll | None:
        """The roll of the next cycle (None: the translation is pinned): the axis, the peak
        rate and the period (``PERIOD_SHARES`` of ``ep3.period_s``, the swing at most the
        profile's own, ``amplitude_rad_s x period_s / pi``) that add the most per second."""
        base = self._base()
        info = marginal(*base)
        std0, _ = worst(info, TRA)
        if std0 <= self.targets[0]:
            return None
        d0 = deficit(info, TRA, self.targets[0])
        ep3 = self.procedure.ep3
        swing = ep3.amplitude_rad_s * ep3.period_s / np.pi
        best = None
        for period in ep3.period_s * PERIOD_SHARES:
            for axis in CANDIDATE_AXES:
                for rate, bound in self._rate_bounds(axis, s, period):
                    if abs(rate) * period / np.pi > swing:
                        rate, bound = np.sign(rate) * swing * np.pi / period, "the profile's swing"
                    if abs(rate) <= 1e-3:
                        continue
                    after = InformationMonitor.predicted(
                        base, self._roll_terms(axis, rate, period, s))
                    gain = d0 - deficit(after, TRA, self.targets[0])
                    if best is None or gain / period > best[0] / best[5]:
                        best = (gain, axis, rate, bound, worst(after, TRA)[0], period)
        if best is None:
            return None
        gain, axis, rate, bound, std1, period = best
        self.decisions.append(Decision(t, "roll", f"{'+' if rate > 0 else '-'}({axis_name(axis)}) "
                                       f"at {abs(rate):.2f} rad/s "
                                       f"for {period:.0f} s", gain, gain / period, std0, std1,
                                       bound))
        return Roll(axis.copy(), rate, period)
