"""``tactcal calibrate``: run the procedure and write the tool frame."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import typer
from rich.table import Table

from tactcal import __version__, outputs, run
from tactcal.atomic import output_file
from tactcal.cli import app
from tactcal.commands.common import (
    OPT_FOXGLOVE,
    OPT_FOXGLOVE_ADDRESS,
    OPT_JSON_OUT,
    OPT_PROCEDURE,
    OPT_PROFILE,
    OPT_ROBOT,
    OPT_SENSOR,
    OPT_SENSOR_PROFILE,
    OPT_SIM,
    OPT_SIM_NOISE,
    OPT_SIM_TOOL,
    RichReporter,
    StepProgress,
    close_live_view,
    err,
    load_profiles,
    open_live_view,
    pose_error,
    pose_json,
    print_json,
    print_recording,
    session_path,
    sim_world,
    warn,
)
from tactcal.devices import RecordedSource
from tactcal.errors import InputError, RefusedFrame, SafetyStop
from tactcal.frames import make_T, rpy
from tactcal.profile import unused_on_reestimate
from tactcal.run.api import Setup
from tactcal.run.procedure import CalibrationResult
from tactcal.sim.process import cell_stats, start_sim_cell

if TYPE_CHECKING:
    from tactcal.result.toolframe import ToolFrame


@app.command()
def calibrate(
    sim: bool = OPT_SIM,
    robot: str = OPT_ROBOT,
    sensor: str = OPT_SENSOR,
    output: Path = typer.Option(Path("tool_frame.yaml"), "-o", "--output", parser=output_file,
                                help="Tool-frame YAML to write ('-': stdout)."),
    force: bool = typer.Option(False, "--force", help="Replace an existing output file, write "
                               "into a non-empty --report DIR (never a recording: "
                               "--force-record)."),
    force_record: bool = typer.Option(False, "--force-record", help="Replace an existing "
                                      "--record FILE (a recording is a run's only copy)."),
    json_out: bool = OPT_JSON_OUT,
    seed: int = typer.Option(None, "--seed", help="Simulation: draws the tool, object and "
                             "teach-in (default 0)."),
    sim_noise: str = OPT_SIM_NOISE,
    sim_tool: Path = OPT_SIM_TOOL,
    profile: str = OPT_PROFILE,
    sensor_profile: str = OPT_SENSOR_PROFILE,
    procedure: str = OPT_PROCEDURE,
    overrides: list[str] = typer.Option([], "--set", help="Procedure override KEY=VALUE, "
                                        "e.g. --set estimators.gamma_r=2.0 (repeatable)."),
    record: Path = typer.Option(None, "--record", parser=output_file,
                                help="Session recording (.mcap); default: a timestamped file "
                                "in the session folder (docs/recording.md)."),
    replay: Path = typer.Option(None, "--replay", help="Re-run the estimators on a recording, "
                                "without hardware."),
    wire: bool = typer.Option(False, "--wire", help="With --sim: go through the device "
                              "families' emulators (the robot's and the sensor's, in a child "
                              "process) with the real drivers; runs in real time."),
    partial: bool = typer.Option(False, "--partial", help="With --replay: use the readable part "
                                 "of a damaged recording."),
    report: Path = typer.Option(None, "--report", help="Write plots, report.md and report.html into DIR "
                                "(--force: into a non-empty DIR)."),
    foxglove: bool = OPT_FOXGLOVE,
    foxglove_address: str = OPT_FOXGLOVE_ADDRESS,
) -> None:
    """Calibrate the tactile tool's transform on the flange by touch."""
    if outputs.is_stdout(output) and json_out:
        raise InputError("-o - and --json would both write to stdout: give -o FILE with --json")
    if partial and replay is None:
        raise InputError("--partial only applies with --replay FILE (re-estimating the readable "
                         "part of a damaged recording)")
    if replay is not None:
        if sim or robot or sensor:
            raise InputError("--replay needs no devices: drop --sim/--robot/--sensor")
        unused = [name for name, given in (("--wire", wire), ("--record", record is not None),
                                           ("--force-record", force_record),
                                           ("--seed", seed is not None),
                                           ("--sim-tool", sim_tool is not None),
                                           ("--sim-noise", sim_noise != "realistic"),
                                           ("--foxglove", foxglove)) if given]
        if unused:
            raise InputError(f"{', '.join(unused)}: do not apply with --replay (it re-runs the "
                             "estimators on the recorded data, with its recorded seed)")
        motion = unused_on_reestimate(overrides)
        if motion:
            shown = ", ".join(f"--set {o}" if len(o) <= 60 else f"--set {o[:50]}..." for o in motion)
            raise InputError(f"{shown}: {'does' if len(motion) == 1 else 'do'} not apply with "
                             "--replay: it re-runs the estimators on the recorded motion, which "
                             "this changes no more (--set applies there to estimators., "
                             "explore., object., quality. and teach_in.window_s/min_travel_m)")
        outputs.check_file(output, force, "-o")
        _check_report(report, force)
        setup = load_profiles(profile, sensor_profile, procedure, overrides)
        _replay(setup, replay, partial, output, force, json_out, report)
        return
    if force_record and record is None:
        raise InputError("--force-record replaces the --record FILE: give --record FILE")
    if sim and (robot or sensor):
        raise InputError("--sim replaces --robot/--sensor; give one or the other")
    if not sim and not (robot and sensor):
        raise InputError("give --sim, or both --robot URL and --sensor URL")
    if not sim and (sim_tool or sim_noise != "realistic" or seed is not None):
        raise InputError("--seed, --sim-tool and --sim-noise only apply with --sim")
    seed = 0 if seed is None else seed
    # every output and every device URL is checked before any file is made or anything moves
    outputs.check_file(output, force, "-o")
    _check_report(report, force)
    setup = load_profiles(profile, sensor_profile, procedure, overrides)
    rec_path = session_path(record, "calibrate")
    outputs.check_recording(rec_path, force_record, "calibrate", setup.robot_profile.cycle_s)
    cell = None
    if sim:
        sim_world(setup, seed, sim_noise, sim_tool)
        robot, sensor = "sim://", "sim://"
        if wire:
            cell, robot, sensor = start_sim_cell(profile, sensor_profile,
                                                 setup.robot_profile.cycle_s, seed, sim_noise,
                                                 sim_tool, setup.world.e_T_s)
            setup.stoppers.append(cell.stop)
    elif wire:
        raise InputError("--wire only applies with --sim")
    open_live_view(setup, foxglove, foxglove_address)
    try:
        out = run.calibrate(setup, robot, sensor, recording=rec_path, force_record=force_record,
                            reporter=RichReporter(err), warn=warn, on_recording=print_recording)
    except (RefusedFrame, SafetyStop):
        if setup.world is not None and setup.world.harsh is not None:
            from tactcal.sim.harsh import describe

            err.print(f"harsh world drew: {describe(setup.world.truth())}")  # what fooled it
        raise
    finally:
        close_live_view(setup)
    result, frame, wall = out.result, out.frame, out.wall_s
    redo = _redo_hint(out.recording, out.recording_problem)
    try:
        _save(frame, output, force)
    except OSError as exc:
        why = outputs.save_failed(exc)
        if out.recording_problem or not out.recording:
            raise outputs.OutputError(_frame_last_resort(frame, output, why)) from None
        raise outputs.OutputError(f"cannot write the tool frame to {output} "
                                  f"({why}); {redo} -o FILE`") from None
    truth = run.truth(setup)
    _print_summary(result, truth, output, wall)
    if setup.world is not None and setup.world.harsh is not None:
        from tactcal.sim.harsh import describe

        err.print(f"harsh world drew: {describe(setup.world.truth())}")
    _write_report(report, result, truth, force, f"the tool frame is in {output}; {redo} "
                  f"-o OTHER.yaml --report {report}`")
    if json_out:
        doc = {
            "tactcal_version": __version__,
            "output": str(output),
            "frame": {**pose_json(frame.T), "rpy_rad": frame.rpy.tolist(),
                      "parent_frame": frame.parent_frame, "child_frame": frame.child_frame,
                      "std_translation_m": frame.quality["std_translation_m"],
                      "std_rotation_rad": frame.quality["std_rotation_rad"]},
            "online": pose_json(make_T(result.online_e_R_s, result.online_r_es)),
            "batch_rms_residual_m": result.batch.rms_m,
            "robot_time_s": result.robot_time_s,
            "wall_time_s": wall,
            "ticks": result.ticks,
            "phases": result.phases,
            "warnings": result.warnings,
            "recording": out.recording,
        }
        if truth is not None:
            doc["truth"] = pose_json(truth)
            if setup.world.harsh is not None:
                doc["truth"]["harsh"] = setup.world.truth()["harsh"]
            doc["error"] = pose_error(frame.T, truth)
            doc["online_error"] = pose_error(make_T(result.online_e_R_s, result.online_r_es), truth)
        if cell is not None:
            doc["wire"] = cell_stats(cell)
        if isinstance(setup.robot, RecordedSource):
            doc["replay"] = out.robot_stats  # the commands against the recorded ones
        print_json(doc)


def _print_summary(result: CalibrationResult, truth: np.ndarray | None, output: Path,
                   wall: float) -> None:
    T = result.frame.T
    std_t = np.array(result.frame.quality["std_translation_m"]) * 1000
    std_r = np.degrees(result.frame.quality["std_rotation_rad"])
    table = Table(title=f"e_T_s: {result.frame.parent_frame} -> {result.frame.child_frame}")
    table.add_column("")
    for name in ("x", "y", "z"):
        table.add_column(name, justify="right")
    table.add_row("translation (mm)", *[f"{v * 1000:.3f}" for v in T[:3, 3]])
    table.add_row("  1-sigma (mm)", *[f"{v:.3f}" for v in std_t])
    table.add_row("rotation rpy (deg)", *[f"{v:.3f}" for v in np.degrees(rpy(T[:3, :3]))])
    table.add_row("  1-sigma (deg)", *[f"{v:.4f}" for v in std_r])
    table.add_row("online (paper) (mm)", *[f"{v * 1000:.3f}" for v in result.online_r_es])
    if truth is not None:
        table.add_row("truth (mm)", *[f"{v * 1000:.3f}" for v in truth[:3, 3]])
        table.add_row("truth rpy (deg)", *[f"{v:.3f}" for v in np.degrees(rpy(truth[:3, :3]))])
    err.print(table)
    if truth is not None:
        e = pose_error(T, truth)
        R_on = result.online_e_R_s
        e_on = pose_error(np.block([[R_on, result.online_r_es[:, None]], [np.zeros((1, 3)), 1]]),
                          truth)
        err.print(f"error vs truth: refined {e['translation_m'] * 1000:.3f} mm, "
                  f"{np.degrees(e['rotation_rad']):.4f} deg; online (paper) "
                  f"{e_on['translation_m'] * 1000:.3f} mm, {np.degrees(e_on['rotation_rad']):.4f} deg")
    exc = result.batch.excitation
    parts = [f"{k} {v['worst_std_translation_m'] * 1000:.3g} mm / "
             f"{np.degrees(v['worst_std_rotation_rad']):.2g} deg"
             for k, v in exc.items() if k in ("ep1", "ep2", "ep3", "all")]
    err.print("excitation (best 1-sigma each primitive's data alone allow in its weakest "
              "direction): " + "; ".join(parts))
    err.print(f"batch residual {result.batch.rms_m * 1000:.3f} mm rms over "
              f"{result.batch.n_samples} samples; robot moved {result.robot_time_s:.1f} s "
              f"({wall:.1f} s wall)")
    err.print(f"wrote {'the tool frame to stdout' if outputs.is_stdout(output) else output}")


def _save(frame: ToolFrame, output: Path, force: bool) -> None:
    """The tool frame to its file, or to stdout for ``-o -``."""
    if outputs.is_stdout(output):
        outputs.write_stdout(frame.to_yaml())
    else:
        frame.save(output, force=force)


def _frame_last_resort(frame: ToolFrame, output: Path, why: str) -> str:
    """Neither the frame's file nor a whole recording (a full disk under both): the frame
    itself on stderr, the run's only copy, and the message for the line after it."""
    import sys

    sys.stderr.write(f"# the tool frame, not written to {output} ({why}):\n{frame.to_yaml()}")
    sys.stderr.flush()
    return (f"cannot write the tool frame to {output} ({why}), and the recording is not whole: "
            "the frame is printed above on stderr, its only copy; save it into a file on "
            "another disk")


def _redo_hint(rec_path: str | None, rec_problem: str | None) -> str:
    """How to solve the run again from its recording, for a failed write's message."""
    if rec_problem:
        return (f"the recording {rec_path} holds the run up to where it failed: re-solve it "
                f"with `tactcal calibrate --replay {rec_path} --partial")
    return f"the recording {rec_path} holds the run: re-solve it with " \
           f"`tactcal calibrate --replay {rec_path}"


def _check_report(report: Path | None, force: bool) -> None:
    if report is not None:
        from tactcal.result.report import check_report_dir

        check_report_dir(report, force)
        outputs.check_dir(report, "--report")


def _write_report(report: Path | None, result: CalibrationResult, truth: np.ndarray | None,
                  force: bool, redo: str = "") -> None:
    """After the frame is safe on disk: a plotting failure cannot lose it."""
    if report is not None:
        from tactcal.result.report import write_calibration_report

        try:
            write_calibration_report(result, report, truth=truth, force=force)
        except OSError as exc:
            raise outputs.OutputError(f"cannot write the report to {report} "
                                      f"({outputs.save_failed(exc)}); {redo}") from None
        err.print(f"wrote the report to {report / 'report.md'} and {report / 'report.html'} "
                  "(one page, the plots inlined)")


def _replay(setup: Setup, path: Path, partial: bool, output: Path, force: bool,
            json_out: bool, report: Path | None = None) -> None:
    from tactcal.run.reestimate import reestimate

    t0 = time.monotonic()
    shown: list[StepProgress] = []

    def progress(done: int, total: int) -> None:
        if not shown:
            shown.append(StepProgress(f"re-estimating {path}: ticks", total))
        shown[0].update(done)

    try:
        frame, est, info = reestimate(path, setup.robot_profile, setup.sensor_profile,
                                      setup.procedure, allow_partial=partial, progress=progress)
    finally:
        for s in shown:
            s.close()
    wall = time.monotonic() - t0
    if not info["complete"]:
        warn(f"{info['problem']}; used the readable part")
    for w in frame.quality.get("warnings", []):
        warn(w)
    try:
        _save(frame, output, force)
    except OSError as exc:
        raise outputs.OutputError(f"cannot write the tool frame to {output} "
                                  f"({outputs.save_failed(exc)}); re-solve with -o elsewhere"
                                  ) from None
    truth = np.asarray(info["truth"][0]["e_T_s"]) if info["truth"] else None
    err.print(f"re-estimated from {info['ticks']} recorded ticks in {wall:.1f} s")
    if report is not None:
        result = CalibrationResult(frame=frame, online_e_R_s=est.e_R_s.copy(),
                                   online_r_es=est.r_es.copy(), batch=info["batch"], phases=[],
                                   robot_time_s=0.0, ticks=info["ticks"],
                                   warnings=list(info["batch"].warnings), estimator=est,
                                   capture=info["capture"])
        _write_report(report, result, truth, force, f"the tool frame is in {output}")
    if truth is not None:
        e = pose_error(frame.T, truth)
        err.print(f"error vs recorded truth: {e['translation_m'] * 1000:.3f} mm, "
                  f"{np.degrees(e['rotation_rad']):.4f} deg")
    err.print(f"wrote {'the tool frame to stdout' if outputs.is_stdout(output) else output}")
    if json_out:
        out = {"tactcal_version": __version__, "output": str(output), "replay": str(path),
               "frame": pose_json(frame.T), "ticks": info["ticks"], "complete": info["complete"],
               "session_complete": info["ended_normally"],
               "batch_rms_residual_m": info["batch"].rms_m, "wall_time_s": wall,
               "warnings": frame.quality.get("warnings", [])}
        if truth is not None:
            out["truth"] = pose_json(truth)
            out["error"] = pose_error(frame.T, truth)
        print_json(out)
