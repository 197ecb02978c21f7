"""The sensor half of ``tactcal doctor --sensor URL``: the check's JSON, and its table.

The check itself is :func:`tactcal.health.sensor.check_sensor` (what healthy means is
said there); :func:`sensor_health` gives the ``sensor`` object of doctor's JSON,
:func:`print_sensor_report` prints it for people (Rich, stderr). ``watch_sensor`` (in
``doctor_watch``) shows the live image (``doctor --sensor URL --watch``).
"""

from __future__ import annotations

import math

from rich.console import Console
from rich.table import Table
from rich.text import Text

from tactcal.console import plain_console
from tactcal.health.sensor import check_sensor
from tactcal.registry import DeviceContext, sensor_doctor_rows


def sensor_health(url: str, duration: float, ctx: DeviceContext | None = None) -> dict:
    """Open, stream for ``duration`` s and judge the sensor at ``url``: doctor's ``sensor``
    object (``healthy`` in it). A bad URL raises :class:`~tactcal.errors.InputError`."""
    return check_sensor(url, duration, ctx).as_dict()


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.6g}"
    return "-" if v is None else str(v)


def print_sensor_report(report: dict, console: Console | None = None) -> None:
    """The report for people, on stderr."""
    console = console or plain_console(soft_wrap=False)  # text as it is
    ok = report.get("healthy", False)
    table = Table(title=f"tactile sensor {report.get('url', '')}", show_header=False)
    table.add_column("item", style="bold")
    table.add_column("value")
    # the device as its family shows it (what it describes itself as, its own figures)
    for label, text in sensor_doctor_rows(report.get("url", ""), report.get("stats") or {},
                                          report.get("config") or {}):
        table.add_row(label, text)
    table.add_row("profile", str(report.get("profile")))
    table.add_row("frames", f"{report.get('frames', 0)} in {_fmt(report.get('duration_s'))} s")
    table.add_row("rate", f"{_fmt(report.get('rate_hz'))} Hz device clock, "
                  f"{_fmt(report.get('host_rate_hz'))} Hz host, expected "
                  f"{_fmt(report.get('expected_rate_hz'))} Hz")
    table.add_row("dropped", _fmt(report.get("dropped")))
    errors = report.get("errors") or {}
    table.add_row("errors", ", ".join(f"{k} {v}" for k, v in errors.items() if v) or "none")
    table.add_row("newest frame age", f"max {_fmt(report.get('max_age_s'))} s "
                  f"(limit {_fmt(report.get('max_frame_age_s'))} s)")
    base = report.get("baseline")
    if base:
        table.add_row("baseline", f"mean {base['mean']:.1f}, min {base['min']:.0f}, "
                      f"max {base['max']:.0f}")
    c = report.get("contact") or {}
    if c.get("found"):
        x, y = c["centroid_mm"]
        table.add_row("contact", f"pressure {c['pressure']:.0f} ({c['force_n']:.2f} N), "
                      f"centroid x {x:+.1f} mm, y {y:+.1f} mm, {c['taxels']} taxels")
    else:
        table.add_row("contact", "none")
    console.print(table)
    for w in report.get("warnings", []):
        console.print(Text.assemble(("warning:", "yellow"), " ", w))
    for p in report.get("problems", []):
        console.print(Text.assemble(("problem:", "red"), " ", p))
    console.print(Text("sensor healthy", "bold green") if ok else
                  Text("sensor NOT healthy", "bold red"))
