"""What a run hands to its recorder, once per tick and at every event.

The concrete recorder (MCAP, :mod:`tactcal.recording.writer`) writes off the control
tick; the calls here only enqueue. :class:`NullRecorder` is for tests and
benchmarks. Offline re-estimation rebuilds the exact tick sequence from
``tick`` records: each names the tactile frame that tick used. The states the
robot returned outside the tick (``open()``, ``set_mode()``) are events of kind
:data:`STATE_EVENT`, so a replay driver hands them back at the same place and a
replayed run sees what the live one saw, tick for tick.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from tactcal.devices import ControlMode, RobotState, TactileFrame

STATE_EVENT = "robot_state"  # text: "open" or the mode asked for; data: state_record(state)


def state_record(state: RobotState) -> dict:
    """A state as plain JSON data (floats round-trip exactly through JSON)."""
    return {"host_time": state.host_time, "robot_time": state.robot_time,
            "q": np.asarray(state.q, float).tolist(),
            "q_cmd": np.asarray(state.q_cmd, float).tolist(), "mode": state.mode.value,
            "link": float(state.link), "power_on": bool(state.power_on),
            "error": str(state.error)}


def state_from_record(d: dict) -> RobotState:
    """Inverse of :func:`state_record` (the driver's extra fields are not kept; a recording
    older than the link figure has FRI's quality 0..3 there)."""
    link = float(d["link"]) if "link" in d else min(1.0, int(d.get("quality", 3)) / 3)
    return RobotState(float(d["host_time"]), float(d["robot_time"]), np.asarray(d["q"], float),
                      np.asarray(d["q_cmd"], float), ControlMode(d["mode"]), link,
                      bool(d["power_on"]), str(d["error"]))

if TYPE_CHECKING:
    from tactcal.result.toolframe import ToolFrame


class Recorder(Protocol):
    path: str | None
    failure: str | None  # why the recording stopped during the run (a full disk), else None

    def metadata(self, meta: dict) -> None:
        """The run's metadata: profiles as loaded, version, CLI arguments, seed and noise."""
        ...

    def tick(self, state: RobotState, frame: TactileFrame | None, q_cmd: np.ndarray | None,
             phase: str) -> None:
        """One control tick: the measurement, the frame it used, the command sent."""
        ...

    def event(self, host_time: float, kind: str, text: str, data: dict | None = None) -> None:
        """phase_start, phase_end, warning, fault, result ..."""
        ...

    def truth(self, data: dict) -> None:
        """Simulation only: the hidden truth, in its own channel no estimator reads."""
        ...

    def tool_frame(self, frame: ToolFrame) -> None:
        """The tool frame: a calibration's, once, at the end of a run that produced one (a run
        that uses a frame, verify or track-edge, gives it to the recorder when it opens)."""
        ...

    def close(self) -> None:
        ...


class NullRecorder:
    """Records nothing (tests, benchmarks)."""

    path: str | None = None
    failure: str | None = None

    def metadata(self, meta: dict) -> None:
        pass

    def tick(self, state: RobotState, frame: TactileFrame | None, q_cmd: np.ndarray | None,
             phase: str) -> None:
        pass

    def event(self, host_time: float, kind: str, text: str, data: dict | None = None) -> None:
        pass

    def truth(self, data: dict) -> None:
        pass

    def tool_frame(self, frame: ToolFrame) -> None:
        pass

    def close(self) -> None:
        pass
