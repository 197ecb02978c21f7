"""The shared control tick of every run on the arm (calibration, verification).

Each tick: read the robot (this blocks until its next cycle: the robot is the
clock), take the newest taxel frame, check everything that must stop the run,
hand the sample to the run's observer, ask the primitive for a servo goal,
answer with a bounded joint command, and hand the tick to the recorder.
Nothing in a tick waits on any other I/O.

Every fault (robot fault or mode change, stale frame, over-force, lost
contact, a primitive overrunning, Ctrl-C) ends in a safe stop: the arm is put
back to monitor mode holding its measured position, the fault is recorded,
and :class:`SafetyStop` says what happened and what to do.

A run subclasses :class:`TickLoop`, gives it the sink that observes the run
(through :class:`tactcal.perception.observation.Observer`, the same path offline
re-estimation takes) and fills in ``_tool`` (the tool frame the servo steers
with).
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from typing import Protocol

import numpy as np

from tactcal.devices import (
    ComparesForce,
    ControlMode,
    HasBaseline,
    PacedByRun,
    Robot,
    RobotState,
    TactileFrame,
    TactileSensor,
    WatchesStops,
)
from tactcal.errors import ContactLost, DeviceError, InputError, Interrupted, SafetyStop
from tactcal.kinematics import ArmModel
from tactcal.perception.observation import Observer, PhaseSink
from tactcal.perception.tactile import Contact, load_from_reading, polarity_problem
from tactcal.phases import Phase
from tactcal.profile import ProcedureProfile, RobotProfile, SensorProfile
from tactcal.recording import STATE_EVENT, NullRecorder, Recorder, state_record
from tactcal.run.primitives import GotoContact, Primitive, Tick
from tactcal.run.servo import TactileServo
from tactcal.run.stopsignals import deferred, poll, what_stopped
from tactcal.warmup import warm_up


class Reporter(Protocol):
    """Where a run tells the operator what it is doing (the CLI: Rich on stderr)."""

    def phase(self, name: str, text: str) -> None: ...

    def progress(self, fraction: float) -> None: ...

    def phase_done(self, name: str, summary: dict) -> None: ...

    def warn(self, text: str) -> None: ...


# a frame with this share of its taxels at this share of full scale is a glitch, not a contact
GLITCH_TAXEL_SHARE = 0.5
GLITCH_LOAD_SHARE = 0.9


class QuietReporter:
    def phase(self, name: str, text: str) -> None:
        pass

    def progress(self, fraction: float) -> None:
        pass

    def phase_done(self, name: str, summary: dict) -> None:
        pass

    def warn(self, text: str) -> None:
        pass


class TickLoop:
    """Devices, servo, safety checks and the primitive loop; the run supplies the hooks."""

    PHASE_TEXT: dict[Phase, str] = {}
    # faults of the run's own kind that end in a safe stop like a device fault
    FAULTS: tuple[type[Exception], ...] = (DeviceError,)

    def __init__(self, robot: Robot, sensor: TactileSensor, robot_profile: RobotProfile,
                 sensor_profile: SensorProfile, procedure: ProcedureProfile, sink: PhaseSink,
                 recorder: Recorder | None = None, reporter: Reporter | None = None,
                 arm: ArmModel | None = None, capture: PhaseSink | None = None) -> None:
        self.robot = robot
        self._compares_force = isinstance(robot, ComparesForce)
        self.sensor = sensor
        self.rp = robot_profile
        self.sp = sensor_profile
        self.pp = procedure
        self.arm = arm or ArmModel(robot_profile)
        # compiled kernels now, not in the first cycle that needs them; a robot that waits
        # for the run lets the online estimators' be compiled meanwhile (tactcal.warmup)
        warm_up(later=isinstance(robot, PacedByRun) and bool(robot.paced_by_run))
        self.observer = Observer(sensor_profile, sink, capture)
        self.servo = TactileServo(self.arm, robot_profile, procedure.servo,
                                  sensor_profile.compliance_m_per_n)
        self.rec = recorder or NullRecorder()
        self.out = reporter or QuietReporter()
        self.phases: list[dict] = []
        self.warnings: list[str] = []
        self._phase: Phase | None = None  # the primitive running (None: before the first)
        self.ticks = 0
        self._t_last = 0.0
        self._moving_s = 0.0
        self._mode = ControlMode.MONITOR
        self._last_contact_t = 0.0
        self._state: RobotState | None = None
        self._g_T_e = np.eye(4)
        self._rec_failed = False

    # ------------------------------------------------------------------ hooks

    def _tool(self) -> tuple[np.ndarray, np.ndarray]:
        """(e_R_s, r_es) the servo steers with."""
        raise NotImplementedError

    def _summary(self, prim: Primitive, observed: dict) -> dict:
        """A primitive ended: its summary from what the sink observed (and the primitive)."""
        return observed

    # ------------------------------------------------------------------ the run

    def _open(self) -> None:
        """Open both devices; refuse to start on a loaded pad (the baseline would be wrong)."""
        # collect before the robot's link is up: a full collection can stall for 100 ms
        gc.collect()
        gc.freeze()  # and no collector pauses over the set-up's objects inside the ticks
        try:
            self.sensor.open()
            self._check_baseline()
            state = self.robot.open()
            if isinstance(self.robot, WatchesStops):
                self.robot.watch_stops(self._stop_cycle)
            self._record_state("open", state)
            self._state = state
            self._t_last = state.host_time
            first = self.sensor.latest()
            if self.observer.contact(first).found:
                raise SafetyStop("the pad reports a contact before the start: lift the tool off "
                                 "the tip (at least 2 cm) and start again, so the baseline is "
                                 "unloaded")
        except BaseException:
            gc.unfreeze()  # _execute will not run to do it
            raise

    def _check_baseline(self) -> None:
        """A pad pressed while its baseline was taken would hide that contact for the whole run."""
        if not isinstance(self.sensor, HasBaseline) or self.sensor.baseline is None:
            return
        wrong = polarity_problem(self.sensor.baseline, self.sp)
        if wrong is not None:  # every taxel 'loaded': the profile reads the module upside down
            raise InputError(wrong)
        load = load_from_reading(self.sensor.baseline, self.sp)
        peak = float(np.max(load))
        if peak > self.sp.max_baseline:
            raise SafetyStop(f"the pad was loaded while its unloaded baseline was recorded (a taxel "
                             f"read {peak:.0f} from its unloaded end of the scale, limit "
                             f"{self.sp.max_baseline:.0f}): lift the tool off the tip (at least "
                             "2 cm) and start again")

    def _execute(self, sequence: Callable[[], None]) -> None:
        """Run ``sequence`` after :meth:`_open`; any fault, Ctrl-C, SIGTERM or SIGHUP ends in a
        safe stop and a :class:`SafetyStop` (:class:`Interrupted` for the signals)."""
        try:
            with deferred():  # a stop signal is raised by the next tick's poll(), not anywhere
                sequence()
        except KeyboardInterrupt as exc:  # a StopRequest too (tactcal.run.stopsignals)
            what, code = what_stopped(exc)
            self._safe_stop(what)
            raise Interrupted(f"{what}: the arm holds its position in monitor mode; the "
                              "recording is kept; run the command again to finish", code) from None
        except SafetyStop as exc:
            self._safe_stop(str(exc))
            raise
        except self.FAULTS as exc:
            self._safe_stop(str(exc))
            raise SafetyStop(f"{exc}. The arm holds its position in monitor mode.") from None
        finally:
            gc.unfreeze()

    def _goto(self, goal: np.ndarray) -> None:
        p = self.pp.ep2
        self._run(GotoContact(goal, p.speed_m_s, p.reach_m, p.k_contact))

    def _set_mode(self, mode: ControlMode) -> None:
        state = self.robot.set_mode(mode)
        self._record_state(mode.value, state)
        self._mode = mode
        self._state = state
        # a switch takes time (about 0.5 s over FRI): the next phase's clock, and its grace for
        # a contact not yet found, start when it is done, not at the last tick before it
        self._t_last = state.host_time
        # from what the robot holds, not where it is: under load a joint-impedance arm sits
        # off its set-point (and encoders are noisy), so the measured joints as the first
        # command would be a step, which the acceleration bounds turn into ringing
        q0 = state.q_cmd if np.all(np.isfinite(state.q_cmd)) else state.q
        self.servo.reset(q0)

    def _over_force_cause(self) -> str:
        """What an over-force most likely was, and what to do: the settle right after
        teach-in is where the arm takes over from the hand, so a press then is the person's."""
        if self._phase is Phase.SETTLE and self.phases and self.phases[-1].get("phase") == Phase.TEACH_IN:
            return (" on the arm's first ticks after teach-in: the tool was still pressed on by "
                    "hand. Let go of the arm as soon as the pad touches the tip")
        if self._phase is Phase.TEACH_IN:  # the arm follows the hand: the servo has no part
            return (" in teach-in: the hand pressed the tool on the tip. Guide it until the pad "
                    "just touches the tip, then let go")
        return ". Check the tip and the procedure's servo gains"

    def _record_state(self, what: str, state: RobotState) -> None:
        """A state the robot gave outside a tick: replay hands it back at this place."""
        self.rec.event(state.host_time, STATE_EVENT, what, state_record(state))

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        self.out.warn(text)
        self.rec.event(self._t_last, "warning", text)

    def _safe_stop(self, reason: str) -> None:
        self.rec.event(self._t_last, "fault", reason)
        try:
            state = self.robot.set_mode(ControlMode.MONITOR)
            self._record_state(ControlMode.MONITOR.value, state)
            # the evidence of the stop in the recording: the mode the robot reports after it
            self.rec.event(self._t_last, "safe_stop", f"the arm holds in {state.mode.value} mode",
                           {"mode": state.mode.value})
        except (Exception, KeyboardInterrupt) as exc:  # a 2nd Ctrl-C must not
            # cut the stop short; the driver holds the arm either way
            self.rec.event(self._t_last, "fault", f"while stopping: {exc}")
        self._mode = ControlMode.MONITOR

    def _stop_cycle(self, state: RobotState, q_sent: np.ndarray, what: str) -> str:
        """A cycle the driver answers on its own in a safe stop: recorded (the measurement
        that caused the stop, then every command of the hold), and the force still checked:
        an over-force ends the hold at once."""
        frame = self.sensor.latest()
        contact = self.observer.contact(frame, health=False)
        force = float(contact.force_n) if contact.found else 0.0
        self.rec.event(state.host_time, "stop_cycle", what,
                       {**state_record(state), "q_sent": np.asarray(q_sent, float).tolist(),
                        "force_n": force})
        if force > self.pp.servo.max_force_n:
            return (f"over-force: {force:.2f} N on the pad (limit {self.pp.servo.max_force_n:.2f} "
                    "N); the hold ended at once, the controller holds the arm; lift the tool off "
                    "the tip before you start again")
        return ""

    # ------------------------------------------------------------------ one primitive

    def _run(self, prim: Primitive) -> dict:
        name = prim.name
        self.out.phase(name, self.PHASE_TEXT.get(name, name))
        self.rec.event(self._t_last, "phase_start", name)
        self.observer.begin(name)
        self._phase = name
        t_start = self._t_last
        self._last_contact_t = t_start
        while True:
            poll()  # Ctrl-C, SIGTERM, SIGHUP: here, between two ticks
            state, frame, contact, J = self._sense()
            k = Tick(state.host_time - t_start, self.robot.cycle_s, contact, self._g_T_e)
            if contact.found:
                self._last_contact_t = state.host_time
            elif prim.needs_contact and state.host_time - self._last_contact_t > self.pp.servo.lost_contact_s:
                raise ContactLost(f"contact lost during {name} for more than "
                                 f"{self.pp.servo.lost_contact_s:.2f} s: the tip left the pad or the "
                                 "object moved. Check the object is fixed and run again")
            if k.t > prim.max_s:
                raise SafetyStop(f"{name} did not finish within {prim.max_s:.3g} s: check the "
                                 "setup (object fixed, tool rigid in the gripper) and run again")
            if self._moving_s > self.pp.max_robot_time_s:
                raise SafetyStop(f"the run reached its robot-time limit of "
                                 f"{self.pp.max_robot_time_s:g} s (max_robot_time_s of procedure "
                                 f"profile '{self.pp.name}') during {name}; shorten the "
                                 "procedure's lists and cycles, or raise the limit, then run again")
            goal = prim.step(k)
            if goal is None:
                self._answer(state, frame, None, name)
                break
            q = None
            if self._mode is ControlMode.POSITION:
                e_R_s, r_es = self._tool()
                tw = self.servo.twist(self._g_T_e, e_R_s, r_es, contact, goal)
                if not np.all(np.isfinite(tw)):  # before the servo keeps it as its command
                    raise SafetyStop(self._not_finite(e_R_s, r_es))
                q = self.servo.step(J, tw, self.robot.cycle_s)
                if not np.all(np.isfinite(q)):
                    raise SafetyStop(self._not_finite(e_R_s, r_es))
                self._moving_s += self.robot.cycle_s
            elif prim.gravity:
                self._moving_s += self.robot.cycle_s
            self._answer(state, frame, q, name)
            if self.ticks % 25 == 0:
                self.out.progress(prim.progress(k))
        summary = {**self._summary(prim, self.observer.end()), **prim.report()}
        summary["duration_s"] = self._t_last - t_start
        self.phases.append(summary)
        self.out.phase_done(name, summary)
        self.rec.event(self._t_last, "phase_end", name, summary)
        return summary

    def _impossible_frame(self, frame: TactileFrame) -> str:
        """Why a frame that reads an over-force is no force at all, if it is not: most of the
        pad at the pressed end of its scale at once, which a tip's contact cannot do (one
        glitched frame read 'over-force: 509.86 N'). Still a stop, with its own cause."""
        load = load_from_reading(frame.raw, self.sp)
        full = int(np.count_nonzero(load >= GLITCH_LOAD_SHARE * self.sp.full_scale))
        n = self.sp.rows * self.sp.cols
        if full < GLITCH_TAXEL_SHARE * n:
            return ""
        return (f"the tactile frame reads {full} of the {n} taxels fully pressed at once, which "
                "no contact of a tip can do: a glitch of the sensor or its link, not a force; "
                "the arm was held; check the sensor's cable and run `tactcal doctor --sensor "
                "URL`, then start again")

    def _not_finite(self, e_R_s: np.ndarray, r_es: np.ndarray) -> str:
        """Why the servo computed a joint command that is no number, and what to do."""
        if not (np.all(np.isfinite(e_R_s)) and np.all(np.isfinite(r_es))):
            return ("the online estimate of the tool diverged (not finite), so no joint command "
                    f"could be computed; lower the gains under estimators: in procedure profile "
                    f"'{self.pp.name}', then run again")
        return ("the servo computed a joint command that is not finite (the arm was not moved "
                "by it); record the run with --record and report it")

    def _sense(self) -> tuple[RobotState, TactileFrame | None, Contact, np.ndarray]:
        state = self.robot.read()
        self._state = state
        self._t_last = state.host_time
        self._check_robot(state)
        frame = self.sensor.latest()
        if frame is not None:
            age = state.host_time - frame.host_time
            if age > self.sp.max_frame_age_s:
                raise SafetyStop(f"tactile data is stale ({age * 1000:.0f} ms old, limit "
                                 f"{self.sp.max_frame_age_s * 1000:.0f} ms): check the sensor's "
                                 "cable and run `tactcal doctor --sensor URL`")
        contact = self.observer.contact(frame)
        if self._compares_force:  # a second, independent force reading (the FR3's)
            note = self.robot.compare_force(state, contact.force_n if contact.found else 0.0)
            if note:
                self._warn(note)
        if contact.found and contact.force_n > self.pp.servo.max_force_n:
            glitch = self._impossible_frame(frame)
            if glitch:
                raise SafetyStop(glitch)
            raise SafetyStop(f"over-force: {contact.force_n:.2f} N on the pad (limit "
                             f"{self.pp.servo.max_force_n:.2f} N){self._over_force_cause()}")
        self._g_T_e, J = self.arm.fk_jacobian(state.q)
        self._g_T_e = self._g_T_e.copy()
        # the sink sees the contact with the flange pose of the instant the frame was sampled,
        # not of this tick (a frame is a few ms older on hardware); the servo steers with this
        # tick's pose
        self.observer.observe(state.host_time, self._g_T_e, frame, contact, state.q)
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
                phase: Phase) -> None:
        if q is None:  # hold: our last command in position mode, else mirror the robot
            q_out = self.servo.q_cmd if self._mode is ControlMode.POSITION else state.q_cmd
        else:
            q_out = q
        self.robot.command(q_out)
        self.rec.tick(state, frame, q, phase)
        self.ticks += 1
        if not self._rec_failed and self.rec.failure:
            self._rec_failed = True  # a full disk costs the recording, not the run
            self._warn(f"the recording stopped ({self.rec.failure}); the run goes on without it")
