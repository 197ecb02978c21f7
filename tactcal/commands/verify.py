"""``tactcal verify``: run checks on the arm that a wrong tool frame cannot pass."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich.table import Table
from rich.text import Text

from tactcal import __version__, outputs, run
from tactcal.cli import app
from tactcal.commands.common import (
    OPT_FORCE_RECORD,
    OPT_JSON_OUT,
    OPT_PROCEDURE,
    OPT_PROFILE,
    OPT_RECORD_RUN,
    OPT_ROBOT,
    OPT_SENSOR,
    OPT_SENSOR_PROFILE,
    OPT_SIM,
    OPT_SIM_NOISE,
    OPT_SIM_TOOL,
    RichReporter,
    Setup,
    err,
    load_profiles,
    open_recorded_run,
    print_json,
    print_recording,
    session_path,
    sim_world,
    warn,
)
from tactcal.errors import InputError
from tactcal.result.toolframe import ToolFrame, load
from tactcal.run.verification import VerificationResult


def require_flange_parent(frame: ToolFrame, setup: Setup, path: Path) -> None:
    """The frame must hang off this robot's flange, or every check would be meaningless."""
    flange = setup.robot_profile.flange_link
    if frame.parent_frame != flange:
        raise InputError(f"{path}: parent_frame is '{frame.parent_frame}', but robot profile "
                         f"'{setup.robot_profile.name}' has its flange at '{flange}': this frame "
                         "was calibrated for another robot (or edited); pass the right --profile")


def _replay_source(replay: Path, frame: ToolFrame) -> tuple[str, np.ndarray | None]:
    """The replay URL of a recorded verify session, and its recorded truth (simulation)."""
    session = open_recorded_run(replay, "verify", frame, "; verify replays its own sessions "
                                "(re-estimate a calibration with `tactcal calibrate --replay`)",
                                verb="was verified")
    truth = session.truth()
    e_T_s = np.asarray(truth[0]["e_T_s"], float) if truth and "e_T_s" in truth[0] else None
    return f"replay://{replay}", e_T_s


@app.command()
def verify(
    tool: Path = typer.Argument(..., help="Tool-frame YAML to verify (from tactcal calibrate)."),
    sim: bool = OPT_SIM,
    robot: str = OPT_ROBOT,
    sensor: str = OPT_SENSOR,
    replay: Path = typer.Option(None, "--replay", help="Re-run the checks on a recorded session."),
    json_out: bool = OPT_JSON_OUT,
    report: Path = typer.Option(None, "--report", help="Write plots, report.md and report.html "
                                "into DIR."),
    record: Path = OPT_RECORD_RUN,
    force: bool = typer.Option(False, "--force", help="Write into a non-empty --report DIR."),
    force_record: bool = OPT_FORCE_RECORD,
    seed: int = typer.Option(None, "--seed", help="Simulation: the same world as calibrate "
                             "--seed (default 0)."),
    sim_noise: str = OPT_SIM_NOISE,
    sim_tool: Path = OPT_SIM_TOOL,
    profile: str = OPT_PROFILE,
    sensor_profile: str = OPT_SENSOR_PROFILE,
    procedure: str = OPT_PROCEDURE,
    overrides: list[str] = typer.Option([], "--set", help="Procedure override KEY=VALUE, "
                                        "e.g. --set verify.max_pivot_drift_mm=0.3 (repeatable)."),
) -> None:
    """Check a calibrated tool frame on the arm: pivot, tracking and chain tests.

    Exit 0 when every check passes, 1 when one fails (thresholds: the procedure
    profile's verify section), 2 bad input, 3 a safe stop.
    """
    sources = sum([sim, bool(robot or sensor), replay is not None])
    if sources != 1:
        raise InputError("give one of --sim, --robot URL --sensor URL, or --replay FILE")
    if (robot or sensor) and not (robot and sensor):
        raise InputError("give both --robot URL and --sensor URL")
    if not sim and (sim_tool or sim_noise != "realistic" or seed is not None):
        raise InputError("--seed, --sim-tool and --sim-noise only apply with --sim")
    seed = 0 if seed is None else seed
    if force_record and record is None:
        raise InputError("--force-record replaces the --record FILE: give --record FILE")
    frame = load(tool)
    setup = load_profiles(profile, sensor_profile, procedure, overrides)
    require_flange_parent(frame, setup, tool)
    # every output and every device URL is checked before any file is made or anything moves
    if report is not None:
        from tactcal.result.report import check_report_dir

        check_report_dir(report, force)
        outputs.check_dir(report, "--report")
    rec_path = None  # verify --replay records nothing unless asked to
    if replay is None or record is not None:
        rec_path = session_path(record, "verify")
        outputs.check_recording(rec_path, force_record, "verify", setup.robot_profile.cycle_s)
    truth = None
    if sim:
        truth = sim_world(setup, seed, sim_noise, sim_tool).e_T_s
        robot, sensor = "sim://", "sim://"
        _warn_other_world(frame, seed, sim_tool)
    elif replay is not None:
        robot, truth = _replay_source(replay, frame)
        sensor = robot
    out = run.verify(setup, frame, robot, sensor, recording=rec_path, force_record=force_record,
                     reporter=RichReporter(err), warn=warn, on_recording=print_recording)
    result, wall = out.result, out.wall_s
    if replay is not None and truth is not None:
        result.add_truth(truth, setup.procedure.verify)  # the recorded truth
    _print_verdict(result, tool)
    if report is not None:
        from tactcal.result.report import write_verification_report

        try:
            write_verification_report(result, report, truth=truth, force=force)
        except OSError as exc:
            verdict = "PASS" if result.passed else "FAIL"
            again = (f"the recording {out.recording} holds the run: `tactcal verify {tool} "
                     f"--replay {out.recording} --report DIR` makes it again"
                     if out.recording and not out.recording_problem else "run verify again")
            raise outputs.OutputError(f"verify {verdict}, but the report could not be written "
                                      f"to {report} ({outputs.save_failed(exc)}); {again}"
                                      ) from None
        err.print(f"wrote the report to {report / 'report.md'} and {report / 'report.html'} "
                  "(one page, the plots inlined)")
    if json_out:
        print_json({
            "tactcal_version": __version__,
            "tool": str(tool),
            "passed": result.passed,
            "pivot_drift_mm": result.pivot_drift_mm,
            "tracking_error_mm": result.tracking_error_mm,
            "tracking_rms_mm": result.tracking["rms_cross_track_mm"],
            "chain_error_mm": result.chain_error_mm,
            "checks": [c.to_dict() for c in result.checks],
            "pivot": result.pivot,
            "tracking": result.tracking,
            "chain": result.chain,
            "truth_error": result.truth,
            "robot_time_s": result.robot_time_s,
            "wall_time_s": wall,
            "ticks": result.ticks,
            "warnings": result.warnings,
            "devices": setup.devices,
            "recording": out.recording,
            "report": str(report) if report is not None else None,
        })
    if not result.passed:
        raise typer.Exit(1)


def _warn_other_world(frame: ToolFrame, seed: int, sim_tool: Path | None) -> None:
    """A frame calibrated in another simulated world belongs to another true tool."""
    sim = frame.provenance.get("simulation") if isinstance(frame.provenance, dict) else None
    if isinstance(sim, dict) and sim_tool is None and sim.get("sim_tool") is None:
        other = sim.get("seed")
        if isinstance(other, int) and other != seed:
            warn(f"this frame was calibrated in the simulated world of --seed {other}; "
                 f"verifying with --seed {seed} tests it on another tool")


def _print_verdict(result: VerificationResult, tool: Path) -> None:
    table = Table(title=f"verify {tool}: {'PASS' if result.passed else 'FAIL'}")
    table.add_column("check")
    table.add_column("value", justify="right")
    table.add_column("limit", justify="right")
    table.add_column("")
    table.add_column("what it measures")
    for c in result.checks:
        table.add_row(c.name, f"{c.value:.3f} {c.unit}", f"{c.limit:.3f} {c.unit}",
                      _verdict(c.passed, "pass"), c.text)
    err.print(table)
    drift = ", ".join(f"{k} {v:.3f}" for k, v in result.pivot.get("drift_mm", {}).items())
    sides = ", ".join(f"{s['error_mm']:.3f}" for s in result.tracking.get("sides", []))
    err.print(f"pivot drift per axis (mm): {drift}")
    err.print(f"tracking error per side (mm): {sides}; cross-track rms "
              f"{result.tracking.get('rms_cross_track_mm', np.nan):.3f} mm")
    err.print(Text.assemble(f"robot moved {result.robot_time_s:.1f} s; verdict: ",
                            _verdict(result.passed, "PASS")))


def _verdict(passed: bool, word: str) -> Text:
    return Text(word, "green" if word == "pass" else "bold green") if passed else \
        Text("FAIL", "bold red")
