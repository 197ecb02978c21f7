"""What the commands share: profiles and devices from options, the Rich reporter, JSON output."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.text import Text

from tactcal import completion, console
from tactcal.atomic import output_file
from tactcal.errors import InputError
from tactcal.frames import quat_xyzw, rotation_angle
from tactcal.run.api import Setup, check_noise, check_seed, load_setup, open_devices, simulate
from tactcal.sim.world import SimWorld

__all__ = ["Setup", "check_noise", "check_seed", "open_devices"]  # the run API's, for commands

# Options calibrate and verify share (one declaration, one help text)
OPT_SIM = typer.Option(False, "--sim", help="Use the built-in simulated robot and sensor.")
OPT_ROBOT = typer.Option(None, "--robot", help="Robot URL, SCHEME://... (its device family's "
                         "docs; TAB completes the schemes).",
                         autocompletion=completion.robot_urls)
OPT_SENSOR = typer.Option(None, "--sensor", help="Sensor URL, SCHEME://... (its device "
                          "family's docs; TAB completes the schemes).",
                          autocompletion=completion.sensor_urls)
OPT_JSON_OUT = typer.Option(False, "--json", help="Print one JSON object on stdout.")
OPT_SIM_NOISE = typer.Option("realistic", "--sim-noise",
                             help="none, paper, realistic or harsh (realistic, and an arm off "
                             "its URDF, a rounded tip, a grasp that may slip, non-linear foam, "
                             "dead/hot taxels, latency jitter, a sensor delay of 0-25 ms, a "
                             "taxel pitch up to 3 % off, a mirrored taxel map on some seeds); "
                             "harsh:slip,tip,... keeps only those of kinematics, tip, slip, "
                             "foam, taxels, latency, delay, pitch, mirror.",
                             autocompletion=completion.noise_models)
OPT_SIM_TOOL = typer.Option(None, "--sim-tool", help="Simulation: true tool from a YAML.")
OPT_PROFILE = typer.Option("lwr4plus", "--robot-profile", "--profile",
                           help="Robot profile (name or file).", autocompletion=completion.robot_profiles)
OPT_SENSOR_PROFILE = typer.Option("myrmex16", "--sensor-profile", help="Sensor profile.",
                                  autocompletion=completion.sensor_profiles)
OPT_PROCEDURE = typer.Option("default", "--procedure", help="Procedure profile.",
                             autocompletion=completion.procedures)
OPT_FOXGLOVE = typer.Option(False, "--foxglove", help="Serve the run live over Foxglove's "
                            "WebSocket protocol (the recording's channels); needs "
                            "pip install 'tactcal[foxglove]'.")
OPT_FOXGLOVE_ADDRESS = typer.Option("127.0.0.1:8765", "--foxglove-address", metavar="HOST:PORT",
                                    help="Where --foxglove listens (port 0: any free one).")
# a run on the arm that can also be replayed (verify, track-edge): its recording options
OPT_RECORD_RUN = typer.Option(None, "--record", parser=output_file,
                              help="Session recording (.mcap); default: a timestamped file in "
                              "the session folder (none with --replay).")
OPT_FORCE_RECORD = typer.Option(False, "--force-record",
                                help="Replace an existing --record FILE.")

if TYPE_CHECKING:
    from tactcal.recording import Session
    from tactcal.result.toolframe import ToolFrame

err = console.plain_console()  # text as it is: brackets in paths and values stay


def load_profiles(robot: str, sensor: str, procedure: str, overrides: list[str]) -> Setup:
    return load_setup(robot, sensor, procedure, overrides)


def sim_world(setup: Setup, seed: int, noise: str, sim_tool: Path | None) -> SimWorld:
    return simulate(setup, seed, noise, sim_tool)


def warn(text: str) -> None:
    """A warning on stderr (what the run API's ``warn`` callbacks get from the CLI)."""
    err.print(Text.assemble(("warning:", "yellow"), " ", text))


def open_live_view(setup: Setup, foxglove: bool, address: str) -> None:
    """With --foxglove: start the live view before the run."""
    from tactcal.recording.live_view import parse_address

    host, port = parse_address(address)  # checked with or without --foxglove
    if not foxglove:
        return
    from tactcal.recording.live_view import FoxgloveView

    view = FoxgloveView(host, port)
    setup.live = view
    err.print(f"live view: {view.url} (Foxglove: Open connection, Foxglove WebSocket)")


def close_live_view(setup: Setup) -> None:
    """After the run, once the recording (which feeds the view to its last message) closed."""
    if setup.live is not None:
        view, setup.live = setup.live, None
        view.close()


def session_path(record: Path | str | None, command: str) -> Path:
    """The run's recording: ``--record``, else a new name in the sessions folder (whose
    history setting is checked now, before the run, not when it is pruned after it)."""
    if record is not None:
        return Path(record)
    from tactcal.recording import default_session_path, sessions

    sessions.keep_count()
    return default_session_path(command)


def print_recording(path: str, problem: str | None) -> None:
    """The recording's line, then the sessions folder's history trimmed (default names in the
    default folder only)."""
    from tactcal.recording import session_dir, sessions

    err.print(f"recording: {path}" + (" (incomplete)" if problem else ""))
    rec = Path(path)
    folder = session_dir()
    try:
        if rec.parent.resolve() != folder.resolve():
            return
        keep = sessions.keep_count()
    except (OSError, InputError):
        return
    removed = sessions.prune(folder, rec, keep)
    if removed:
        err.print(f"sessions: removed the {len(removed)} oldest recording(s) from {folder}, "
                  f"keeping the newest {keep} ({sessions.KEEP_VAR}; 0 keeps all)")


class RichReporter:
    """The procedure's progress on stderr: one bar per phase, warnings as they come."""

    def __init__(self, console: Console = err, enabled: bool = True) -> None:
        self.console = console
        self.enabled = enabled and console.is_terminal
        self._progress: Progress | None = None
        self._task = None

    def phase(self, name: str, text: str) -> None:
        if not self.enabled:
            self.console.print(text, style="bold")
            return
        self._stop()
        self._progress = Progress(TextColumn("{task.description}"), BarColumn(),
                                  TimeElapsedColumn(), console=self.console, transient=False)
        self._progress.start()
        self._task = self._progress.add_task(text, total=1.0)

    def progress(self, fraction: float) -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=fraction)

    def phase_done(self, name: str, summary: dict) -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=1.0)
            self._stop()
        if summary.get("ended_early"):  # the stop rule ended it: say why it was enough
            what = (f"{summary['cycles']} roll cycles pin the translation" if "cycles" in summary
                    else f"{summary['goals_reached']} goals pin the rotation")
            self.console.print(f"  {name}: enough after {summary['duration_s']:.1f} s: {what}")

    def warn(self, text: str) -> None:
        self._stop()
        self.console.print(Text.assemble(("warning:", "yellow"), " ", text))

    def _stop(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


class StepProgress:
    """A long command's progress on stderr: a bar on a terminal; elsewhere (a log, CI) one
    line per tenth of the work, so a log shows it is moving without a line per step."""

    def __init__(self, text: str, total: int, console: Console = err) -> None:
        self.console, self.text, self.total = console, text, max(int(total), 1)
        self._bar: Progress | None = None
        self._shown = 0  # tenths printed (no terminal)
        if console.is_terminal:
            self._bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                 TextColumn("{task.completed:.0f}/{task.total:.0f}"),
                                 TimeElapsedColumn(), console=console, transient=True)
            self._bar.start()
            self._task = self._bar.add_task(text, total=self.total)

    def update(self, done: int, text: str | None = None) -> None:
        if text is not None:
            self.text = text
        if self._bar is not None:
            self._bar.update(self._task, completed=done, description=self.text)
            return
        tenth = min(10, done * 10 // self.total)
        if tenth > self._shown:
            self._shown = tenth
            self.console.print(f"{self.text}: {done}/{self.total}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __enter__(self) -> StepProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def pose_json(T: np.ndarray) -> dict:
    return {"translation_m": [float(v) for v in T[:3, 3]],
            "quaternion_xyzw": [float(v) for v in quat_xyzw(T[:3, :3])]}


def pose_error(T: np.ndarray, T_true: np.ndarray) -> dict:
    return {"translation_m": float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
            "rotation_rad": rotation_angle(T[:3, :3], T_true[:3, :3])}


def print_json(obj: dict) -> None:
    """One strict JSON object on stdout: a NaN or infinity (no data) is written as null."""
    sys.stdout.write(json.dumps(_finite(obj), allow_nan=False) + "\n")
    sys.stdout.flush()
    console.json_printed = True


def _finite(o):  # any JSON-able value
    """``o`` as plain JSON values, non-finite floats as None (strict parsers refuse NaN)."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (np.ndarray, np.generic, Path)):
        return _finite(_jsonable(o))
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _jsonable(o):  # json hook
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def close_run(setup: Setup, recorder) -> str | None:  # a Recorder
    """:func:`tactcal.run.api.close_run` with the CLI's warnings and recording line."""
    from tactcal.run.api import close_run as close

    return close(setup, recorder, warn, print_recording)


def open_recorded_run(replay: Path, command: str, frame: ToolFrame, other_hint: str = "",
                      verb: str = "ran") -> Session:
    """The recording of a ``tactcal COMMAND`` run steered by ``frame``, for ``--replay``.

    Refuses (one line) a recording of another command or of another tool frame: the
    recorded motion was steered by the frame it was made with.
    """
    import importlib.util

    if importlib.util.find_spec("tactcal.drivers.replay") is None:
        raise InputError("--replay: replay support is not installed in this tactcal "
                         "(tactcal.drivers.replay is missing)")
    from tactcal.recording import open_session

    session = open_session(replay, partial_hint=f"{command} replays whole recordings only")
    recorded_command = session.metadata.get("command")
    if not (isinstance(recorded_command, list) and len(recorded_command) > 1
            and recorded_command[1] == command):
        what = (f"`{' '.join(map(str, recorded_command[:2]))}`"
                if isinstance(recorded_command, list) else "another run")
        raise InputError(f"--replay: {replay} is a recording of {what}, not of `tactcal "
                         f"{command}`{other_hint}")
    recorded = session.metadata.get("tool_frame")
    T = np.asarray(recorded.get("matrix"), float) if isinstance(recorded, dict) else None
    if T is None or T.shape != (4, 4) or np.max(np.abs(T - frame.T)) > 1e-9:
        raise InputError(f"--replay: {replay} {verb} with another tool frame than the one "
                         "given; the recorded motion was steered by that frame: pass its YAML")
    return session
