"""``tactcal track-edge``: trace an unknown edge by touch through the calibrated chain."""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np
import typer

from tactcal import __version__, completion, outputs
from tactcal.atomic import atomic_write, output_file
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
    OPT_SIM_TOOL,
    RichReporter,
    Setup,
    check_noise,
    check_seed,
    close_run,
    err,
    load_profiles,
    open_devices,
    open_recorded_run,
    print_json,
    session_path,
)
from tactcal.commands.verify import _warn_other_world, require_flange_parent
from tactcal.errors import InputError
from tactcal.recording import NullRecorder
from tactcal.result.toolframe import ToolFrame, load
from tactcal.run.api import command_line, open_recording
from tactcal.run.tracking import EdgeTracking, TrackResult

CSV_HEADER = "t_s,x_m,y_m,z_m,pad_x_m,pad_y_m,line_angle_rad,force_n"


def _edge_world(setup: Setup, seed: int, noise: str, sim_tool: Path | None, shape: str | None):
    from tactcal.sim.edge import EdgeWorld

    check_seed(seed)
    check_noise(noise)
    true_tool = load(sim_tool).T if sim_tool is not None else None
    try:
        return EdgeWorld(setup.robot_profile, setup.sensor_profile, seed=seed, noise=noise,
                         true_tool=true_tool, tip=setup.procedure.object, shape=shape,
                         along=setup.procedure.edge.pad_axis)
    except ValueError as exc:
        raise InputError(f"--sim-noise {noise}: {exc}") from None


def _replay_source(replay: Path, frame: ToolFrame) -> tuple[str, object]:
    """The replay URL of a recorded track-edge session and its true edge (simulation)."""
    from tactcal.sim.edge import edge_from_summary

    session = open_recorded_run(replay, "track-edge", frame, verb="was tracked")
    truth = session.truth()
    edge = truth[0].get("edge") if truth else None
    return f"replay://{replay}", (edge_from_summary(edge) if isinstance(edge, dict) else None)


def _csv(result: TrackResult) -> str:
    buf = io.StringIO()
    np.savetxt(buf, result.samples, delimiter=",", fmt="%.9g", header=CSV_HEADER, comments="")
    return buf.getvalue()


def _png(result: TrackResult, edge, pad_m: tuple[float, float]) -> bytes:
    from matplotlib.figure import Figure

    from tactcal.result.report import _pad
    from tactcal.result.report import _png as png_bytes

    fig = Figure(figsize=(14, 4.8))
    ax, ax_err, ax_pad = (fig.add_subplot(1, 3, i) for i in (1, 2, 3))
    pts = result.points_m
    if len(pts) >= 2:
        # the trace's own plane: its centroid and two main directions
        c = pts.mean(axis=0)
        _, _, Vt = np.linalg.svd(pts - c)
        uv = (pts - c) @ Vt[:2].T * 1000
        ax.plot(uv[:, 0], uv[:, 1], ".", ms=3, label="traced (chain: FK + e_T_s)")
        if edge is not None:
            e = (edge.points - c) @ Vt[:2].T * 1000
            near = (e[:, 0] > uv[:, 0].min() - 10) & (e[:, 0] < uv[:, 0].max() + 10)
            ax.plot(e[near, 0], e[near, 1], "k--", lw=1, label="true edge (simulation)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best", fontsize=8)
        s_mm = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        if result.point_error_mm is not None:
            ax_err.plot(s_mm * 1000, result.point_error_mm, lw=1)
            ax_err.axhline(result.params.max_rms_mm, color="red", ls=":", label="rms limit")
            ax_err.set_ylabel("distance from the true edge (mm)")
            ax_err.legend(loc="best", fontsize=8)
        else:  # on the robot: how the edge turned under the pad
            S = result.samples
            ax_err.plot(S[:, 0] - S[0, 0], np.degrees(S[:, 6]), lw=1)
            ax_err.set_ylabel("line angle on the pad (deg)")
        ax_err.set_xlabel("path (mm)" if result.point_error_mm is not None else "t (s)")
        ax_err.grid(True, alpha=0.3)
    rms = result.edge_rms_error_mm
    ax.set_title(f"edge in the world: {result.traced_length_m * 1000:.0f} mm traced"
                 + (f", {rms:.3f} mm rms" if rms is not None else ""), fontsize=10)
    ax.set_xlabel("along the trace (mm)")
    ax.set_ylabel("across (mm)")
    ax.grid(True, alpha=0.3)
    _pad(ax_pad, (pad_m[0] * 1000, pad_m[1] * 1000))
    S = result.samples
    if len(S):
        sc = ax_pad.scatter(S[:, 4] * 1000, S[:, 5] * 1000, c=S[:, 0] - S[0, 0], s=4, cmap="viridis")
        fig.colorbar(sc, ax=ax_pad, label="t (s)")
    ax_pad.set_title("the edge under the pad's centre (sensor frame)", fontsize=10)
    fig.tight_layout()
    return png_bytes(fig)


@app.command("track-edge")
def track_edge(
    tool: Path = typer.Argument(..., help="Tool-frame YAML (from tactcal calibrate)."),
    sim: bool = OPT_SIM,
    robot: str = OPT_ROBOT,
    sensor: str = OPT_SENSOR,
    replay: Path = typer.Option(None, "--replay", help="Re-run on a recorded track-edge session."),
    output: Path = typer.Option(Path("edge_trace.csv"), "-o", "--output", parser=output_file,
                                help="The traced points (CSV); the PNG goes beside it."),
    png: Path = typer.Option(None, "--png", parser=output_file,
                             help="The plot (default: the CSV's name with .png)."),
    json_out: bool = OPT_JSON_OUT,
    record: Path = OPT_RECORD_RUN,
    force: bool = typer.Option(False, "--force", help="Replace the CSV and the PNG."),
    force_record: bool = OPT_FORCE_RECORD,
    seed: int = typer.Option(None, "--seed", help="Simulation: the world of calibrate --seed "
                             "(default 0), and an edge drawn for it."),
    sim_noise: str = typer.Option("realistic", "--sim-noise", help="none, paper or realistic "
                                  "(the harsh effects are a point tip's).",
                                  autocompletion=completion.noise_models),
    sim_tool: Path = OPT_SIM_TOOL,
    sim_edge: str = typer.Option(None, "--sim-edge", help="Simulation: straight, arc or s-curve "
                                 "(default: drawn per seed)."),
    profile: str = OPT_PROFILE,
    sensor_profile: str = OPT_SENSOR_PROFILE,
    procedure: str = OPT_PROCEDURE,
    overrides: list[str] = typer.Option([], "--set", help="Procedure override KEY=VALUE, "
                                        "e.g. --set edge.length_m=0.1 (repeatable)."),
) -> None:
    """Trace an edge by touch with a calibrated tool frame (the paper's demonstration).

    Exit 0 when at least edge.min_length_m was traced (and in simulation within
    edge.max_rms_mm of the true edge), 1 when not, 2 bad input, 3 a safe stop.
    """
    sources = sum([sim, bool(robot or sensor), replay is not None])
    if sources != 1:
        raise InputError("give one of --sim, --robot URL --sensor URL, or --replay FILE")
    if (robot or sensor) and not (robot and sensor):
        raise InputError("give both --robot URL and --sensor URL")
    if not sim and (sim_tool or sim_noise != "realistic" or seed is not None or sim_edge):
        raise InputError("--seed, --sim-tool, --sim-noise and --sim-edge only apply with --sim")
    from tactcal.sim.edge import EDGE_SHAPES

    if sim_edge is not None and sim_edge not in EDGE_SHAPES:
        raise InputError(f"--sim-edge {sim_edge}: choose one of {', '.join(EDGE_SHAPES)}")
    seed = 0 if seed is None else seed
    if force_record and record is None:
        raise InputError("--force-record replaces the --record FILE: give --record FILE")
    frame = load(tool)
    setup = load_profiles(profile, sensor_profile, procedure, overrides)
    require_flange_parent(frame, setup, tool)
    png = png if png is not None else output.with_suffix(".png")
    if png == output:
        raise InputError(f"--png {png}: the same file as -o; give the plot another name")
    # every output is checked before any file is made or anything moves
    outputs.check_file(output, force, "-o")
    outputs.check_file(png, force, "--png")
    rec_path = None  # a replay records nothing unless asked to
    if replay is None or record is not None:
        rec_path = session_path(record, "track-edge")
        outputs.check_recording(rec_path, force_record, "track-edge",
                                setup.robot_profile.cycle_s)
    edge = None
    if sim:
        setup.world = _edge_world(setup, seed, sim_noise, sim_tool, sim_edge)
        setup.simulation = {"seed": seed, "noise": sim_noise,
                            "sim_tool": str(sim_tool) if sim_tool else None}
        robot, sensor = "sim://", "sim://"
        edge = setup.world.edge
        _warn_other_world(frame, seed, sim_tool)
    elif replay is not None:
        robot, edge = _replay_source(replay, frame)
        sensor = robot
    try:
        open_devices(setup, robot, sensor)  # the drivers parse their URLs; nothing moves yet
        recorder = _recorder(rec_path, force_record, frame, setup)
    except BaseException:
        setup.close()
        raise
    t_wall = time.monotonic()
    try:
        result = EdgeTracking(frame, setup.robot, setup.sensor, setup.robot_profile,
                              setup.sensor_profile, setup.procedure, recorder=recorder,
                              reporter=RichReporter(err)).run()
    finally:
        close_run(setup, recorder)
    wall = time.monotonic() - t_wall
    if edge is not None:  # the truth enters here only: the distance of the chain's points
        result.add_truth(edge.distance)
    atomic_write(output, _csv(result), force=force)
    atomic_write(png, _png(result, edge, setup.sensor_profile.size_m), force=force)
    verdict = "PASS" if result.passed else "FAIL"
    rms = ("" if result.edge_rms_error_mm is None
           else f", {result.edge_rms_error_mm:.3f} mm rms from the true edge (simulation)")
    err.print(f"traced {result.traced_length_m * 1000:.1f} mm of edge ({result.ended or 'stopped'})"
              f"{rms}; max force {result.max_force_n:.2f} N; wrote {output} and {png}; {verdict}")
    if json_out:
        print_json({
            "tactcal_version": __version__,
            "tool": str(tool),
            "passed": result.passed,
            "traced_length_m": result.traced_length_m,
            "edge_rms_error_mm": result.edge_rms_error_mm,
            "edge_max_error_mm": result.edge_max_error_mm,
            "max_force_n": result.max_force_n,
            "ended": result.ended,
            "turn_rad": result.turn_rad,
            "points": len(result.points_m),
            "edge": edge.summary() if edge is not None else None,
            "robot_time_s": result.robot_time_s,
            "wall_time_s": wall,
            "ticks": result.ticks,
            "warnings": result.warnings,
            "devices": setup.devices,
            "csv": str(output),
            "png": str(png),
            "recording": recorder.path,
        })
    if not result.passed:
        raise typer.Exit(1)


def _recorder(path: Path | None, force_record: bool, frame: ToolFrame, setup: Setup):
    """The session recording (what ``track-edge --replay`` reads back), as calibrate's with the
    frame in use on /tf_static and /robot_description; none when replaying."""
    if path is None:
        return NullRecorder()
    return open_recording(path, force_record, setup, command_line(),
                          {"tool_frame": frame.to_dict()}, tool=frame)
