"""Offline re-estimation: the estimators over a recorded session, without any hardware.

The recorded ticks (measured joints, the taxel frame each tick used) and the
recorded phase boundaries are fed to :class:`CalibrationEstimator` in their
recorded order, exactly as the live run fed them, so a simulated session with
the same procedure gives the identical frame, bit for bit. Procedure
overrides (``--set estimators.gamma_r=2``) change the estimators, not the
data: that is what makes the recording useful for tuning.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tactcal.estimators.pipeline import CalibrationEstimator, EstimationError
from tactcal.frames import make_T, rotation_angle
from tactcal.kinematics import ArmModel
from tactcal.profile import ProcedureProfile, RobotProfile, SensorProfile
from tactcal.session import SessionEvent, open_session
from tactcal.tactile import NO_CONTACT, FeatureExtractor
from tactcal.toolframe import ToolFrame


def reestimate(path: Path, rp: RobotProfile, sp: SensorProfile, pp: ProcedureProfile,
               allow_partial: bool = False) -> tuple[ToolFrame, CalibrationEstimator, dict]:
    session = open_session(path, allow_partial=allow_partial)
    meta = session.metadata or {}
    if meta.get("robot", {}).get("name") not in (None, rp.name):
        from tactcal.errors import InputError

        raise InputError(f"{path}: recorded with robot profile '{meta['robot']['name']}', "
                         f"not '{rp.name}': pass --profile {meta['robot']['name']}")
    arm, fx = ArmModel(rp), FeatureExtractor(sp)
    est = CalibrationEstimator(sp, pp.estimators, pp.teach_in,
                               float(meta.get("velocity_noise_m_s", 0.0)),
                               int(meta.get("noise_seed", 0)))
    open_phase = False
    for item in session.stream():
        if isinstance(item, SessionEvent):
            if item.kind == "phase_start":
                est.begin(item.text)
                open_phase = True
            elif item.kind == "phase_end" and open_phase:
                est.end()
                open_phase = False
            continue
        state, frame, _, _ = item
        contact = NO_CONTACT if frame is None else fx(frame.pressure)
        g_T_e, _ = arm.fk_jacobian(state.q)
        est.observe(state.host_time, g_T_e.copy(), contact)
    if open_phase:
        est.end()  # a recording cut short: use what the last phase saw
    try:
        batch = est.refine()
    except EstimationError as exc:
        from tactcal.errors import InputError

        raise InputError(f"{path}: {exc}") from None
    T = make_T(batch.R_es, batch.r_es)
    online = make_T(est.R_es, est.r_es)
    quality = {
        "batch_rms_residual_m": batch.rms_m, "batch_samples": batch.n_samples,
        "excitation": batch.excitation, "online_estimate": {"matrix": online.tolist()},
        "online_vs_refined": {"translation_m": float(np.linalg.norm(online[:3, 3] - T[:3, 3])),
                              "rotation_rad": rotation_angle(online[:3, :3], T[:3, :3])},
        "std_translation_m": np.sqrt(np.diag(batch.covariance)[:3]).tolist(),
        "std_rotation_rad": np.sqrt(np.diag(batch.covariance)[3:]).tolist(),
        "warnings": batch.warnings,
    }
    frame = ToolFrame(T=T, parent_frame=rp.flange_link, covariance=batch.covariance,
                      quality=quality, provenance={"replay": str(path),
                                                   "session_complete": session.complete})
    info = {"ticks": session.n_ticks, "complete": session.complete, "problem": session.problem,
            "truth": session.truth(), "batch": batch}
    return frame, est, info
