"""Tracking an unknown edge by touch through the calibrated chain (the paper's demonstration).

    approach along the calibrated normal until the pad feels the edge
    -> settle -> follow the edge -> retreat

The servo steers with the tool frame under test (the YAML's ``e_R_s``,
``r_es``), never with anything the simulator knows. Following the edge, each
tick (line features of :mod:`tactcal.perception.line_features`, low-passed):

- force: the servo's Eq. 2 holds ``f_des`` along the calibrated normal;
- centring: the pad moves towards the line, ``v_s += k_offset * offset * n_line``
  (the edge is fixed: moving the pad by +d moves the line on it by -d);
- alignment: the tool turns about its normal, ``w_z = k_angle * angle`` (the
  line's angle from the pad's ``pad_axis``, x or y; at most
  ``max_turn_rate_rad_s``, so the force servo keeps up), so the line stays on that
  axis as the edge turns; the turn pivots about the
  contact (the servo's pivot term) so it does not drag the line off centre;
- sliding: the pad moves along the line at ``speed_m_s`` (ramped in, and
  slowed while the line is more than a few degrees off the axis), first
  towards the pad's +``pad_axis`` and then on along the edge, for ``length_m``
  of traced edge or until less than ``end_margin_m`` of the edge is left ahead
  of the pad's centre.

Bounded like every motion: the servo's speed caps and joint bounds, a time
limit, the tool's turn about its normal (``max_turn_rad``) and the
pad centre's distance from where the slide began (``length_m`` + 5 cm). Lost contact,
over-force, stale data and Ctrl-C end in the loop's safe stop.

Every frame's edge point (the foot of the line under the pad's centre, on
the pad's surface) is mapped to the world by the arm's forward kinematics at
the frame's sample time and the calibrated ``e_T_s``: ``x = p_e + R_e (r_es +
e_R_s [foot, 0])``, when the line reaches ``TRACE_SUPPORT_M`` beyond the foot
on both sides (no extrapolation past the edge's end). The trace is those
points averaged over each millimetre of path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tactcal.devices import ControlMode, Robot, RobotState, TactileFrame, TactileSensor
from tactcal.errors import ContactLost, SafetyStop
from tactcal.frames import rotation_angle
from tactcal.kinematics import ArmModel
from tactcal.perception.line_features import NO_LINE, LineContact, LineExtractor, LineFilter
from tactcal.perception.tactile import Contact
from tactcal.phases import Phase
from tactcal.profile import EdgeParams, ProcedureProfile, RobotProfile, SensorProfile
from tactcal.recording import Recorder
from tactcal.result.toolframe import ToolFrame, check_translation
from tactcal.run.loop import Reporter, TickLoop
from tactcal.run.primitives import Hold, Primitive, Retreat, Tick
from tactcal.run.servo import ServoGoal

PHASE_TEXT = {
    Phase.APPROACH: "Approach: moving the pad along the calibrated normal onto the edge",
    Phase.SETTLE: "Settle: holding the contact force",
    Phase.FOLLOW: "Following the edge",
    Phase.RETREAT: "Retreat: backing off the edge",
}
BIN_M = 0.001  # the trace: one point per millimetre of path
TRAVEL_MARGIN_M = 0.05  # the pad may move this much beyond the length to trace
# a point is traced only with this much line on either side of the pad's centre: past the
# edge's end the curve fit would extrapolate to a point the edge does not reach
TRACE_SUPPORT_M = 0.01
ALIGNED_RAD = 0.35  # the slide's speed falls linearly to 0 at this misalignment of the line


class Approach(Primitive):
    """Force servo with no contact yet: the pad creeps along the normal onto the edge."""

    name = Phase.APPROACH
    needs_contact = False

    def __init__(self, max_m: float, speed_m_s: float, line: Callable[[], LineContact],
                 confirm_ticks: int = 5) -> None:
        self.max_s = max_m / speed_m_s + 1.0
        self.speed = speed_m_s
        self._line = line
        self._seen = 0
        self._touched = False
        self._confirm = confirm_ticks

    def step(self, k: Tick) -> ServoGoal | None:
        found = self._line().found
        self._touched = self._touched or k.contact.found
        self._seen = self._seen + 1 if found else 0
        if self._seen >= self._confirm:
            return None
        if not self._touched:  # a steady creep, ramped in; the force servo from the first touch
            return ServoGoal(force=False, v_n=self.speed * min(1.0, k.t / 0.3))
        return ServoGoal()


class FollowEdge(Primitive):
    """Slide along the contact line, centred and aligned with the pad's x axis."""

    name = Phase.FOLLOW

    def __init__(self, p: EdgeParams, e_R_s: np.ndarray, r_es: np.ndarray,
                 line: Callable[[], LineContact], traced_m: Callable[[], float],
                 pose: Callable[[], np.ndarray]) -> None:
        self.p, self.e_R_s, self.r_es = p, e_R_s, r_es
        self._line, self._traced, self._pose = line, traced_m, pose
        self.max_s = 1.5 * p.length_m / p.speed_m_s + 5.0
        self._axis = np.array([1.0, 0.0]) if p.pad_axis == "x" else np.array([0.0, 1.0])
        self._ahead: np.ndarray | None = None
        self._target = 0.0 if p.pad_axis == "x" else np.pi / 2
        self._p0: np.ndarray | None = None
        self._R0 = np.eye(3)
        self.ended = ""
        self.turn_rad = 0.0

    def step(self, k: Tick) -> ServoGoal | None:
        g = self._pose()
        # the pad's centre through the calibrated chain: turning about the contact swings the
        # flange round it (by the tool's length times the turn), the pad's centre hardly
        centre = g[:3, 3] + g[:3, :3] @ self.r_es
        if self._p0 is None:
            self._p0, self._R0 = centre.copy(), g[:3, :3].copy()
        moved = float(np.linalg.norm(centre - self._p0))
        bound = self.p.length_m + TRAVEL_MARGIN_M
        if moved > bound:
            raise SafetyStop(f"edge tracking moved the pad {moved * 100:.1f} cm from where it "
                             f"began, beyond the bound of {bound * 100:.1f} cm: "
                             "the line on the pad is not an edge the tool slides along")
        self.turn_rad = rotation_angle(self._R0, g[:3, :3])
        if self.turn_rad > self.p.max_turn_rad:
            raise SafetyStop(f"edge tracking turned the tool {np.degrees(self.turn_rad):.0f} deg, "
                             f"beyond edge.max_turn_rad ({np.degrees(self.p.max_turn_rad):.0f} deg)")
        line = self._line()
        if not line.found:
            return ServoGoal()  # hold the force; the loop stops on a contact lost for long
        if self._traced() >= self.p.length_m:
            self.ended = "length"
            return None
        # the way ahead: the line's direction or its reverse, first the one towards the pad's
        # +pad_axis, then the one that keeps on along the edge (the pad turns under it)
        ahead, left = line.direction, line.lead
        if ahead @ (self._ahead if self._ahead is not None else self._axis) < 0:
            ahead, left = -ahead, line.tail
        self._ahead = ahead
        if left < self.p.end_margin_m:
            self.ended = "edge ended"
            return None
        # the line's angle from the pad axis, as an undirected line (within +-pi/2)
        err = (line.angle - self._target + np.pi / 2) % np.pi - np.pi / 2
        # slide once aligned (within ALIGNED_RAD), ramped in
        speed = self.p.speed_m_s * min(1.0, k.t / 0.5) * max(0.0, 1.0 - abs(err) / ALIGNED_RAD)
        v_s = speed * ahead + self.p.k_offset * line.offset * line.normal
        rate = float(np.clip(self.p.k_angle * err, -self.p.max_turn_rate_rad_s,
                             self.p.max_turn_rate_rad_s))
        w_e = self.e_R_s[:, 2] * rate
        return ServoGoal(v_s=v_s, w_e=w_e, pivot=True)

    def progress(self, k: Tick) -> float:
        return min(1.0, self._traced() / self.p.length_m)


class _Trace:
    """Every frame's edge point in the world, binned to one point per millimetre of path."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []  # t, world xyz, pad xy, angle, force
        self._bin: list[np.ndarray] = []
        self._bin_rows: list[tuple] = []
        self.points: list[np.ndarray] = []
        self.length_m = 0.0

    def add(self, t: float, x: np.ndarray, foot: np.ndarray, line: LineContact) -> None:
        self.rows.append((t, *x, *foot, line.angle, line.force_n))
        self._bin.append(x)
        if np.linalg.norm(x - self._bin[0]) >= BIN_M:
            self._close_bin()

    def _close_bin(self) -> None:
        if not self._bin:
            return
        p = np.mean(self._bin, axis=0)
        if self.points:
            self.length_m += float(np.linalg.norm(p - self.points[-1]))
        self.points.append(p)
        self._bin = []

    def finish(self) -> np.ndarray:
        self._close_bin()
        return np.asarray(self.points).reshape(-1, 3)


@dataclass
class TrackResult:
    frame: ToolFrame
    points_m: np.ndarray  # the trace in the world, one point per mm of path
    samples: np.ndarray  # per frame: t, x, y, z, pad x, pad y, angle, force
    traced_length_m: float
    max_force_n: float
    ended: str
    turn_rad: float
    phases: list[dict]
    robot_time_s: float
    ticks: int
    params: EdgeParams
    warnings: list[str] = field(default_factory=list)
    edge_rms_error_mm: float | None = None  # simulation: against the true edge
    edge_max_error_mm: float | None = None
    point_error_mm: np.ndarray | None = None

    @property
    def passed(self) -> bool:
        ok = self.traced_length_m >= self.params.min_length_m
        if self.edge_rms_error_mm is not None:
            ok = ok and bool(np.isfinite(self.edge_rms_error_mm)
                             and self.edge_rms_error_mm <= self.params.max_rms_mm)
        return ok

    def add_truth(self, distance: Callable[[np.ndarray], np.ndarray]) -> None:
        """Simulation only: the traced points' distance from the true edge."""
        if len(self.points_m) == 0:
            self.edge_rms_error_mm = self.edge_max_error_mm = float("nan")
            return
        d = distance(self.points_m) * 1000
        self.point_error_mm = d
        self.edge_rms_error_mm = float(np.sqrt(np.mean(d**2)))
        self.edge_max_error_mm = float(d.max())


class EdgeTracking(TickLoop):
    """One edge-tracking run with a tool frame over a robot and a sensor."""

    PHASE_TEXT = PHASE_TEXT

    def __init__(self, frame: ToolFrame, robot: Robot, sensor: TactileSensor,
                 robot_profile: RobotProfile, sensor_profile: SensorProfile,
                 procedure: ProcedureProfile, recorder: Recorder | None = None,
                 reporter: Reporter | None = None, arm: ArmModel | None = None) -> None:
        # the run observes itself (tactcal.perception.observation.PhaseSink): begin / observe / end below
        super().__init__(robot, sensor, robot_profile, sensor_profile, procedure, self,
                         recorder=recorder, reporter=reporter, arm=arm)
        check_translation(frame.translation)
        self.frame = frame
        self.observer.take_sensor_delay(frame.sensor_delay_s)  # the cell's, as calibrated
        self.e_R_s, self.r_es = frame.rotation, frame.translation
        self.p = procedure.edge
        # the servo's force gain for a line contact (stiffer than the tip's point)
        self.servo.p = procedure.servo.model_copy(update={"k_stiff_m_s_n": self.p.k_stiff_m_s_n})
        self.lines = LineExtractor(sensor_profile, self.p.fit_half_length_m)
        self.filter = LineFilter(self.p.filter_s)
        self.line: LineContact = NO_LINE  # filtered, what the servo steers with
        self.trace = _Trace()
        self.max_force_n = 0.0
        self._phase = ""
        self._obs: tuple[float, np.ndarray] = (0.0, np.eye(4))
        self._follow: FollowEdge | None = None

    # ------------------------------------------------------------------ the loop's hooks

    def begin(self, name: Phase) -> None:
        self._phase = name

    def observe(self, t: float, g_T_e: np.ndarray, contact: Contact,
                q: np.ndarray | None = None) -> None:
        self._obs = (t, g_T_e)
        if contact.found:
            self.max_force_n = max(self.max_force_n, contact.force_n)

    def _sense(self) -> tuple[RobotState, TactileFrame | None, Contact, np.ndarray]:
        state, frame, contact, J = super()._sense()
        raw = self.lines(frame.pressure) if frame is not None and contact.found else NO_LINE
        self.line = self.filter.update(raw, self.robot.cycle_s)
        if raw.found and self._phase == "follow" and min(raw.lead, raw.tail) >= TRACE_SUPPORT_M:
            t, g_T_e = self._obs  # the flange pose at the frame's sample time
            foot = raw.foot
            x = g_T_e[:3, 3] + g_T_e[:3, :3] @ (self.r_es + self.e_R_s[:, :2] @ foot)
            self.trace.add(t, x, foot, raw)
        return state, frame, contact, J

    def end(self) -> dict:
        out: dict = {"phase": self._phase}
        if self._phase == "follow" and self._follow is not None:
            out.update({"traced_length_m": self.trace.length_m, "ended": self._follow.ended,
                        "turn_rad": self._follow.turn_rad})
        self._phase = ""
        return out

    def _tool(self) -> tuple[np.ndarray, np.ndarray]:
        return self.e_R_s, self.r_es

    # ------------------------------------------------------------------ the run

    def run(self) -> TrackResult:
        self._open()
        try:
            self._execute(self._sequence)
        except SafetyStop as exc:
            self.rec.event(self._t_last, "edge_trace", "partial", self._trace_event())
            if isinstance(exc, ContactLost) and self._phase == Phase.FOLLOW:
                raise ContactLost(f"{exc}. While following an edge this means the edge left the "
                                 "pad (a corner sharper than the servo turns, or the edge's end "
                                 "passed) or the frame's normal is far off") from None
            raise
        result = self._result()
        self.rec.event(self._t_last, "edge_trace", "done", self._trace_event())
        return result

    def _sequence(self) -> None:
        pp = self.pp
        self._set_mode(ControlMode.POSITION)
        self._run(Approach(self.p.approach_max_m, self.p.approach_speed_m_s, lambda: self.line))
        self._run(Hold(pp.servo.settle_s))
        self._follow = FollowEdge(self.p, self.e_R_s, self.r_es, lambda: self.line,
                                  lambda: self.trace.length_m, lambda: self._g_T_e)
        self._run(self._follow)
        self._run(Retreat())
        self._set_mode(ControlMode.MONITOR)

    def _trace_event(self) -> dict:
        pts = np.asarray(self.trace.points).reshape(-1, 3)
        return {"points_m": pts.tolist(), "traced_length_m": self.trace.length_m,
                "max_force_n": self.max_force_n}

    def _result(self) -> TrackResult:
        pts = self.trace.finish()
        f = self._follow
        return TrackResult(frame=self.frame, points_m=pts,
                           samples=np.asarray(self.trace.rows, float).reshape(-1, 8),
                           traced_length_m=self.trace.length_m, max_force_n=self.max_force_n,
                           ended=f.ended if f else "", turn_rad=f.turn_rad if f else 0.0,
                           phases=self.phases, robot_time_s=self._moving_s, ticks=self.ticks,
                           params=self.p, warnings=self.warnings)
