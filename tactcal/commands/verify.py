"""``tactcal verify``: run checks on the arm that a wrong tool frame cannot pass."""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from tactcal import __version__
from tactcal.cli import app
from tactcal.commands.common import (
    RichReporter,
    Setup,
    err,
    load_profiles,
    open_devices,
    print_json,
    sim_world,
)
from tactcal.errors import InputError
from tactcal.recording import NullRecorder
from tactcal.toolframe import ToolFrame, load
from tactcal.verification import Verification, VerificationResult


def check_frame(frame: ToolFrame, setup: Setup, path: Path) -> None:
    """The frame must hang off this robot's flange, or every check would be meaningless."""
    flange = setup.robot_profile.flange_link
    if frame.parent_frame != flange:
        raise InputError(f"{path}: parent_frame is '{frame.parent_frame}', but robot profile "
                         f"'{setup.robot_profile.name}' has its flange at '{flange}': this frame "
                         "was calibrated for another robot (or edited); pass the right --profile")


def run_verification(frame: ToolFrame, setup: Setup, recorder, reporter) -> VerificationResult:  # noqa: ANN001
    v = Verification(frame, setup.robot, setup.sensor, setup.robot_profile, setup.sensor_profile,
                     setup.procedure, recorder=recorder, reporter=reporter)
    return v.run()


def _replay_urls(replay: Path) -> tuple[str, str]:
    if importlib.util.find_spec("tactcal.drivers.replay") is None:
        raise InputError("--replay: replay support is not installed in this tactcal "
                         "(tactcal.drivers.replay is missing)")
    if not replay.is_file():
        raise InputError(f"--replay: {replay}: no such file")
    url = f"replay://{replay}"
    return url, url


@app.command()
def verify(
    tool: Path = typer.Argument(..., help="Tool-frame YAML to verify (from tactcal calibrate)."),
    sim: bool = typer.Option(False, "--sim", help="Use the built-in simulated robot and sensor."),
    robot: str = typer.Option(None, "--robot", help="Robot URL, e.g. fri://0.0.0.0:49938?krc=ADDR"),
    sensor: str = typer.Option(None, "--sensor", help="Sensor URL, e.g. serial:///dev/ttyACM0"),
    replay: Path = typer.Option(None, "--replay", help="Re-run the checks on a recorded session."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    report: Path = typer.Option(None, "--report", help="Write plots and report.md into DIR."),
    force: bool = typer.Option(False, "--force", help="Write into a non-empty --report DIR."),
    seed: int = typer.Option(0, "--seed", help="Simulation: the same world as calibrate --seed."),
    sim_noise: str = typer.Option("realistic", "--sim-noise", help="none, paper or realistic."),
    sim_tool: Path = typer.Option(None, "--sim-tool", help="Simulation: true tool from a YAML."),
    profile: str = typer.Option("lwr4plus", "--profile", help="Robot profile (name or file)."),
    sensor_profile: str = typer.Option("myrmex16", "--sensor-profile", help="Sensor profile."),
    procedure: str = typer.Option("default", "--procedure", help="Procedure profile."),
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
    if not sim and (sim_tool or sim_noise != "realistic"):
        raise InputError("--sim-tool and --sim-noise only apply with --sim")
    frame = load(tool)
    setup = load_profiles(profile, sensor_profile, procedure, overrides)
    check_frame(frame, setup, tool)
    if report is not None:
        from tactcal.report import check_report_dir

        check_report_dir(report, force)  # before any motion, not after
    if sim:
        setup.world = sim_world(setup, seed, sim_noise, sim_tool)
        robot, sensor = "sim://", "sim://"
        _warn_other_world(frame, seed, sim_tool)
    elif replay is not None:
        robot, sensor = _replay_urls(replay)
    recorder = NullRecorder()
    reporter = RichReporter(err)
    t_wall = time.monotonic()
    try:
        open_devices(setup, robot, sensor)
        result = run_verification(frame, setup, recorder, reporter)
    finally:
        recorder.close()
        setup.close()
    wall = time.monotonic() - t_wall
    truth = setup.world.e_T_s if setup.world is not None else None
    if truth is not None:
        result.add_truth(truth, setup.procedure.verify)
    _print_verdict(result, tool)
    if report is not None:
        from tactcal.report import write_verification_report

        write_verification_report(result, report, truth=truth, force=force)
        err.print(f"wrote the report to {report / 'report.md'}")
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
            err.print(f"[yellow]warning:[/] this frame was calibrated in the simulated world of "
                      f"--seed {other}; verifying with --seed {seed} tests it on another tool")


def _print_verdict(result: VerificationResult, tool: Path) -> None:
    table = Table(title=f"verify {tool}: {'PASS' if result.passed else 'FAIL'}")
    table.add_column("check")
    table.add_column("value", justify="right")
    table.add_column("limit", justify="right")
    table.add_column("")
    table.add_column("what it measures")
    for c in result.checks:
        table.add_row(c.name, f"{c.value:.3f} {c.unit}", f"{c.limit:.3f} {c.unit}",
                      "[green]pass[/]" if c.passed else "[bold red]FAIL[/]", c.text)
    err.print(table)
    drift = ", ".join(f"{k} {v:.3f}" for k, v in result.pivot.get("drift_mm", {}).items())
    sides = ", ".join(f"{s['error_mm']:.3f}" for s in result.tracking.get("sides", []))
    err.print(f"pivot drift per axis (mm): {drift}")
    err.print(f"tracking error per side (mm): {sides}; cross-track rms "
              f"{result.tracking.get('rms_cross_track_mm', np.nan):.3f} mm")
    err.print(f"robot moved {result.robot_time_s:.1f} s; verdict: "
              f"{'[bold green]PASS[/]' if result.passed else '[bold red]FAIL[/]'}")
