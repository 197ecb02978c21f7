"""The run API: a calibration or a verification from profiles and device URLs to a result.

The command line is a thin layer over this module; tests and Python users call it alike::

    from tactcal import run
    setup = run.load_setup("lwr4plus", "myrmex16", "default")
    run.simulate(setup, seed=3)                      # or leave it out on hardware
    out = run.calibrate(setup, "sim://", "sim://", recording="s.mcap")
    out.frame.save("tool_frame.yaml")

One calibration, in order: :func:`load_setup` (profiles) -> :func:`simulate` (simulation only)
-> :func:`calibrate`, which opens the recording (:func:`open_recording`: metadata and the
simulated truth, made here for every command), opens both devices through the registry,
runs :class:`tactcal.run.procedure.Calibration` (the tick loop of :mod:`tactcal.run.loop`, whose
:class:`tactcal.perception.observation.Observer` feeds the estimators), closes everything, and puts
the provenance on the frame.
"""

from __future__ import annotations

import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tactcal import __version__
from tactcal.atomic import check_writable
from tactcal.devices import Preflights, RecordedSource, Robot, TactileSensor, robot_stats
from tactcal.errors import InputError
from tactcal.profile import (
    ProcedureProfile,
    RobotProfile,
    SensorProfile,
    check_together,
    load_procedure,
    load_robot,
    load_sensor,
)
from tactcal.recording import NullRecorder, Recorder
from tactcal.registry import DeviceContext, open_robot, open_sensor
from tactcal.sim.world import NOISE_MODELS, SimWorld, noise_model

if TYPE_CHECKING:  # the run's modules load when a run starts (the CLI's other commands need none)
    from tactcal.recording.live_view import LiveView
    from tactcal.result.toolframe import ToolFrame
    from tactcal.run.loop import Reporter
    from tactcal.run.procedure import CalibrationResult
    from tactcal.run.verification import VerificationResult


def _stderr(text: str) -> None:
    sys.stderr.write(text + "\n")


@dataclass
class Setup:
    """The profiles of a run, its devices once open, and the simulated world if any."""

    robot_profile: RobotProfile
    sensor_profile: SensorProfile
    procedure: ProcedureProfile
    robot: Robot | None = None
    sensor: TactileSensor | None = None
    world: SimWorld | None = None
    simulation: dict | None = None  # seed, noise, sim_tool: for provenance
    stoppers: list[Callable[[], None]] = field(default_factory=list)  # emulators to stop
    devices: dict = field(default_factory=dict)  # URLs, for provenance
    live: LiveView | None = None  # a live view of the recording's channels (--foxglove)

    def close(self, warn: Callable[[str], None] = _stderr) -> None:
        for dev in (self.robot, self.sensor):
            if dev is not None:
                try:
                    dev.close()
                except Exception as exc:  # closing must not hide the real error
                    warn(f"closing a device: {exc}")
        for stop in reversed(self.stoppers):
            stop()


def load_setup(robot: str, sensor: str, procedure: str, overrides: list[str] | None = None) -> Setup:
    """Profiles by name or file; ``overrides`` as ``--set KEY=VALUE``; what one asks of another
    is checked here, before any run."""
    setup = Setup(load_robot(robot), load_sensor(sensor),
                  load_procedure(procedure, overrides or []))
    check_together(setup.robot_profile, setup.sensor_profile, setup.procedure)
    return setup


def check_seed(seed: int, option: str = "--seed") -> None:
    """A seed NumPy takes: a whole number >= 0 (it refuses negative ones with a traceback)."""
    if seed < 0:
        raise InputError(f"{option} {seed}: must be 0 or more")


def check_noise(noise: str) -> None:
    """A --sim-noise value: one of NOISE_MODELS, or harsh:EFFECT,... (InputError if not)."""
    try:
        noise_model(noise)
    except ValueError as exc:
        raise InputError(f"--sim-noise: {exc} (one of {', '.join(NOISE_MODELS)}, or "
                         "harsh:EFFECT,...)") from None


def simulate(setup: Setup, seed: int = 0, noise: str = "realistic",
             sim_tool: Path | None = None) -> SimWorld:
    """Give the setup the simulated world of ``seed`` (the tool from ``sim_tool`` if given)."""
    check_seed(seed)
    check_noise(noise)
    true_tool = None
    if sim_tool is not None:
        from tactcal.result.toolframe import load

        true_tool = load(sim_tool).T
    setup.world = SimWorld(setup.robot_profile, setup.sensor_profile, seed=seed, noise=noise,
                           true_tool=true_tool, tip=setup.procedure.object)
    setup.simulation = {"seed": seed, "noise": noise,
                        "sim_tool": str(sim_tool) if sim_tool else None}
    return setup.world


def open_devices(setup: Setup, robot_url: str, sensor_url: str) -> None:
    # a driver whose robot bounds contact forces itself (franka) takes the procedure's cap
    ctx = DeviceContext(setup.robot_profile, setup.sensor_profile, setup.world,
                        extra={"max_force_n": setup.procedure.servo.max_force_n})
    setup.devices = {"robot": robot_url, "sensor": sensor_url}
    setup.robot = open_robot(robot_url, ctx)
    setup.sensor = open_sensor(sensor_url, ctx)
    for dev in (setup.robot, setup.sensor):  # a driver's cheap checks before any file is made
        if isinstance(dev, Preflights):
            dev.preflight()


def command_line() -> list[str]:
    return ["tactcal", *sys.argv[1:]]


def open_recording(path: str | Path, force_record: bool, setup: Setup, command: list[str],
                   extra: dict | None = None, tool: ToolFrame | None = None) -> Recorder:
    """The session recording with its metadata (profiles as loaded, devices, simulation) and,
    in simulation, the truth in its own channel that no estimator reads. ``force_record``
    replaces an existing file (a recording is a run's only copy: never by default). ``tool``:
    the frame a run uses (verify, track-edge), on /tf_static and /robot_description."""
    from tactcal.kinematics import FlangePose
    from tactcal.recording import McapRecorder
    from tactcal.result.urdf_export import PadBox

    # the URDF with the tool carries the pad, as export-urdf's default writes it; the
    # encoding in a process of its own, off the interpreter lock the control loop needs
    rec = McapRecorder(path, force=force_record, joint_names=setup.robot_profile.joints,
                       flange_pose=FlangePose(setup.robot_profile), robot=setup.robot_profile,
                       tool=tool, pad=PadBox.from_sensor(setup.sensor_profile),
                       live=setup.live, process=True)
    sim = setup.simulation
    rec.metadata({
        "command": command, "tactcal_version": __version__,
        "robot": setup.robot_profile.model_dump(), "sensor": setup.sensor_profile.model_dump(),
        "procedure": setup.procedure.model_dump(), "devices": dict(setup.devices),
        "simulation": {"seed": sim["seed"], "noise": sim["noise"]} if sim else None,
        **(extra or {}),
    })
    if setup.world is not None:
        rec.truth(setup.world.truth())
    return rec


def close_run(setup: Setup, rec: Recorder, warn: Callable[[str], None] = _stderr,
              on_recording: Callable[[str, str | None], None] | None = None) -> str | None:
    """Close the devices, then the recording (even if closing a device failed or a stop signal
    came meanwhile). A recording that failed (a full disk) costs the run nothing: it is a
    warning, and the text is returned for the frame's provenance."""
    from tactcal.recording import RecordingError
    from tactcal.run.stopsignals import deferred

    with deferred():  # a stop signal now must not leave the recording without its footer
        try:
            setup.close(warn)
        finally:
            problem = None
            try:
                rec.close()
            except RecordingError as exc:
                problem = str(exc)
                warn(f"{problem}; the recording stopped there and the run went on without it")
            if getattr(rec, "note", ""):  # another run took the recording's name meanwhile
                warn(rec.note)
            if rec.path and on_recording is not None:
                on_recording(rec.path, problem)
    return problem


def _open_run(setup: Setup, robot_url: str, sensor_url: str, recording: str | Path | None,
              force_record: bool, command: list[str], extra: Callable[[], dict],
              tool: ToolFrame | None = None) -> Recorder:
    """Devices first (the drivers parse their URLs and check; nothing moves yet), then the
    recording with the run's ``extra()`` metadata (it may ask the open devices); on any
    failure everything opened so far is closed again."""
    try:
        open_devices(setup, robot_url, sensor_url)
        if recording is None:
            return NullRecorder()
        return open_recording(recording, force_record, setup, command,
                              {**extra(), "cycle_s": setup.robot.cycle_s}, tool)
    except BaseException:
        setup.close()
        raise


@dataclass
class CalibrationRun:
    """What :func:`calibrate` gives: the result (its frame with provenance), and the run's facts."""

    result: CalibrationResult
    recording: str | None
    wall_s: float
    robot_stats: dict
    recording_problem: str | None = None  # the recording failed (a full disk); the run did not

    @property
    def frame(self) -> ToolFrame:
        return self.result.frame


def calibrate(setup: Setup, robot_url: str, sensor_url: str, *, recording: str | Path | None,
              force_record: bool = False, reporter: Reporter | None = None,
              command: list[str] | None = None, warn: Callable[[str], None] = _stderr,
              on_recording: Callable[[str, str | None], None] | None = None) -> CalibrationRun:
    """One calibration over the devices at the URLs, recorded to ``recording`` (None: not
    recorded). Devices and emulators are closed at the end, also on a fault."""
    from tactcal.run.procedure import Calibration

    command = command if command is not None else command_line()
    if recording is not None:
        check_writable(Path(recording), force_record)
    rec = _open_run(setup, robot_url, sensor_url, recording, force_record, command, dict)
    recorded = (setup.robot.recording_metadata or {}).get("command") if isinstance(
        setup.robot, RecordedSource) else None
    if isinstance(recorded, list) and len(recorded) > 1 and recorded[1] != "calibrate":
        # a verify session moved the arm along another frame's checks, not the primitives
        close_run(setup, rec, warn, None)
        raise InputError(f"--robot {robot_url}: a recording of `tactcal {recorded[1]}`, not of "
                         "a calibration: replay a recording made by `tactcal calibrate`")
    t_wall = time.monotonic()
    try:
        cal = Calibration(setup.robot, setup.sensor, setup.robot_profile, setup.sensor_profile,
                          setup.procedure, recorder=rec, reporter=reporter)
        result = cal.run()
        rec.tool_frame(result.frame)  # /tf_static and /robot_description of the recording
    finally:
        try:
            if setup.world is not None and setup.world.harsh is not None:
                rec.truth(setup.world.truth())  # again at the end: what of the slip did
        finally:
            problem = close_run(setup, rec, warn, on_recording)
    wall = time.monotonic() - t_wall
    result.frame.provenance.update({
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "command": shlex.join(command),
        "devices": setup.devices,
        "recording": rec.path,
    })
    if problem:
        result.frame.provenance["recording_problem"] = problem
    if setup.simulation is not None:
        result.frame.provenance["simulation"] = dict(setup.simulation)
    return CalibrationRun(result, rec.path, wall, robot_stats(setup.robot), problem)


def truth(setup: Setup) -> np.ndarray | None:
    """The simulated true ``e_T_s`` (reports and the error figures only)."""
    return setup.world.e_T_s if setup.world is not None else None


@dataclass
class VerificationRun:
    """What :func:`verify` gives: the checks' result and the run's facts."""

    result: VerificationResult
    recording: str | None
    wall_s: float
    recording_problem: str | None = None


def verify(setup: Setup, frame: ToolFrame, robot_url: str, sensor_url: str, *,
           recording: str | Path | None, force_record: bool = False,
           reporter: Reporter | None = None, command: list[str] | None = None,
           warn: Callable[[str], None] = _stderr,
           on_recording: Callable[[str, str | None], None] | None = None) -> VerificationRun:
    """The verification of ``frame`` over the devices at the URLs (the simulated truth added
    in simulation), recorded to ``recording`` (None: not recorded)."""
    from tactcal.run.verification import Verification

    command = command if command is not None else command_line()
    if recording is not None:
        check_writable(Path(recording), force_record)
    rec = _open_run(setup, robot_url, sensor_url, recording, force_record, command,
                    lambda: {"tool_frame": frame.to_dict()}, frame)
    t_wall = time.monotonic()
    try:
        v = Verification(frame, setup.robot, setup.sensor, setup.robot_profile,
                         setup.sensor_profile, setup.procedure, recorder=rec, reporter=reporter)
        result = v.run()
    finally:
        problem = close_run(setup, rec, warn, on_recording)
    if setup.world is not None:
        result.add_truth(setup.world.e_T_s, setup.procedure.verify)
    return VerificationRun(result, rec.path, time.monotonic() - t_wall, problem)
