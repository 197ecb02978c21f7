"""Verification of a calibrated tool frame on the arm: checks a wrong frame cannot pass.

    teach-in (gravity compensation, a person guides the tool to the tip)
    -> settle -> move the contact to the pad centre
    -> pivot test: rotate the tool about the calibrated contact point, about
       several tool axes in turn, by +-angle; no tangential contact feedback
    -> tracking test: the paper's EP2 square, each side planned from the
       measured contact and driven open loop in the calibrated frame
    -> retreat

The servo steers with the frame under test (the YAML's ``e_R_s`` and
``r_es``) and never with an estimate: a wrong frame shows as motion of the
contact on the pad. Three measures, all in mm:

- pivot drift: the largest distance of the contact from where it sat when
  the pivots began. Rotating by an angle a about a point that is off the tip
  by d moves the contact by about a * d (the part of d across the axis);
  rotations about the tool's x and y see the error along the normal, the
  rotation about z the error in the pad's plane.
- tracking error: the largest distance of the contact from its goal taxel
  at the end of a side of the square (after a short hold). Each side moves
  the pad in a straight line in the calibrated frame with no contact
  feedback on the way (feedback would steer round a rotation error and hide
  it), so a rotation error b about the normal puts the contact b * L off its
  goal after a side of length L. The RMS distance of the contact from the
  straight sides is reported beside it.
- chain error: the calibrated kinematic chain puts the contact point at
  ``p_e + R_e (r_es + e_R_s c)`` in the world; the tip is fixed, so over the
  whole pivot and tracking data this point must stand still. Its largest
  distance from the median point sees every error: a tilt of the normal (which
  neither test above sees) moves it along the normal as the contact crosses
  the pad, a translation error moves it as the tool pivots.

Both tests steer the flange's pose by feed-forward plus pose feedback from
the measured joints (never from the contact), so the IK's small errors and
the speed limits do not count against the frame. The thresholds are the
procedure profile's ``verify`` section. In simulation the command adds the
error against the true tool (:meth:`VerificationResult.add_truth`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter

from tactcal.devices import ControlMode, Robot, TactileSensor
from tactcal.errors import ContactLost
from tactcal.estimators.capture import Capture
from tactcal.frames import exp_so3, log_so3, rotation_angle
from tactcal.kinematics import ArmModel
from tactcal.perception.tactile import Contact, taxel_to_metres
from tactcal.phases import Phase
from tactcal.profile import ProcedureProfile, RobotProfile, SensorProfile, VerifyParams
from tactcal.recording import Recorder
from tactcal.result.toolframe import ToolFrame, check_translation
from tactcal.run.loop import Reporter, TickLoop
from tactcal.run.primitives import Hold, Primitive, Retreat, TeachIn, Tick
from tactcal.run.servo import ServoGoal

PHASE_TEXT = {
    Phase.TEACH_IN: "Teach-in: guide the tool by hand straight towards the tip until it touches, then let go",
    Phase.SETTLE: "Settle: holding the contact force",
    Phase.GOTO: "Moving the contact to the pad's centre",
    Phase.PIVOT: "Pivot test: rotating the tool about the calibrated contact point",
    Phase.TRACK: "Tracking test: the EP2 square in the calibrated frame",
    Phase.RETREAT: "Retreat: backing off the tip",
}

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def axis_vector(name: str) -> np.ndarray:
    """'x', 'y', 'z' or a sum such as 'x+y', '-x+z' -> unit vector in the tool frame."""
    v = np.zeros(3)
    for term in name.replace("-", "+-").split("+"):
        if not term:
            continue
        sign = -1.0 if term.startswith("-") else 1.0
        v += sign * np.array(AXES[term.lstrip("-")])
    return v / np.linalg.norm(v)


class _Median:
    """Running median of the last few contact positions (the centroid's noise, not its motion)."""

    def __init__(self, n: int) -> None:
        self.buf: deque = deque(maxlen=n)

    def push(self, c: Contact) -> np.ndarray | None:
        if c.found:
            self.buf.append((c.x, c.y))
        if len(self.buf) < self.buf.maxlen:
            return None
        return np.median(np.asarray(self.buf), axis=0)


def _goal(v: np.ndarray, w: np.ndarray, g_T_e: np.ndarray, e_R_s: np.ndarray) -> ServoGoal:
    """A world twist (v at the flange, w) as a servo goal in the calibrated frame, force on.

    The servo adds the force term along the calibrated normal to ``v``.
    """
    g_R_s = g_T_e[:3, :3] @ e_R_s
    return ServoGoal(v_s=g_R_s[:, :2].T @ v, v_n=float(g_R_s[:, 2] @ v), w_e=g_T_e[:3, :3].T @ w)


def _tangential(n: np.ndarray, x: np.ndarray) -> np.ndarray:
    return x - n * (n @ x)


class PivotTest(Primitive):
    """Rotate about each tool axis through 0 -> +a -> 0 -> -a -> 0 about the calibrated contact point.

    The point is fixed on the tool when the test begins: ``r_c = r_tip + e_R_s c0``
    with c0 the (filtered) contact after the first hold and ``r_tip`` the tool
    origin moved to the tip's depth in the foam. The flange's pose is servoed
    on the rotation about that point (feed-forward plus pose feedback, so the
    IK's small errors and the speed limits do not count against the frame);
    the force servo holds the contact along the calibrated normal; nothing
    looks at where the contact goes. Each quarter is a half-cosine in speed,
    as slow as needed to keep the flange under the robot's linear and angular
    speed limits with this lever.
    """

    name = Phase.PIVOT

    def __init__(self, axes: list[str], e_R_s: np.ndarray, r_tip: np.ndarray, p: VerifyParams,
                 max_speed_m_s: float, max_rate_rad_s: float, k_pose: float = 15.0) -> None:
        self.names = list(axes)
        self.e_R_s, self.r_tip = e_R_s, r_tip
        self.axes_s = [axis_vector(a) for a in axes]
        self.k = k_pose
        self.angle = p.pivot_angle_rad
        # the servo clips linear and angular speed separately, which would bend the pivot:
        # stay at 80 % of both (peak rate of a half-cosine quarter: angle * pi / (2 quarter))
        lever = float(np.linalg.norm(r_tip)) + 0.06  # flange to any point of the pad
        peak = min(0.8 * max_speed_m_s / lever, 0.8 * max_rate_rad_s)
        self.quarter = max(p.pivot_quarter_s, self.angle * np.pi / (2 * peak))
        self.hold = p.hold_s
        self.per_axis = self.hold + 4 * self.quarter
        self.max_s = self.per_axis * len(axes) + 2.0
        self._filt = _Median(p.filter_samples)
        self._ref: np.ndarray | None = None
        self.drift = np.zeros(len(axes))

    def _angle(self, tau: float) -> tuple[float, float]:
        """Angle and rate at ``tau`` into an axis (after its hold)."""
        if tau <= 0.0:
            return 0.0, 0.0
        s = tau / self.quarter
        j = min(int(s), 3)
        a, b = (0.0, 1.0, 0.0, -1.0, 0.0)[j:j + 2]
        u = min(s - j, 1.0)
        theta = self.angle * (a + (b - a) * (1 - np.cos(np.pi * u)) / 2)
        rate = (b - a) * self.angle * np.pi / (2 * self.quarter) * np.sin(np.pi * u)
        return theta, rate

    def step(self, k: Tick) -> ServoGoal | None:
        c = self._filt.push(k.contact)
        i = int(k.t // self.per_axis)
        if i >= len(self.axes_s):
            return None
        tau = k.t - i * self.per_axis
        g = k.g_T_e
        R_e, p_e = g[:3, :3], g[:3, 3]
        if self._ref is None:
            if c is None or tau < self.hold:
                return ServoGoal()
            self._ref = c
            self._r_c = self.r_tip + self.e_R_s[:, :2] @ c
            self._x0 = p_e + R_e @ self._r_c
            self._R0 = R_e.copy()
            self._axes_g = [R_e @ self.e_R_s @ a for a in self.axes_s]
        if c is not None:
            self.drift[i] = max(self.drift[i], float(np.linalg.norm(c - self._ref)))
        theta, rate = self._angle(tau - self.hold)
        a = self._axes_g[i]
        R_des = exp_so3(theta * a) @ self._R0
        w = rate * a + self.k * log_so3(R_des @ R_e.T)
        lever = R_e @ self._r_c
        n = R_e @ self.e_R_s[:, 2]
        v = -np.cross(w, lever) - self.k * _tangential(n, p_e + lever - self._x0)
        return _goal(v, w, g, self.e_R_s)

    def progress(self, k: Tick) -> float:
        return min(1.0, k.t / (self.per_axis * len(self.axes_s)))

    def summary(self) -> dict:
        return {"drift_mm": {n: float(d * 1000) for n, d in zip(self.names, self.drift, strict=True)},
                "max_drift_mm": float(self.drift.max() * 1000) if self._ref is not None else float("nan"),
                "angle_rad": self.angle, "quarter_s": self.quarter, "per_axis_s": self.per_axis,
                "start_contact_m": None if self._ref is None else self._ref.tolist()}


class TrackingTest(Primitive):
    """Slide the contact through the goal taxels; each side open loop in the calibrated frame.

    Per side: hold ``hold_s`` and take the filtered contact as the side's start,
    then move the pad by ``-e_R_s (goal - start)`` (the tip is fixed, so the
    contact moves the other way) along a straight world line with a
    half-cosine profile (mean speed ``tracking_speed_m_s``), the flange's
    orientation held. The flange follows that line by pose feedback; the
    force servo holds the contact; nothing looks at the contact on the way.
    The contact at the end of the next hold is the side's end; its distance
    from the goal is the side's error.
    """

    name = Phase.TRACK

    def __init__(self, goals_m: list[np.ndarray], e_R_s: np.ndarray, p: VerifyParams,
                 k_pose: float = 15.0) -> None:
        self.goals = [np.asarray(g, float) for g in goals_m]
        self.e_R_s = e_R_s
        self.k = k_pose
        self.speed = p.tracking_speed_m_s
        self.hold = p.hold_s
        self._filt = _Median(p.filter_samples)
        self.i = 0
        self._t0 = 0.0  # start of the current stage (hold or move)
        self._moving = False
        self._start: np.ndarray | None = None
        self._p0: np.ndarray | None = None  # flange position and orientation to hold / start from
        self._R0 = np.eye(3)
        self._D = np.zeros(3)
        self._len = 0.0
        self._T = 0.0
        self.sides: list[dict] = []
        self._cross: list[float] = []
        path = sum(np.linalg.norm(b - a) for a, b in zip(self.goals, self.goals[1:], strict=False))
        self.max_s = (path + 0.08) / self.speed + (2 * self.hold + 1.0) * (len(self.goals) + 1)

    def _servo(self, g: np.ndarray, s: float, s_dot: float) -> ServoGoal:
        R_e, p_e = g[:3, :3], g[:3, 3]
        n = R_e @ self.e_R_s[:, 2]
        p_des = self._p0 + self._D * s
        v = self._D * s_dot - self.k * _tangential(n, p_e - p_des)
        w = self.k * log_so3(self._R0 @ R_e.T)
        return _goal(v, w, g, self.e_R_s)

    def step(self, k: Tick) -> ServoGoal | None:
        c = self._filt.push(k.contact)
        g = k.g_T_e
        if self._p0 is None:
            self._p0, self._R0 = g[:3, 3].copy(), g[:3, :3].copy()
        t = k.t - self._t0
        if self._moving:
            if c is not None:
                self._cross.append(_segment_distance(c, self._start, self.goals[self.i]))
            if t < self._T:
                u = np.pi * t / self._T
                return self._servo(g, (1 - np.cos(u)) / 2, np.pi / (2 * self._T) * np.sin(u))
            self._moving = False
            self._p0 = self._p0 + self._D
            self._D = np.zeros(3)
            self._t0 = k.t
            return self._servo(g, 0.0, 0.0)
        if t < self.hold or c is None:
            return self._servo(g, 0.0, 0.0)
        if self._start is not None:  # the end of side i
            self.sides.append({"goal_m": self.goals[self.i].tolist(), "start_m": self._start.tolist(),
                               "end_m": c.tolist(),
                               "error_mm": float(np.linalg.norm(c - self.goals[self.i]) * 1000),
                               "length_mm": self._len * 1000})
            self.i += 1
        if self.i >= len(self.goals):
            return None
        self._start = c
        d = self.goals[self.i] - c
        self._len = float(np.linalg.norm(d))
        self._D = -(self._R0 @ self.e_R_s[:, :2]) @ d
        self._T = max(self._len / self.speed, 0.2)
        self._moving = True
        self._t0 = k.t
        return self._servo(g, 0.0, 0.0)

    def progress(self, k: Tick) -> float:
        return self.i / len(self.goals)

    def summary(self) -> dict:
        errs = [s["error_mm"] for s in self.sides]
        cross = np.asarray(self._cross) * 1000
        return {"sides": self.sides, "max_error_mm": float(max(errs)) if errs else float("nan"),
                "rms_cross_track_mm": float(np.sqrt(np.mean(cross**2))) if cross.size else float("nan"),
                "max_cross_track_mm": float(cross.max()) if cross.size else float("nan")}


def _segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    L2 = float(ab @ ab)
    s = 0.0 if L2 < 1e-18 else float(np.clip((c - a) @ ab / L2, 0.0, 1.0))
    return float(np.linalg.norm(c - (a + s * ab)))


@dataclass
class MeasuredError:
    """One line of a verification's verdict: an error the arm measured against its limit (not
    doctor's :class:`tactcal.devices.Check`)."""

    name: str
    value: float
    limit: float
    unit: str
    text: str

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.value) and self.value <= self.limit)

    def to_dict(self) -> dict:
        return {"name": self.name, "value": self.value, "limit": self.limit, "unit": self.unit,
                "passed": self.passed, "text": self.text}


@dataclass
class VerificationResult:
    frame: ToolFrame
    checks: list[MeasuredError]
    pivot: dict
    tracking: dict
    chain: dict
    phases: list[dict]
    robot_time_s: float
    ticks: int
    samples: dict  # t, p_e, R_e, c, ok, phase (for reports)
    params: VerifyParams
    pad_m: tuple[float, float]
    warnings: list[str] = field(default_factory=list)
    truth: dict | None = None  # simulation: error against the true tool

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def pivot_drift_mm(self) -> float:
        return self.pivot["max_drift_mm"]

    @property
    def tracking_error_mm(self) -> float:
        return self.tracking["max_error_mm"]

    @property
    def chain_error_mm(self) -> float:
        return self.chain["max_mm"]

    def add_truth(self, e_T_s_true: np.ndarray, p: VerifyParams) -> None:
        """Simulation only: compare the frame under test with the true tool."""
        T = self.frame.T
        dt = float(np.linalg.norm(T[:3, 3] - e_T_s_true[:3, 3]) * 1000)
        dr = float(np.degrees(rotation_angle(T[:3, :3], e_T_s_true[:3, :3])))
        self.truth = {"translation_mm": dt, "rotation_deg": dr}
        self.checks.append(MeasuredError("truth translation", dt, p.max_truth_translation_mm, "mm",
                                 "simulation: r_es against the true tool"))
        self.checks.append(MeasuredError("truth rotation", dr, p.max_truth_rotation_deg, "deg",
                                 "simulation: e_R_s against the true tool"))


def chain_error(samples: dict, e_R_s: np.ndarray, r_es: np.ndarray, phases: tuple[str, ...],
                filter_samples: int) -> dict:
    """How far the calibrated chain's contact point wanders in the world (it must not)."""
    use = samples["ok"] & np.isin(samples["phase"], phases)
    if use.sum() < 10:
        return {"max_mm": float("nan"), "rms_mm": float("nan"), "samples": int(use.sum()),
                "tip_world_m": None}
    x = samples["p_e"][use] + np.einsum("nij,nj->ni", samples["R_e"][use],
                                        r_es + samples["c"][use] @ e_R_s.T)
    if filter_samples > 1:  # centroid and encoder noise, not motion (the median keeps steps sharp)
        x = median_filter(x, size=(filter_samples, 1), mode="nearest")
    tip = np.median(x, axis=0)
    d = np.linalg.norm(x - tip, axis=1)
    return {"max_mm": float(d.max() * 1000), "rms_mm": float(np.sqrt(np.mean(d**2)) * 1000),
            "samples": int(use.sum()), "tip_world_m": tip.tolist()}


class Verification(TickLoop):
    """One verification run of a tool frame over a robot and a sensor."""

    PHASE_TEXT = PHASE_TEXT

    def __init__(self, frame: ToolFrame, robot: Robot, sensor: TactileSensor,
                 robot_profile: RobotProfile, sensor_profile: SensorProfile,
                 procedure: ProcedureProfile, recorder: Recorder | None = None,
                 reporter: Reporter | None = None, arm: ArmModel | None = None) -> None:
        self.log = Capture(sensor_profile, cap=1 << 14)  # verify's samples: its sink
        super().__init__(robot, sensor, robot_profile, sensor_profile, procedure, self.log,
                         recorder=recorder, reporter=reporter, arm=arm)
        check_translation(frame.translation)  # a frame built in Python skipped load()
        self.frame = frame
        self.observer.take_sensor_delay(frame.sensor_delay_s)  # the cell's, as calibrated
        self.e_R_s = frame.rotation
        self.r_es = frame.translation
        # the contact point the pivots turn about is the tip, which sits in the foam
        depth = sensor_profile.compliance_m_per_n * procedure.servo.f_des_n
        self._r_pivot = self.r_es - depth * self.e_R_s[:, 2]
        self.pivot: dict = {}
        self.tracking: dict = {}

    # ------------------------------------------------------------------ the loop's hooks

    def _summary(self, prim: Primitive, observed: dict) -> dict:
        observed = {"phase": Phase(prim.name).value, **observed}
        if isinstance(prim, (PivotTest, TrackingTest)):
            observed.update(prim.summary())
        return observed

    def _tool(self) -> tuple[np.ndarray, np.ndarray]:
        return self.e_R_s, self._r_pivot

    # ------------------------------------------------------------------ the run

    def run(self) -> VerificationResult:
        self._open()
        try:
            self._execute(self._sequence)
        except ContactLost as exc:
            if self.log.phase in (Phase.GOTO, Phase.PIVOT, Phase.TRACK):
                # the servo presses along the frame's normal: a frame far off slides off the tip
                raise ContactLost(f"{exc}. During verify this usually means the tool frame is far "
                                  "off (the servo presses along its normal): calibrate again") from None
            raise
        return self._result()

    def _sequence(self) -> None:
        pp, v = self.pp, self.pp.verify
        self._set_mode(ControlMode.GRAVITY)
        self._run(TeachIn(pp.teach_in.timeout_s))
        self._set_mode(ControlMode.POSITION)
        self._run(Hold(pp.servo.settle_s))
        self._goto(np.zeros(2))
        self.pivot = self._run(PivotTest(v.pivot_axes, self.e_R_s, self._r_pivot, v,
                                         self.rp.max_linear_speed_m_s,
                                         self.rp.max_angular_speed_rad_s))
        goals = [taxel_to_metres(self.sp, col, row) for col, row in pp.ep2.corners_taxel]
        self.tracking = self._run(TrackingTest(goals, self.e_R_s, v))
        self._run(Retreat())
        self._set_mode(ControlMode.MONITOR)

    def _result(self) -> VerificationResult:
        v = self.pp.verify
        samples = self.log.arrays()
        chain = chain_error(samples, self.e_R_s, self.r_es, (Phase.PIVOT.value, Phase.TRACK.value),
                            v.filter_samples)
        checks = [
            MeasuredError("pivot drift", self.pivot["max_drift_mm"], v.max_pivot_drift_mm, "mm",
                  "contact motion on the pad while pivoting"),
            MeasuredError("tracking error", self.tracking["max_error_mm"], v.max_tracking_error_mm, "mm",
                  "contact off its goal after a side"),
            MeasuredError("chain error", chain["max_mm"], v.max_chain_error_mm, "mm",
                  "chain's contact point moving in the world"),
        ]
        return VerificationResult(frame=self.frame, checks=checks, pivot=self.pivot,
                                  tracking=self.tracking, chain=chain, phases=self.phases,
                                  robot_time_s=self._moving_s, ticks=self.ticks, samples=samples,
                                  params=v, pad_m=self.sp.size_m, warnings=self.warnings)
