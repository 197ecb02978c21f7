"""``tactcal doctor``: check the robot link (and the sensor) without moving anything.

Options and printing only: the checks are :mod:`tactcal.health` (the robot part stays in
monitor mode and reports cycle time, state, the link figure, the link statistics, joint angles
and the flange pose, and what the robot's device family adds; the sensor part is
``doctor_sensor``).
"""

from __future__ import annotations

import numpy as np
import typer
from rich.table import Table
from rich.text import Text

from tactcal import completion
from tactcal.cli import app
from tactcal.commands.common import print_json
from tactcal.console import plain_console
from tactcal.errors import InputError
from tactcal.health.robot import check_robot
from tactcal.profile import load_robot, load_sensor
from tactcal.registry import DeviceContext, doctor_rows, sensor_doctor_rows


def robot_health(url: str, duration: float, ctx: DeviceContext) -> dict:
    """The ``robot`` object of doctor's JSON (:func:`tactcal.health.robot.check_robot`)."""
    return check_robot(url, duration, ctx).as_dict()


@app.command()
def doctor(
    robot: str = typer.Option(None, "--robot", help="Robot URL (SCHEME://..., its family's docs)",
                              autocompletion=completion.robot_urls),
    sensor: str = typer.Option(None, "--sensor", help="Sensor URL (SCHEME://..., its family's docs)",
                               autocompletion=completion.sensor_urls),
    duration: float = typer.Option(2.0, "--duration", help="Seconds to watch each device."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    profile: str = typer.Option("lwr4plus", "--robot-profile", "--profile",
                                 help="Robot profile (name or file).",
                                autocompletion=completion.robot_profiles),
    sensor_profile: str = typer.Option("myrmex16", "--sensor-profile", help="Sensor profile.",
                                       autocompletion=completion.sensor_profiles),
    watch: bool = typer.Option(False, "--watch", help="Show the sensor's live image (press "
                               "known taxels to check the map) until Ctrl-C."),
    frames: int = typer.Option(0, "--frames", help="With --watch: stop after this many views "
                               "(0: until Ctrl-C)."),
    weigh: float = typer.Option(None, "--weigh", metavar="KG", help="With --sensor: check the "
                                "profile's newton_per_unit against a weight of this mass put "
                                "on the pad (waits --duration s, at least 30)."),
) -> None:
    """Check the links to the robot and/or the sensor; exit 0 only if they are healthy."""
    if watch:
        if not sensor or robot or json_out or weigh is not None:
            raise InputError("--watch shows one sensor's live image: give --sensor URL, "
                             "without --robot, --json and --weigh")
        if frames < 0:
            raise InputError(f"--frames {frames}: must be 0 (until Ctrl-C) or more")
        from tactcal.commands.doctor_watch import watch_sensor  # another module's view

        watch_sensor(sensor, DeviceContext(load_robot(profile), load_sensor(sensor_profile)),
                     frames)
        return
    if not robot and not sensor:
        raise InputError("give --robot URL and/or --sensor URL")
    if not 0.0 < duration <= 3600.0:
        raise InputError(f"--duration {duration:g}: must be in (0, 3600] s")
    ctx = DeviceContext(load_robot(profile), load_sensor(sensor_profile))
    if weigh is not None:
        from tactcal.health.force_scale import weight_limits  # another module's check

        lo, hi = weight_limits(ctx.sensor_profile)
        if not sensor:
            raise InputError("--weigh checks one sensor's force scale: give --sensor URL")
        if not lo <= weigh <= hi:
            raise InputError(f"--weigh {weigh:g}: the weight must be {lo:.3g}..{hi:.3g} kg (a "
                             "contact the pad sees, at most the largest contact force)")
    report: dict = {}
    if robot:
        report["robot"] = robot_health(robot, duration, ctx)
    if sensor:
        from tactcal.commands.doctor_sensor import sensor_health  # another module's check

        report["sensor"] = sensor_health(sensor, duration, ctx)
        if weigh is not None and report["sensor"].get("healthy"):
            from tactcal.health.force_scale import weigh_url  # another module's check

            tell = (lambda text: None) if json_out else (
                lambda text: plain_console().print(text))
            report["force_scale"] = weigh_url(sensor, ctx, weigh, max(duration, 30.0),
                                              tell).as_dict()
    healthy = all(bool(part.get("healthy")) for part in report.values())
    report = {"healthy": healthy, **report}
    if json_out:
        print_json(report)
    else:
        _print(report)
    if not healthy:
        raise typer.Exit(code=1)


def _print(report: dict) -> None:
    # messages on stderr, --json on stdout; text as it is (a URL or hint may hold brackets)
    out = plain_console(soft_wrap=False)
    r = report.get("robot")
    if r is not None:
        t = Table(title=f"robot {r['url']}", show_header=False)
        s = r.get("stats", {})
        t.add_row("state", str(r.get("state")))
        t.add_row("link", f"{r.get('link', 0.0):.2f}" + (f" ({r['link_reason']})"
                                                         if r.get("link_reason") else ""))
        t.add_row("cycle", f"{r['cycle_s'] * 1000:.3f} ms")
        t.add_row("packets", str(r["packets"]))
        for key, label in (("dropped", "dropped"), ("late_answers", "late answers"),
                           ("skipped", "skipped")):
            if key in s:
                t.add_row(label, f"{s[key]:.4g}" if isinstance(s[key], float) else str(s[key]))
        if "answer_latency_s" in s:
            lat = s["answer_latency_s"]
            t.add_row("our answer time", f"median {lat['median'] * 1e3:.3f} ms, p99 "
                      f"{lat['p99'] * 1e3:.3f} ms, max {lat['max'] * 1e3:.3f} ms")
        if "q_deg" in r:
            t.add_row("power", "on" if r["power_on"] else "off")
            t.add_row("joints deg", " ".join(f"{v:.2f}" for v in r["q_deg"]))
            T = np.array(r["flange_pose"])
            t.add_row("flange xyz m", " ".join(f"{v:.4f}" for v in T[:3, 3]))
        for label, text in doctor_rows(r["url"], s):  # the robot family's own rows
            t.add_row(label, text)
        for p in r["problems"]:
            t.add_row(Text("problem", "red"), p)
        for w in r.get("warnings", []):
            t.add_row(Text("warning", "yellow"), w)
        out.print(t)
    sensor = report.get("sensor")
    if sensor is not None:
        t = Table(title="sensor", show_header=False)
        for k, v in sensor.items():
            if not isinstance(v, dict | list):
                t.add_row(str(k), str(v))
        # the sensor family's own rows (the device as it describes itself, its figures)
        for label, text in sensor_doctor_rows(sensor.get("url", ""), sensor.get("stats") or {},
                                              sensor.get("config") or {}):
            t.add_row(label, text)
        for p in sensor.get("problems", []):  # why it is not healthy (e.g. the port in use)
            t.add_row(Text("problem", "red"), p)
        out.print(t)
    scale = report.get("force_scale")
    if scale is not None:
        if scale["measured_n"] is not None:
            out.print(Text(f"force scale: the {scale['weight_kg']:g} kg weight "
                           f"({scale['expected_n']:.2f} N) reads {scale['measured_n']:.2f} N"))
        for p in scale["problems"]:
            out.print(Text.assemble(Text("problem:", "red"), f" {p}"))
    verdict = Text("healthy", "green") if report["healthy"] else Text("not healthy", "red")
    out.print(Text.assemble("link: ", verdict))
