"""``tactcal bench parser``: how fast the sensor's hot path runs on this machine.

A recorded-style byte stream of 16 x 16 frames (a pressed blob with noise,
encoded exactly as the module sends it) is cut into reads of a few sizes and
pushed through the driver's own read path (:meth:`AgniSensor.feed_bytes`:
resynchronising parser, checks, word decoding, taxel map, baseline,
statistics, frame objects). The contact features (paper Eq. 1) are timed on
every decoded frame. Rates are given as multiples of the module's 1.9 kHz.
"""

from __future__ import annotations

import json
import time

import numpy as np
import typer
from rich.table import Table

from tactcal.cli import bench_app
from tactcal.console import plain_console
from tactcal.errors import InputError
from tactcal.perception.tactile import FeatureExtractor, load_from_reading, pressure_of
from tactcal.profile import load_sensor

SENSOR_RATE_HZ = 1900.0
GOAL_MULTIPLE = 25.0
err = plain_console(soft_wrap=False)


def make_stream(profile, n_frames: int, seed: int = 0,
                others: int = 0) -> tuple[bytes, np.ndarray, np.ndarray]:
    """Bytes of ``n_frames`` data frames at 1.9 kHz, the images they carry, the unloaded image.

    ``others``: as many more 16 x 16 boards (DIDs 2, 3, ...) on the same device, each sending
    a frame after every one of the module's (start-all streams every sensor): the driver
    parses and drops them."""
    from . import protocol as P
    from .emulator import StillPattern
    from .module16 import Module16Codec

    codec = Module16Codec(profile)
    pattern = StillPattern(profile, contact_mm=(3.0, -2.0), noise=3.0, seed=seed)
    distinct = min(n_frames, 256)
    images = np.stack([pattern.taxel_raw() for _ in range(distinct)])
    other = codec.encode(pattern.unloaded)
    frames = [P.data_frame(1, round(i * 1e6 / SENSOR_RATE_HZ), codec.encode(images[i % distinct]))
              + b"".join(P.data_frame(2 + k, round(i * 1e6 / SENSOR_RATE_HZ), other)
                         for k in range(others)) for i in range(n_frames)]
    return b"".join(frames), images, pattern.unloaded


def _driver(profile, others: int = 0):
    from . import protocol as P
    from .driver import AgniSensor
    from .module16 import DATA_LENGTH

    drv = AgniSensor("loop://", profile.model_copy(update={"baseline_frames": 1}))
    drv.configuration = P.Configuration(1, 1, tuple(
        P.SensorDescription(1 + k, 0x0200, DATA_LENGTH) for k in range(1 + others)))
    drv.attach(drv.configuration.sensors[0])
    return drv


def bench_parse(profile, stream: bytes, chunk: int, repeat: int = 3, others: int = 0) -> dict:
    """Best of ``repeat`` passes of the whole stream through the driver's read path."""
    best = float("inf")
    frames = 0
    for _ in range(repeat):
        drv = _driver(profile, others)
        pieces = [stream[i:i + chunk] for i in range(0, len(stream), chunk)]
        t0 = time.perf_counter()
        for piece in pieces:
            drv.feed_bytes(piece, t0)
        best = min(best, time.perf_counter() - t0)
        s = drv.stats()
        frames = s["parsed_frames"]
        if s["errors_total"] or s["dropped"]:
            raise RuntimeError(f"benchmark stream decoded with errors: {s['errors']}")
    return {"chunk_bytes": chunk, "frames": frames, "seconds": best, "fps": frames / best,
            "multiple": frames / best / SENSOR_RATE_HZ}


def bench_features(profile, images: np.ndarray, unloaded: np.ndarray, n: int,
                   repeat: int = 3) -> dict:
    extractor = FeatureExtractor(profile)
    base = load_from_reading(unloaded, profile)
    pressures = [pressure_of(img, base, profile) for img in images]
    found = sum(extractor(p).found for p in pressures)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for i in range(n):
            extractor(pressures[i % len(pressures)])
        best = min(best, time.perf_counter() - t0)
    return {"frames": n, "seconds": best, "fps": n / best, "multiple": n / best / SENSOR_RATE_HZ,
            "contact_fraction": found / len(pressures)}


@bench_app.command("parser")
def bench_parser(
    frames: int = typer.Option(20000, help="frames in the benchmark stream"),
    chunk: list[int] = typer.Option([520, 1040, 4096, 65536], help="read sizes in bytes "
                                    "(repeatable); a frame is 520 bytes"),
    sensor: str = typer.Option("myrmex16", help="sensor profile"),
    other_sensors: int = typer.Option(0, help="more 16 x 16 boards on the device, each sending "
                                      "a frame after each of the module's (parsed, dropped)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Frames per second of the parser (+ decoding) and of the contact features."""
    if frames < 100:
        raise InputError("--frames must be at least 100")
    if any(c < 1 for c in chunk):
        raise InputError("--chunk must be >= 1 byte")
    if not 0 <= other_sensors <= 8:
        raise InputError("--other-sensors must be 0..8")
    profile = load_sensor(sensor)
    stream, images, unloaded = make_stream(profile, frames, others=other_sensors)
    parse = [bench_parse(profile, stream, c, others=other_sensors) for c in chunk]
    feats = bench_features(profile, images, unloaded, frames)
    combined = []
    for p in parse:
        fps = 1.0 / (1.0 / p["fps"] + 1.0 / feats["fps"])
        combined.append({"chunk_bytes": p["chunk_bytes"], "fps": fps,
                         "multiple": fps / SENSOR_RATE_HZ})
    worst = min(c["multiple"] for c in combined)
    parser_worst = min(p["multiple"] for p in parse)
    result = {"sensor_rate_hz": SENSOR_RATE_HZ, "goal_multiple": GOAL_MULTIPLE,
              "parser": parse, "features": feats, "parser_and_features": combined,
              "worst_multiple": worst, "meets_goal": worst >= GOAL_MULTIPLE,
              "parser_worst_multiple": parser_worst,
              "parser_meets_goal": parser_worst >= GOAL_MULTIPLE}
    result["other_sensors"] = other_sensors
    table = Table(title=f"sensor hot path, {frames} frames of 16 x 16 "
                  + (f"(and {other_sensors} other board(s) dropped) " if other_sensors else "")
                  + f"(x = multiple of {SENSOR_RATE_HZ:.0f} Hz)")
    for col in ("stage", "read size", "frames/s", "x 1.9 kHz"):
        table.add_column(col, justify="right" if col != "stage" else "left")
    for p in parse:
        table.add_row("parser + decode", f"{p['chunk_bytes']} B", f"{p['fps']:,.0f}",
                      f"{p['multiple']:.1f}")
    table.add_row("features (Eq. 1)", "-", f"{feats['fps']:,.0f}", f"{feats['multiple']:.1f}")
    for c in combined:
        table.add_row("both", f"{c['chunk_bytes']} B", f"{c['fps']:,.0f}", f"{c['multiple']:.1f}")
    err.print(table)
    for label, value, ok in (("parser alone", parser_worst, result["parser_meets_goal"]),
                             ("parser and features", worst, result["meets_goal"])):
        err.print(f"{label}, worst case {value:.1f} x: {'meets' if ok else 'misses'} the goal "
                  f"of {GOAL_MULTIPLE:.0f} x")
    if json_out:
        print(json.dumps(result, indent=2))
