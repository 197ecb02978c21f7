"""Offline re-estimation: the estimators over a recorded session, without any hardware.

The recorded ticks (measured joints, the taxel frame each tick used) and the
recorded phase boundaries are fed to a :class:`Capture` and the online estimators in their
recorded order through the live loop's :class:`tactcal.perception.observation.Observer`,
exactly as the live run fed them, and the same batch solve takes the capture
(:func:`tactcal.estimators.solve.solve_capture`), so a simulated session with
the same procedure gives the identical frame, bit for bit. The same validity
gate as the live run's holds (:mod:`tactcal.result.gate`): a recording of a run
that did not end normally (a safe stop, Ctrl-C, a file cut short even when read
with ``--partial``) or of ``tactcal verify`` gives no frame. Procedure
overrides (``--set estimators.gamma_r=2``) change the estimators, not the
data: that is what makes the recording useful for tuning.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from tactcal import __version__
from tactcal.errors import RefusedFrame
from tactcal.estimators.capture import Capture
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.estimators.pipeline import CalibrationEstimator, EstimationError
from tactcal.estimators.solve import solve_capture
from tactcal.kinematics import ArmModel
from tactcal.perception.observation import Observer
from tactcal.profile import ProcedureProfile, RobotProfile, SensorProfile
from tactcal.recording import SessionEvent, open_session
from tactcal.result.gate import check_calibration_recording, check_frame, check_session, session_end
from tactcal.result.toolframe import ToolFrame, tool_frame

PROGRESS_TICKS = 500  # how often ``progress`` hears of the ticks done (2 s of a 4 ms run)


def reestimate(path: Path, rp: RobotProfile, sp: SensorProfile, pp: ProcedureProfile,
               allow_partial: bool = False, gate: bool = True,
               progress: Callable[[int, int], None] | None = None,
               ) -> tuple[ToolFrame, CalibrationEstimator, dict]:
    """The frame from a recording; ``gate=False`` (benchmarks) skips the validity gate.
    ``progress(ticks done, ticks recorded)`` is called as the ticks are fed."""
    session = open_session(path, allow_partial=allow_partial)
    meta = session.metadata or {}
    check_calibration_recording(meta, path)
    end = session_end(session.events(), session.t_start)
    if meta.get("robot", {}).get("name") not in (None, rp.name):
        from tactcal.errors import InputError

        raise InputError(f"{path}: recorded with robot profile '{meta['robot']['name']}', "
                         f"not '{rp.name}': pass --robot-profile {meta['robot']['name']}")
    arm = ArmModel(rp)
    capture = Capture(sp)
    est = CalibrationEstimator(sp, pp.estimators, pp.teach_in, pp.explore, capture=capture)
    observer = Observer(sp, est, capture)
    open_phase = False
    fault = ""  # why the recorded run stopped, if it did
    fed = 0
    try:
        for item in session.samples():
            if isinstance(item, SessionEvent):
                if item.kind == "phase_start":
                    observer.begin(item.text)
                    open_phase = True
                elif item.kind == "phase_end" and open_phase:
                    observer.end()
                    open_phase = False
                elif item.kind == "fault" and not fault:
                    fault = item.text
                continue
            host_time, q, frame = item
            fed += 1
            if progress is not None and fed % PROGRESS_TICKS == 0:
                progress(fed, session.n_ticks)
            # forward kinematics alone (no Jacobian): the same placements, bit for bit
            observer.observe(host_time, arm.fk(q), frame, observer.contact(frame), q)
        if open_phase:
            observer.end()  # a recording cut short: use what the last phase saw
        if gate:  # after the records decoded (a damaged file is an input error first)
            try:
                check_session(end)
            except RefusedFrame as exc:
                raise RefusedFrame(f"{path}: {exc}") from None
        batch = solve_capture(capture, est.e_R_s, est.r_es, pp.estimators,
                              KinematicUncertainty(arm, rp.kinematic_accuracy), pp.object,
                              pp.quality, faulty=observer.taxel_health.faulty())
    except EstimationError as exc:
        # a run that stopped early (in teach-in, say) recorded too little for an estimate: the
        # gate says why it stopped
        if gate:
            try:
                check_session(end)
            except RefusedFrame as refused:
                raise RefusedFrame(f"{path}: {refused}") from None
        from tactcal.errors import InputError

        stopped = f" (the recorded run stopped: {fault})" if fault else ""
        raise InputError(f"{path}: nothing to re-estimate: {exc}{stopped}") from None
    if gate:
        try:
            check_frame(capture.dataset(end.finished), batch, pp.quality)
        except RefusedFrame as exc:
            raise RefusedFrame(f"{path}: {exc}") from None
    frame = tool_frame(batch, est.e_R_s, est.r_es, rp.flange_link, list(batch.warnings),
                       {"tactcal_version": __version__, "replay": str(path),
                        "session_complete": end.normal, "recording_complete": session.complete,
                        "robot_profile": rp.name, "sensor_profile": sp.name,
                        "procedure_profile": pp.name})
    info = {"ticks": session.n_ticks, "complete": session.complete, "problem": session.problem,
            "truth": session.truth(), "batch": batch, "ended_normally": end.normal,
            "end_problem": end.problem, "capture": capture}
    return frame, est, info
