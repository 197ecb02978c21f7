"""The validity gate: a frame is written only when the data support it.

Live and in re-estimation (``calibrate --replay``, with or without
``--partial``) the same rules hold:

- the session ended normally: every primitive the procedure needs finished
  (teach-in, EP1, EP3, EP2) and so did the retreat, with no safe stop; a
  recording that ends earlier, or holds a fault, gives no frame;
- the batch fit did not find the tool moving in its grasp (or the data after
  the move pin the frame on their own, see :mod:`tactcal.estimators.consistency`);
- the frame's covariance meets the procedure profile's accuracy target
  (``quality.max_std_translation_m``, ``quality.max_std_rotation_rad``).

The gate takes the capture (:class:`~tactcal.estimators.dataset.ContactSamples`, which carries
the phases that ended) and the frame solved from it, as the batch solve takes the capture.
Otherwise :class:`RefusedFrame` (exit code 4) says what is missing and what to
do, and nothing is written.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from tactcal.errors import InputError, RefusedFrame
from tactcal.estimators.batch import BatchResult
from tactcal.estimators.dataset import ContactSamples
from tactcal.estimators.solve import frame_too_uncertain
from tactcal.profile import QualityParams

REQUIRED_PHASES = ("teach_in", "ep1", "ep3", "ep2")
END_PHASE = "retreat"
PHASE_LABELS = {"teach_in": "teach-in", "ep1": "EP1", "ep2": "EP2", "ep3": "EP3",
                "retreat": "the retreat", "settle": "the settle", "goto": "a move on the pad"}


@dataclass
class SessionEnd:
    """How a recorded session ended."""

    normal: bool
    problem: str | None = None  # why not, for the operator
    finished: list[str] = field(default_factory=list)  # phases that ended, in order


def _label(phase: str) -> str:
    return PHASE_LABELS.get(phase, phase)


def session_end(events: Iterable, t_start: float = 0.0) -> SessionEnd:
    """Judge a recording's events (``SessionEvent``: kind, text, host_time)."""
    finished: list[str] = []
    current = ""
    for e in events:
        if e.kind == "phase_start":
            current = e.text
        elif e.kind == "phase_end":
            finished.append(e.text)
            current = ""
        elif e.kind == "fault":
            where = f" during {_label(current)}" if current else ""
            return SessionEnd(False, f"the session ended in a safe stop at t = "
                                     f"{e.host_time - t_start:.1f} s{where} ({e.text})", finished)
    missing = [p for p in REQUIRED_PHASES if p not in finished]
    if END_PHASE not in finished:
        missing.append(END_PHASE)
    if missing:
        where = (f" during {_label(current)}" if current
                 else f" after {_label(finished[-1])}" if finished else "")
        return SessionEnd(False, f"the recording ends{where} before "
                                 f"{', '.join(_label(p) for p in missing)} finished", finished)
    return SessionEnd(True, None, finished)


def check_calibration_recording(metadata: dict, path: object) -> None:
    """``calibrate --replay`` re-estimates calibrations only (a verify session moved the arm
    along another frame's checks, not the calibration's primitives)."""
    command = metadata.get("command") if isinstance(metadata, dict) else None
    if isinstance(command, list) and len(command) > 1 and command[1] != "calibrate":
        raise InputError(f"--replay: {path} is a recording of `tactcal {command[1]}`, not of a "
                         "calibration: pass a recording made by `tactcal calibrate`")


def check_session(end: SessionEnd) -> None:
    """Refuse a frame from a session that did not end normally."""
    if not end.normal:
        raise RefusedFrame(f"{end.problem}: no frame from an unfinished calibration; "
                           "calibrate again")


def check_frame(capture: ContactSamples, batch: BatchResult, quality: QualityParams) -> None:
    """Refuse the frame ``batch`` solved from ``capture`` when the capture does not support
    it (see the module's rules)."""
    missing = [p for p in REQUIRED_PHASES if p not in set(capture.finished)]
    if missing:
        raise RefusedFrame(f"the run did not finish {', '.join(map(_label, missing))}: "
                           "calibrate again")
    if batch.refusal:
        raise RefusedFrame(batch.refusal)
    weak = frame_too_uncertain(batch.covariance, quality)
    if weak and batch.faulty_taxels:
        raise RefusedFrame(f"the frame is too uncertain: {weak}, because {batch.faulty_taxels}; "
                           "repair or replace the pad, or grip the tool so that the contact "
                           "stays clear of those taxels, and calibrate again")
    if weak:
        raise RefusedFrame(f"the frame is too uncertain: {weak}; calibrate again with the tool "
                           "gripped firmly and the object fixed (longer EP3 rolls and EP2 "
                           "slides pin it better), or relax the procedure profile's quality "
                           "targets if the application allows")
