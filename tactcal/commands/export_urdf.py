"""``tactcal export-urdf``: a tool-frame YAML as URDF, merged URDF, xacro, ROS 2 command or KRC
tool line."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import typer
import yaml

from tactcal import completion, outputs
from tactcal.atomic import atomic_write, output_file
from tactcal.cli import app
from tactcal.console import plain_console
from tactcal.errors import InputError


@app.command("export-urdf")
def export_urdf(
    tool: Path = typer.Argument(..., metavar="TOOL.yaml",
                                help="Tool-frame YAML written by tactcal calibrate."),
    output: Path | None = typer.Option(
        None, "-o", "--output", metavar="FILE", parser=output_file,
        help="Write here (atomically) instead of printing to stdout ('-': stdout)."),
    force: bool = typer.Option(False, "--force", help="Replace FILE if it exists."),
    robot_urdf: Path | None = typer.Option(
        None, "--robot-urdf", metavar="ARM.urdf",
        help="Write the arm's URDF with the tool appended to its flange link."),
    xacro: bool = typer.Option(False, "--xacro",
                               help="Write a xacro macro with parent and prefix parameters."),
    ros2_static_tf: bool = typer.Option(
        False, "--ros2-static-tf",
        help="Write the ROS 2 static_transform_publisher command instead of URDF."),
    target: str | None = typer.Option(
        None, "--for", metavar="NAME[:ARG]",
        help="Write the frame in a device family's own form instead of URDF (a controller's "
             "tool table line); --for help lists them.", autocompletion=completion.tool_exports),
    launch: bool = typer.Option(
        False, "--launch",
        help="Write a ROS 2 launch file that reads TOOL.yaml when it starts and publishes it "
             "on /tf_static."),
    pad: bool = typer.Option(True, "--pad/--no-pad",
                             help="Add the sensor pad as a box visual and collision."),
    sensor: str = typer.Option("myrmex16", "--sensor-profile", metavar="PROFILE",
                               help="Sensor profile (name or YAML) giving the pad's size.",
                               autocompletion=completion.sensor_profiles),
    pad_thickness_mm: float = typer.Option(4.0, "--pad-thickness-mm",
                                           help="Box thickness behind the sensing surface."),
    child: str | None = typer.Option(
        None, "--child", metavar="NAME",
        help="Tool link name (default: the YAML's child_frame, normally tactile_tool)."),
    parent: str | None = typer.Option(
        None, "--parent", metavar="LINK",
        help="Attach to this link instead of the YAML's parent_frame: your description's name "
             "for the same flange frame."),
    macro: str | None = typer.Option(
        None, "--macro", metavar="NAME",
        help="With --xacro: the macro's name (default CHILD_ and 8 hex digits of the frame, "
             "unique per tool)."),
) -> None:
    """Export a calibrated tool frame as URDF; every URDF is checked by loading it back."""
    from tactcal.profile import load_sensor
    from tactcal.result import (
        toolframe,
        urdf_export,  # Pinocchio is heavy: load it only here
    )

    if target == "help":
        outputs.write_stdout(_targets_help())
        return
    if sum([robot_urdf is not None, xacro, ros2_static_tf, target is not None, launch]) > 1:
        raise InputError("choose at most one of --robot-urdf, --xacro, --ros2-static-tf, "
                         "--for, --launch")
    export_fn = _target(target) if target is not None else None
    if output is not None:
        outputs.check_file(output, force, "-o")  # before any work, so nothing is done for nothing
    frame = toolframe.load(tool)
    if macro is not None and not xacro:
        raise InputError("--macro only applies with --xacro")
    if parent is not None:
        if not toolframe.valid_name(parent):
            raise InputError(f"--parent {parent!r}: not a valid link name "
                             "(letters, digits, underscore; not starting with a digit)")
        frame = dataclasses.replace(frame, parent_frame=parent)

    if launch:
        text = urdf_export.launch_file(tool.resolve())
        summary = f"ROS 2 launch file reading {tool.resolve()}"
    elif export_fn is not None:
        text = export_fn(frame, target.partition(":")[2])
        summary = f"--for {target}"
    elif ros2_static_tf:
        # the file's own quaternion (already checked by load), printed digit for digit
        q = yaml.safe_load(tool.read_text(encoding="utf-8"))["quaternion_xyzw"]
        text = urdf_export.ros2_static_tf_command(frame, child, q) + "\n"
        summary = "ROS 2 static_transform_publisher command"
    else:
        box = None
        if pad:
            if not 0.0 < pad_thickness_mm <= 100.0:
                raise InputError(f"--pad-thickness-mm {pad_thickness_mm:g}: must be in (0, 100]")
            box = urdf_export.PadBox.from_sensor(load_sensor(sensor), pad_thickness_mm / 1000.0)
        kind = "merged" if robot_urdf is not None else "xacro" if xacro else "fragment"
        result = urdf_export.export(frame, kind, robot_urdf=robot_urdf, child=child, pad=box,
                                    macro=macro)
        text = result.text
        summary = (f"{kind} URDF, link {result.child}; checked ({result.how}): "
                   f"largest difference {result.error:.1e}")

    if output is None or outputs.is_stdout(output):
        outputs.write_stdout(text)
    else:
        try:
            atomic_write(output, text, force=force)
        except OSError as exc:
            if isinstance(exc, InputError):
                raise
            raise outputs.OutputError(f"cannot write {output} ({outputs.save_failed(exc)}); "
                                      "nothing was written there") from None
        plain_console().print(f"wrote {output}: {summary}")


def _target(target: str):
    """The family's export function for ``--for NAME[:ARG]``."""
    from tactcal.devices import load_ref
    from tactcal.registry import tool_exports

    name = target.partition(":")[0]
    known = tool_exports()
    if name not in known:
        raise InputError(f"--for {target}: no such export; the installed ones: "
                         f"{', '.join(sorted(known)) or 'none'} (--for help)")
    return load_ref(known[name])


def _targets_help() -> str:
    from tactcal.devices import load_ref
    from tactcal.registry import tool_exports

    lines = []
    for name, ref in sorted(tool_exports().items()):
        doc = (load_ref(ref).__doc__ or "").strip().splitlines()
        lines.append(f"{name}: {doc[0] if doc else ref}")
    return "\n".join(lines) + "\n"
