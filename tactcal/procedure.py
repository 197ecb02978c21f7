"""The calibration as an explicit sequence of phases, one tick per robot cycle.

    teach-in (gravity compensation, a person guides the tool to the tip)
    -> settle -> EP1 (+EST1) -> goto centre -> EP3 (+EST3) -> EP2 (+EST2)
    -> rounds of [goto start -> EP1 -> EP2] until the rotation settles
    -> retreat -> batch refinement -> ToolFrame

Each tick: read the robot (this blocks until its next cycle: the robot is the
clock), take the newest taxel frame, check everything that must stop the run,
update the estimators, ask the primitive for a servo goal, answer with a
bounded joint command, and hand the tick to the recorder. Nothing in a tick
waits on any other I/O.

Every fault (robot fault or mode change, stale frame, over-force, lost
contact, a primitive overrunning, Ctrl-C) ends in a safe stop: the arm is put
back to monitor mode holding its measured position, the fault is recorded,
and :class:`SafetyStop` says what happened and what to do.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from tactcal import __version__
from tactcal.devices import ControlMode, Robot, RobotState, TactileFrame, TactileSensor
from tactcal.errors import DeviceError, SafetyStop
from tactcal.estimators.batch import BatchResult
from tactcal.estimators.pipeline import CalibrationEstimator, EstimationError
from tactcal.frames import make_T, rotation_angle
from tactcal.kinematics import ArmModel
from tactcal.primitives import EP1, EP2, EP3, GotoContact, Hold, Primitive, Retreat, TeachIn, Tick
from tactcal.profile import ProcedureProfile, RobotProfile, SensorProfile
from tactcal.recording import NullRecorder, Recorder
from tactcal.servo import TactileServo
from tactcal.tactile import NO_CONTACT, Contact, FeatureExtractor
from tactcal.toolframe import ToolFrame


class Reporter(Protocol):
    """Where the procedure tells the operator what it is doing (the CLI: Rich on stderr)."""

    def phase(self, name: str, text: str) -> None: ...

    def progress(self, fraction: float) -> None: ...

    def phase_done(self, name: str, summary: dict) -> None: ...

    def warn(self, text: str) -> None: ...


class QuietReporter:
    def phase(self, name: str, text: str) -> None:
        pass

    def progress(self, fraction: float) -> None:
        pass

    def phase_done(self, name: str, summary: dict) -> None:
        pass

    def warn(self, text: str) -> None:
        pass


PHASE_TEXT = {
    "teach_in": "Teach-in: guide the tool by hand straight towards the tip until it touches",
    "settle": "Settle: holding the contact force",
    "ep1": "EP1: straight slide (rotation about the normal)",
    "goto": "Moving the contact on the pad",
    "ep3": "EP3: rolling the flange about x, y, z (translation)",
    "ep2": "EP2: square slide (normal)",
    "retreat": "Retreat: backing off the tip",
}


@dataclass
class CalibrationResult:
    frame: ToolFrame
    online_R_es: np.ndarray
    online_r_es: np.ndarray
    batch: BatchResult
    phases: list[dict]
    robot_time_s: float
    ticks: int
    warnings: list[str] = field(default_factory=list)
    estimator: CalibrationEstimator | None = None


class Calibration:
    """One calibration run over a robot and a sensor."""

    def __init__(self, robot: Robot, sensor: TactileSensor, robot_profile: RobotProfile,
                 sensor_profile: SensorProfile, procedure: ProcedureProfile,
                 recorder: Recorder | None = None, reporter: Reporter | None = None,
                 velocity_noise_m_s: float = 0.0, noise_seed: int = 0,
                 arm: ArmModel | None = None) -> None:
        self.robot = robot
        self.sensor = sensor
        self.rp = robot_profile
        self.sp = sensor_profile
        self.pp = procedure
        self.arm = arm or ArmModel(robot_profile)
        self.features = FeatureExtractor(sensor_profile)
        self.servo = TactileServo(self.arm, robot_profile, procedure.servo)
        self.est = CalibrationEstimator(sensor_profile, procedure.estimators, procedure.teach_in,
                                        velocity_noise_m_s, noise_seed)
        self.rec = recorder or NullRecorder()
        self.out = reporter or QuietReporter()
        self.phases: list[dict] = []
        self.warnings: list[str] = []
        self.ticks = 0
        self._t0: float | None = None
        self._t_last = 0.0
        self._moving_s = 0.0
        self._mode = ControlMode.MONITOR
        self._last_contact_t = 0.0
        self._state: RobotState | None = None

    # ------------------------------------------------------------------ the run

    def run(self) -> CalibrationResult:
        # collect before the robot's link is up: a full collection can stall for 100 ms
        gc.collect()
        gc.freeze()  # and no collector pauses over the set-up's objects inside the ticks
        self.sensor.open()
        self._check_baseline()
        state = self.robot.open()
        self._state = state
        self._t_last = state.host_time
        first = self.sensor.latest()
        if first is not None and self.features(first.pressure).found:
            raise SafetyStop("the pad reports a contact before the start: lift the tool off the "
                             "tip (at least 2 cm) and start again, so the baseline is unloaded")
        try:
            self._sequence()
        except KeyboardInterrupt:
            self._safe_stop("interrupted (Ctrl-C)")
            raise SafetyStop("interrupted by Ctrl-C: the arm holds its position in monitor mode; "
                             "the recording is kept") from None
        except SafetyStop as exc:
            self._safe_stop(str(exc))
            raise
        except (DeviceError, EstimationError) as exc:
            self._safe_stop(str(exc))
            raise SafetyStop(f"{exc}. The arm holds its position in monitor mode.") from None
        finally:
            gc.unfreeze()
        try:
            batch = self.est.refine()
        except EstimationError as exc:
            raise SafetyStop(str(exc)) from None
        return self._result(batch)

    def _check_baseline(self) -> None:
        """A pad pressed while its baseline was taken would hide that contact for the whole run."""
        baseline = getattr(self.sensor, "baseline", None)
        if baseline is None:
            return
        peak = float(np.max(baseline))
        if peak > self.sp.max_baseline:
            raise SafetyStop(f"the pad was loaded while its unloaded baseline was recorded (a taxel "
                             f"read {peak:.0f}, limit {self.sp.max_baseline:.0f}): lift the tool off "
                             "the tip (at least 2 cm) and start again")

    def _sequence(self) -> None:
        pp = self.pp
        self._set_mode(ControlMode.GRAVITY)
        self._run(TeachIn(pp.teach_in.timeout_s))
        self._set_mode(ControlMode.POSITION)
        self._run(Hold(pp.servo.settle_s))
        self._run(EP1(pp.ep1, self.sp))
        self._goto(np.zeros(2))
        self._run(EP3(pp.ep3, pp.servo.f_des_n))
        self._run(EP2(pp.ep2, self.sp))
        half = self.sp.size_m[0] / 2.0 - pp.ep1.border_m - 0.004
        for _ in range(1, pp.estimators.max_rounds):
            before = self.est.R_es.copy()
            self._goto(np.array([half, 0.0]))  # EP1 then slides the contact towards -x
            self._run(EP1(pp.ep1, self.sp))
            self._run(EP2(pp.ep2, self.sp))
            change = rotation_angle(before, self.est.R_es)
            self.phases.append({"phase": "round", "rotation_change_rad": change})
            if change < pp.estimators.settle_rad:
                break
        else:
            if pp.estimators.max_rounds > 1:
                self._warn("the rotation estimate had not settled after "
                           f"{pp.estimators.max_rounds} rounds; the batch refinement decides")
        self._run(Retreat())
        self._set_mode(ControlMode.MONITOR)

    def _goto(self, goal: np.ndarray) -> None:
        p = self.pp.ep2
        self._run(GotoContact(goal, p.speed_m_s, p.reach_m, p.k_contact))

    def _set_mode(self, mode: ControlMode) -> None:
        state = self.robot.set_mode(mode)
        self._mode = mode
        self._state = state
        self.servo.reset(state.q)

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        self.out.warn(text)
        self.rec.event(self._t_last, "warning", text)

    def _safe_stop(self, reason: str) -> None:
        self.rec.event(self._t_last, "fault", reason)
        try:
            self.robot.set_mode(ControlMode.MONITOR)
        except (Exception, KeyboardInterrupt) as exc:  # noqa: BLE001 - a 2nd Ctrl-C must not
            # cut the stop short; the driver holds the arm either way
            self.rec.event(self._t_last, "fault", f"while stopping: {exc}")
        self._mode = ControlMode.MONITOR

    # ------------------------------------------------------------------ one primitive

    def _run(self, prim: Primitive) -> None:
        name = prim.name
        self.out.phase(name, PHASE_TEXT.get(name, name))
        self.rec.event(self._t_last, "phase_start", name)
        self.est.begin(name)
        t_start = self._t_last
        self._last_contact_t = t_start
        while True:
            state, frame, contact, J = self._sense()
            k = Tick(state.host_time - t_start, self.robot.cycle_s, contact)
            if contact.found:
                self._last_contact_t = state.host_time
            elif prim.needs_contact and state.host_time - self._last_contact_t > self.pp.servo.lost_contact_s:
                raise SafetyStop(f"contact lost during {name} for more than "
                                 f"{self.pp.servo.lost_contact_s:.2f} s: the tip left the pad or the "
                                 "object moved. Check the object is fixed and run again")
            if k.t > prim.max_s:
                raise SafetyStop(f"{name} did not finish within {prim.max_s:.0f} s: check the "
                                 "setup (object fixed, tool rigid in the gripper) and run again")
            goal = prim.step(k)
            if goal is None:
                self._answer(state, frame, None, name)
                break
            q = None
            if self._mode is ControlMode.POSITION:
                tw = self.servo.twist(self._g_T_e, self.est.R_es, self.est.r_es, contact, goal)
                q = self.servo.step(J, tw, self.robot.cycle_s)
                self._moving_s += self.robot.cycle_s
            elif prim.gravity:
                self._moving_s += self.robot.cycle_s
            self._answer(state, frame, q, name)
            if self.ticks % 25 == 0:
                self.out.progress(prim.progress(k))
        summary = self.est.end()
        summary["duration_s"] = self._t_last - t_start
        self.phases.append(summary)
        self.out.phase_done(name, summary)
        self.rec.event(self._t_last, "phase_end", name, summary)

    def _sense(self) -> tuple[RobotState, TactileFrame | None, Contact, np.ndarray]:
        state = self.robot.read()
        self._state = state
        self._t_last = state.host_time
        self._check_robot(state)
        frame = self.sensor.latest()
        if frame is None:
            contact = NO_CONTACT
        else:
            age = state.host_time - frame.host_time
            if age > self.sp.max_frame_age_s:
                raise SafetyStop(f"tactile data is stale ({age * 1000:.0f} ms old, limit "
                                 f"{self.sp.max_frame_age_s * 1000:.0f} ms): check the sensor's "
                                 "cable and run `tactcal doctor --sensor URL`")
            contact = self.features(frame.pressure)
        if contact.found and contact.force_n > self.pp.servo.max_force_n:
            raise SafetyStop(f"over-force: {contact.force_n:.2f} N on the pad (limit "
                             f"{self.pp.servo.max_force_n:.2f} N). Check the tip and the "
                             "procedure's servo gains")
        self._g_T_e, J = self.arm.fk_jacobian(state.q)
        self._g_T_e = self._g_T_e.copy()
        self.est.observe(state.host_time, self._g_T_e, contact)
        return state, frame, contact, J

    def _check_robot(self, state: RobotState) -> None:
        if state.error:
            raise SafetyStop(f"the robot reports a fault: {state.error}. Clear it on the "
                             "controller and run again")
        if not state.power_on and self._mode is not ControlMode.MONITOR:
            raise SafetyStop("the robot's drives are off: switch them on and run again")
        if self._mode is ControlMode.POSITION:
            if state.mode is not ControlMode.POSITION:
                raise SafetyStop("the robot left command mode: check the controller's messages "
                                 "(and `tactcal doctor --robot URL`)")
            if self.servo.q_cmd is not None:
                err = float(np.max(np.abs(self.servo.q_cmd - state.q)))
                if err > self.rp.max_tracking_error_rad:
                    raise SafetyStop(f"the arm lags its command by {err:.3f} rad: something "
                                     "blocks it; check the cell")

    def _answer(self, state: RobotState, frame: TactileFrame | None, q: np.ndarray | None,
                phase: str) -> None:
        if q is None:  # hold: our last command in position mode, else mirror the robot
            q_out = self.servo.q_cmd if self._mode is ControlMode.POSITION else state.q_cmd
        else:
            q_out = q
        self.robot.command(q_out)
        self.rec.tick(state, frame, q, phase)
        self.ticks += 1

    # ------------------------------------------------------------------ the result

    def _result(self, batch: BatchResult) -> CalibrationResult:
        T = make_T(batch.R_es, batch.r_es)
        warnings = self.warnings + batch.warnings
        for w in batch.warnings:
            self.out.warn(w)
        online_T = make_T(self.est.R_es, self.est.r_es)
        quality = {
            "batch_rms_residual_m": batch.rms_m,
            "batch_samples": batch.n_samples,
            "excitation": batch.excitation,
            "online_estimate": {"matrix": online_T.tolist()},
            "online_vs_refined": {
                "translation_m": float(np.linalg.norm(online_T[:3, 3] - T[:3, 3])),
                "rotation_rad": rotation_angle(online_T[:3, :3], T[:3, :3]),
            },
            "std_translation_m": np.sqrt(np.diag(batch.covariance)[:3]).tolist(),
            "std_rotation_rad": np.sqrt(np.diag(batch.covariance)[3:]).tolist(),
            "warnings": warnings,
        }
        frame = ToolFrame(T=T, parent_frame=self.rp.flange_link, covariance=batch.covariance,
                          quality=quality,
                          provenance={"tactcal_version": __version__, "robot_profile": self.rp.name,
                                      "sensor_profile": self.sp.name,
                                      "procedure_profile": self.pp.name})
        return CalibrationResult(frame=frame, online_R_es=self.est.R_es.copy(),
                                 online_r_es=self.est.r_es.copy(), batch=batch, phases=self.phases,
                                 robot_time_s=self._moving_s, ticks=self.ticks, warnings=warnings,
                                 estimator=self.est)
