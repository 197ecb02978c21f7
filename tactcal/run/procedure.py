"""The calibration as an explicit sequence of phases, one tick per robot cycle.

    teach-in (gravity compensation, a person guides the tool to the tip)
    -> settle -> EP1 (+EST1) -> goto centre -> EP3 (+EST3) -> EP2 (+EST2)
    -> rounds of [goto start -> EP1 -> EP2] until the rotation settles (the paper), or
       of EP2 while the data do not pin the rotation yet (explore, docs/procedure.md)
    -> retreat -> batch refinement -> ToolFrame

The tick itself (sense, safety checks, servo, command, record) and the safe
stop on every fault live in :mod:`tactcal.run.loop`, shared with the
verification; here every tick's sample goes to the run's capture and then to the online
estimators (the loop's sink, both fed through :class:`tactcal.perception.observation.Observer`),
the servo steers with their current estimate, and the batch solve and the gate take the
capture.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tactcal import __version__
from tactcal.devices import ControlMode, Robot, TactileSensor
from tactcal.errors import ContactLost, DeviceError, RefusedFrame, SafetyStop
from tactcal.estimators.batch import BatchResult
from tactcal.estimators.capture import Capture
from tactcal.estimators.diagnosis import lagging_message, mirrored_message
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.estimators.pipeline import CalibrationEstimator, EstimationError
from tactcal.estimators.solve import solve_capture
from tactcal.frames import rotation_angle
from tactcal.kinematics import ArmModel
from tactcal.phases import Phase
from tactcal.profile import ProcedureProfile, RobotProfile, SensorProfile
from tactcal.recording import Recorder
from tactcal.result.gate import check_frame
from tactcal.result.toolframe import ToolFrame, tool_frame
from tactcal.run.exploration import ExplorationPlanner, PlannerState
from tactcal.run.loop import QuietReporter, Reporter, TickLoop
from tactcal.run.primitives import EP1, EP2, EP3, ActiveEP3, Hold, Primitive, Retreat, Settle, TeachIn

__all__ = ["Calibration", "CalibrationResult", "QuietReporter", "Reporter", "PHASE_TEXT"]

# with active exploration EP2 follows a contact still sliding: its speed ramps up over this
EP2_RAMP_S = 0.3

PHASE_TEXT = {
    Phase.TEACH_IN: "Teach-in: guide the tool by hand straight towards the tip until it touches, then let go",
    Phase.SETTLE: "Settle: holding the contact force",
    Phase.EP1: "EP1: straight slide (rotation about the normal)",
    Phase.GOTO: "Moving the contact on the pad",
    Phase.EP3: "EP3: rolling the flange about x, y, z (translation)",
    Phase.EP2: "EP2: square slide (normal)",
    Phase.RETREAT: "Retreat: backing off the tip",
}


@dataclass
class CalibrationResult:
    frame: ToolFrame
    online_e_R_s: np.ndarray
    online_r_es: np.ndarray
    batch: BatchResult
    phases: list[dict]
    robot_time_s: float
    ticks: int
    warnings: list[str] = field(default_factory=list)
    estimator: CalibrationEstimator | None = None
    capture: Capture | None = None


class Calibration(TickLoop):
    """One calibration run over a robot and a sensor."""

    PHASE_TEXT = PHASE_TEXT
    FAULTS = (DeviceError, EstimationError)

    def __init__(self, robot: Robot, sensor: TactileSensor, robot_profile: RobotProfile,
                 sensor_profile: SensorProfile, procedure: ProcedureProfile,
                 recorder: Recorder | None = None, reporter: Reporter | None = None,
                 arm: ArmModel | None = None) -> None:
        self.capture = Capture(sensor_profile)
        self.est = CalibrationEstimator(sensor_profile, procedure.estimators, procedure.teach_in,
                                        procedure.explore, capture=self.capture)
        super().__init__(robot, sensor, robot_profile, sensor_profile, procedure, self.est,
                         recorder=recorder, reporter=reporter, arm=arm, capture=self.capture)

    # ------------------------------------------------------------------ the loop's hook

    def _summary(self, prim: Primitive, observed: dict) -> dict:
        if self.est.e_R_s is not None:  # the estimate so far, for a 3D view of the recording
            T_est = np.eye(4)
            T_est[:3, :3], T_est[:3, 3] = self.est.e_R_s, self.est.r_es
            self.rec.event(self._t_last, "estimate", observed.get("phase", ""), {"e_T_s": T_est})
        if isinstance(prim, ActiveEP3):  # what was chosen, and why
            observed["decisions"] = [d.as_dict() for d in self.planner.decisions]
        return observed

    def _tool(self) -> tuple[np.ndarray, np.ndarray]:
        return self.est.e_R_s, self.est.r_es

    # ------------------------------------------------------------------ the run

    def run(self) -> CalibrationResult:
        self._open()
        try:
            self._execute(self._sequence)
        except ContactLost as exc:
            # a mirrored taxel map sends the first move in a new direction the wrong way
            h = self.est.handedness()
            if h.mirrored:
                lost = str(exc).partition(":")[0]  # "contact lost during goto for ... s"
                raise ContactLost(f"{lost}: not the object, most likely: {mirrored_message(h)}"
                                  ) from None
            raise
        except SafetyStop as exc:
            # a lagging force reading makes the force servo overshoot (the arm holds already)
            text = str(exc)
            if (text.startswith("over-force") and "teach-in" not in text
                    and type(exc) is SafetyStop):
                lag = self.est.normal_lag()
                if lag.plain():
                    raise SafetyStop(f"{text.partition('. ')[0]}; most likely "
                                     f"{lagging_message(lag)}") from None
            raise
        try:
            batch = solve_capture(self.capture, self.est.e_R_s, self.est.r_es, self.pp.estimators,
                                  KinematicUncertainty(self.arm, self.rp.kinematic_accuracy),
                                  self.pp.object, self.pp.quality,
                                  faulty=self.observer.taxel_health.faulty())
        except EstimationError as exc:
            raise SafetyStop(str(exc)) from None
        result = self._result(batch)
        try:
            check_frame(self.capture.dataset([p.get("phase") for p in self.phases]), batch,
                        self.pp.quality)
        except RefusedFrame as exc:
            self.rec.event(self._t_last, "refused", str(exc))
            exc.result = result  # for benchmarks: what would have been written
            raise
        return result

    def _sequence(self) -> None:
        pp = self.pp
        self._set_mode(ControlMode.GRAVITY)
        self._run(TeachIn(pp.teach_in.timeout_s))
        self._set_mode(ControlMode.POSITION)
        if self._active:
            e = pp.explore
            self._run(Settle(pp.servo.f_des_n, e.settle_tolerance, e.settle_steady_s,
                             pp.servo.settle_s))
            ep1 = EP1(pp.ep1, self.sp, e.steer_angle_rad)
            self._run(ep1)
            ep3 = self._active_ep3()
            # the first slide on its own, across EP1's: two directions of slides show a
            # mirrored taxel map before any roll (the contact runs off the wrong way)
            first = self.planner.next_goal(0.0, self._planner_state(ep1.last_xy),
                                           across=ep1.last_xy - ep1.first_xy)
            if first is not None:
                self._goto(first)
            self._run(ep3)
        else:
            self._run(Hold(pp.servo.settle_s))
            self._run(EP1(pp.ep1, self.sp))
            self._goto(np.zeros(2))
            self._run(EP3(pp.ep3, pp.servo.f_des_n,
                          self._translation_known if self._explore else None))
        if self._explore and not self._translation_known():
            self._warn("EP3 ran all its cycles and the rolls still do not pin the translation "
                       f"to {self._targets[0] * 1000:.3f} mm"
                       f"{self._faulty_note()}; raise ep3.cycles_per_axis or ep3.amplitude_rad_s")
        self._run(self._ep2())
        if self._explore:
            self._rounds_while_the_rotation_is_short()
        else:
            self._rounds_until_the_rotation_settles()
        self._run(Retreat(speed_m_s=pp.explore.retreat_speed_m_s) if self._active else Retreat())
        self._set_mode(ControlMode.MONITOR)

    def _round(self, *primitives: Primitive) -> None:
        before = self.est.e_R_s.copy()
        for prim in primitives:
            self._run(prim)
        self.phases.append({"phase": "round",
                            "rotation_change_rad": rotation_angle(before, self.est.e_R_s)})

    def _rounds_until_the_rotation_settles(self) -> None:
        """The paper: goto, EP1 (its online angle with the new normal) and EP2 again, until the
        online rotation changes by less than ``estimators.settle_rad``."""
        pp = self.pp
        half = self.sp.size_m[0] / 2.0 - pp.ep1.border_m - pp.ep1.start_offset_m
        for _ in range(1, pp.estimators.max_rounds):
            self._goto(np.array([half, 0.0]))  # EP1 then slides the contact towards -x
            self._round(EP1(pp.ep1, self.sp), self._ep2())
            if self.phases[-1]["rotation_change_rad"] < pp.estimators.settle_rad:
                return
        if pp.estimators.max_rounds > 1:
            self._warn("the rotation estimate had not settled after "
                       f"{pp.estimators.max_rounds} rounds; the batch refinement decides")

    def _rounds_while_the_rotation_is_short(self) -> None:
        """EP2 again (the slides the rotation needs) only while the data do not pin it."""
        pp = self.pp
        for _ in range(1, pp.estimators.max_rounds):
            if self._rotation_known():
                return
            self._round(self._ep2())
        if not self._rotation_known():
            self._warn(f"after {pp.estimators.max_rounds} rounds the slides still do not pin the "
                       f"rotation to {np.degrees(self._targets[1]):.3f} deg"
                       f"{self._faulty_note()}; raise estimators.max_rounds")

    # ------------------------------------------------------------------ when to stop exploring

    @property
    def _explore(self) -> bool:
        return self.pp.explore.enabled

    @property
    def _active(self) -> bool:
        return self.pp.explore.enabled and self.pp.explore.active

    def _planner_state(self, xy: np.ndarray) -> PlannerState:
        """What the planner decides from: the measured joints, the flange pose, the online
        estimate, the contact now."""
        return PlannerState(self._state.q.copy(), self._g_T_e.copy(), self.est.e_R_s.copy(),
                            self.est.r_es.copy(), np.asarray(xy, float))

    def _active_ep3(self) -> ActiveEP3:
        """EP3 whose rolls and slides the planner chooses from the data (tactcal.run.exploration)."""
        pp = self.pp
        faulty = self.observer.taxel_health.faulty
        self.planner = ExplorationPlanner(
            self.rp, self.sp, pp, self.arm, self.est.information, self._targets,
            lambda: (self.capture.faulty_xy(found := faulty()), self.capture.faulty_radii(found)))

        def roll(t: float, xy: np.ndarray) -> tuple[np.ndarray, float, float] | None:
            r = self.planner.next_roll(t, self._planner_state(xy))
            return None if r is None else (r.axis, r.rate, r.period_s)

        def goal(t: float, xy: np.ndarray) -> np.ndarray | None:
            return self.planner.next_goal(t, self._planner_state(xy))

        return ActiveEP3(pp.ep3, pp.servo.f_des_n, pp.ep2.speed_m_s,
                         self.planner.roll_slide_speed, pp.ep2.reach_m, roll, goal,
                         lambda: all(self.planner.known()),
                         pp.ep3.cycles_per_axis * len(pp.ep3.axes))

    def _ep2(self) -> EP2:
        return EP2(self.pp.ep2, self.sp, self._rotation_known if self._explore else None,
                   self.pp.explore.ep2_min_goals, ramp_s=EP2_RAMP_S if self._active else 0.0)

    @property
    def _targets(self) -> tuple[float, float]:
        """(translation m, rotation rad): explore's targets, or the gate's where tighter."""
        e, q = self.pp.explore, self.pp.quality
        return (min(e.target_std_translation_m, q.max_std_translation_m),
                min(e.target_std_rotation_rad, q.max_std_rotation_rad))

    def _translation_known(self) -> bool:
        """The contacts so far (those the batch will use) pin the translation to the target."""
        std_t, _ = self.est.pinned(self.observer.taxel_health.faulty())
        return std_t <= self._targets[0]

    def _faulty_note(self) -> str:
        n = len(self.observer.taxel_health.faulty())
        return (f" (the contacts near {n} dead or hot taxel{'s' if n > 1 else ''} do not count)"
                if n else "")

    def _rotation_known(self) -> bool:
        _, std_r = self.est.pinned(self.observer.taxel_health.faulty())
        return std_r <= self._targets[1]

    # ------------------------------------------------------------------ the result

    def _result(self, batch: BatchResult) -> CalibrationResult:
        warnings = self.warnings + batch.warnings
        for w in batch.warnings:
            self.out.warn(w)
        frame = tool_frame(batch, self.est.e_R_s, self.est.r_es, self.rp.flange_link, warnings,
                           {"tactcal_version": __version__, "robot_profile": self.rp.name,
                            "sensor_profile": self.sp.name, "procedure_profile": self.pp.name,
                            "session_complete": True})  # run() got here: it ended normally
        return CalibrationResult(frame=frame, online_e_R_s=self.est.e_R_s.copy(),
                                 online_r_es=self.est.r_es.copy(), batch=batch, phases=self.phases,
                                 robot_time_s=self._moving_s, ticks=self.ticks, warnings=warnings,
                                 estimator=self.est, capture=self.capture)
