"""``tactcal doctor --sensor URL --watch``: the live, baseline-subtracted taxel image.

For bring-up: press known taxels and see them at their place. The image is
drawn as seen from outside the pad, in the sensor frame (docs/architecture.md): +x to
the right (column 0 on the left), +y up (row 0 at the bottom), z towards the
viewer. Each cell shows the taxel's load above its baseline (how far a press moved its
reading, whichever way the profile's ``reading`` says it goes: a press lights up); the taxel
nearest the contact centroid (paper Eq. 1) is marked. On a terminal the view
updates in place until Ctrl-C; elsewhere (a log, a test) every view is
printed in turn. ``frames`` bounds the number of views.
"""

from __future__ import annotations

import time

import numpy as np
from rich.console import Console, Group
from rich.live import Live
from rich.text import Text

from tactcal.console import stderr_console
from tactcal.devices import sensor_stats
from tactcal.health.sensor import sensor_context
from tactcal.perception.tactile import Contact, FeatureExtractor
from tactcal.profile import SensorProfile
from tactcal.registry import DeviceContext, open_sensor, sensor_doctor_rows

REFRESH_S = 0.1
_CELL = 5  # characters per taxel: a reading up to 4095 and a gap


def nearest_taxel(profile: SensorProfile, contact: Contact) -> tuple[int, int] | None:
    """(row, column) of the taxel centre nearest the centroid, None without a contact."""
    if not contact.found:
        return None
    col = round(contact.x / profile.pitch_m + (profile.cols - 1) / 2.0)
    row = round(contact.y / profile.pitch_m + (profile.rows - 1) / 2.0)
    return int(np.clip(row, 0, profile.rows - 1)), int(np.clip(col, 0, profile.cols - 1))


def render_image(pressure: np.ndarray, contact: Contact, profile: SensorProfile,
                 title: str = "") -> Group:
    """The image as Rich text: rows top (last row) to bottom (row 0), column indices below."""
    img = np.asarray(pressure, dtype=np.float64)
    scale = max(float(img.max()), profile.contact_threshold)
    mark = nearest_taxel(profile, contact)
    lines = [Text(title or "taxel load above baseline, seen from outside the pad "
                  "(+x right, +y up)", style="bold")]
    for row in range(profile.rows - 1, -1, -1):
        line = Text(f"row {row:2d} ")
        for col in range(profile.cols):
            v = img[row, col]
            shade = 232 + int(round(23 * min(v / scale, 1.0)))  # grey ramp 232..255
            fg = "black" if shade > 245 else "white"
            style = f"{fg} on color({shade})"
            if mark == (row, col):
                style = "bold white on red"
            line.append(f"{v:{_CELL - 1}.0f} ", style=style)
        lines.append(line)
    cols = Text("col    ")
    for col in range(profile.cols):
        cols.append(f"{col:{_CELL - 1}d} ")
    lines.append(cols)
    if mark is None:
        lines.append(Text("contact: none (peak "
                          f"{img.max():.0f}, threshold {profile.contact_threshold:g})"))
    else:
        lines.append(Text(
            f"contact: centroid x {contact.x * 1e3:+.1f} mm, y {contact.y * 1e3:+.1f} mm, "
            f"nearest taxel row {mark[0]}, column {mark[1]} (marked), {contact.force_n:.2f} N, "
            f"{contact.n_taxels} taxels"))
    return Group(*lines)


def watch_sensor(url: str, ctx: DeviceContext | None = None, frames: int = 0,
                 console: Console | None = None) -> int:
    """Show the live image until Ctrl-C, or for ``frames`` views (0: no bound); returns views shown.

    Device faults (no reply, a lost port, a stale stream) raise as the driver raises them.
    """
    ctx = sensor_context(url, ctx)
    profile = ctx.sensor_profile
    console = console or stderr_console()  # messages on stderr
    extractor = FeatureExtractor(profile)
    sensor = open_sensor(url, ctx)
    shown = 0
    sensor.open()
    try:
        with Live(console=console, auto_refresh=False, transient=False) as live:
            while frames <= 0 or shown < frames:
                frame = sensor.latest()
                if frame is None:
                    time.sleep(REFRESH_S / 10)
                    continue
                stats = sensor_stats(sensor)
                own = "".join(f", {label} {text}"
                              for label, text in sensor_doctor_rows(url, stats, {}))
                title = (f"frame {frame.seq}, {stats.get('rate_hz', 0.0):.0f} Hz{own}; seen "
                         "from outside the pad, +x right, +y up")
                view = render_image(frame.pressure, extractor(frame.pressure), profile, title)
                if console.is_terminal:
                    live.update(view, refresh=True)
                else:
                    console.print(view)
                shown += 1
                if frames <= 0 or shown < frames:
                    time.sleep(REFRESH_S)
    except KeyboardInterrupt:
        pass  # the operator is done looking
    finally:
        sensor.close()
    return shown
