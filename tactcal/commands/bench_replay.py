"""``tactcal bench replay``: how fast a recording is read back, and how big it is.

Measures reading every tick plus contact-feature extraction (Eq. 1) on each
distinct tactile frame, as a multiple of the recorded duration, and the file
size per recorded minute. ``bench_replay(path, reestimate)`` also times a
re-estimation callable (the estimator re-run) over the opened session.
Without a FILE it writes a synthetic recording first (a 7-joint arm at the
FRI rate with a contact blob moving on the pad) and also reports what the
recorder's ``tick()`` call costs the control loop.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import typer

from tactcal.cli import bench_app
from tactcal.devices import ControlMode, RobotState, TactileFrame
from tactcal.errors import InputError
from tactcal.perception.tactile import FeatureExtractor
from tactcal.profile import SensorProfile, load_sensor, validate_profile
from tactcal.recording import McapRecorder, Session, SessionEvent, open_session


def _say(text: str) -> None:
    """Human-readable lines go to stderr (stdout is for what a script reads)."""
    typer.echo(text, err=True)


def write_synthetic_session(path: Path, seconds: float = 60.0, rate_hz: float = 250.0,
                            seed: int = 0, force: bool = False) -> dict:
    """A recording with plausible streams (no physics); returns tick() call timings in s."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds * rate_hz))
    dt = 1.0 / rate_hz
    names = [f"lwr_arm_{i}_joint" for i in range(7)]
    rec = McapRecorder(path, force=force, joint_names=names)
    rec.metadata({"command": "synthetic", "seed": seed, "cycle_s": dt,
                  "robot": {"joints": names, "cycle_s": dt}})
    yy, xx = np.mgrid[0:16, 0:16]
    baseline = 400.0
    q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
    calls = np.empty(n)
    phases = ["teach-in", "EP1", "EP3", "EP2"]
    for k in range(n):
        t = k * dt
        phase = phases[min(int(4 * k / n), 3)]
        if k == 0 or phases[min(int(4 * (k - 1) / n), 3)] != phase:
            rec.event(t, "phase_start", phase)
        cx, cy = 7.5 + 4 * np.sin(0.7 * t), 7.5 + 4 * np.cos(0.5 * t)
        blob = 900.0 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / 3.0)
        load = np.clip(baseline + blob + rng.normal(0, 3, (16, 16)), 0, 4095).astype(np.uint16)
        raw = (4095 - load).astype(np.uint16)  # the module reads falling: a press lowers it
        frame = TactileFrame(t - 0.0013, t * 1.00002, k, raw,
                             np.clip(load.astype(np.float32) - np.float32(baseline), 0, None))
        q = q0 + 0.2 * np.sin(0.1 * t + np.arange(7)) + rng.normal(0, 1e-5, 7)
        state = RobotState(t, 1000.0 + t, q, q + 1e-4, ControlMode.POSITION, 1.0, True, "")
        start = time.perf_counter()
        rec.tick(state, frame, q + 2e-4, phase)
        calls[k] = time.perf_counter() - start
    rec.event(n * dt, "result", "synthetic run ends")
    rec.close()
    return {"tick_call_p50_s": float(np.percentile(calls, 50)),
            "tick_call_p99_s": float(np.percentile(calls, 99)),
            "tick_call_max_s": float(calls.max())}


def _sensor_profile(session: Session, fallback: str) -> SensorProfile:
    meta = session.metadata.get("sensor")
    if isinstance(meta, dict):
        try:
            return validate_profile("sensor", meta)
        except ValueError:
            pass
    return load_sensor(fallback)


def bench_replay(path: Path, reestimate: Callable[[Session], Any] | None = None,
                 sensor: str = "myrmex16") -> dict:
    """Time open + tick iteration + features (and ``reestimate(session)`` if given)."""
    t0 = time.perf_counter()
    session = open_session(path, partial_hint=_WHOLE)
    t_open = time.perf_counter() - t0
    fx = FeatureExtractor(_sensor_profile(session, sensor))
    t1 = time.perf_counter()
    n_ticks = sum(1 for _ in session.ticks())
    t_read = time.perf_counter() - t1
    last_seq, n_frames = None, 0
    t2 = time.perf_counter()
    for _state, frame, _q_cmd, _phase in session.ticks():
        if frame is not None and frame.seq != last_seq:
            last_seq = frame.seq
            fx(frame.pressure)
            n_frames += 1
    t_features = time.perf_counter() - t2 - t_read
    recorded = session.duration_s
    out: dict[str, Any] = {
        "file": str(path), "recorded_s": recorded, "ticks": n_ticks, "frames": n_frames,
        "size_bytes": session.size_bytes,
        "size_mb_per_min": session.size_bytes / 1e6 / (recorded / 60.0) if recorded else 0.0,
        "open_s": t_open, "read_s": t_read, "features_s": t_features,
        "x_realtime_read": recorded / (t_open + t_read),
        "x_realtime_read_features": recorded / (t_open + t_read + t_features),
    }
    if reestimate is not None:
        t2 = time.perf_counter()
        reestimate(session)
        out["reestimate_s"] = time.perf_counter() - t2
        total = t_open + t_read + t_features + out["reestimate_s"]
        out["x_realtime_total"] = recorded / total if total else 0.0
    return out


def bench_mcap_reader(path: Path) -> dict:
    """The alternative to tactcal's own walk (``tactcal.recording.walk``): the same ticks and
    frames through the ``mcap`` package's reader (CRCs checked, in file order as the walk
    reads; no sequence checks) and tactcal's decoders, against ``open_session`` (every check)
    with ``samples()`` (what re-estimation reads) and with ``ticks()`` (every field decoded)."""
    from mcap.reader import make_reader

    from tactcal.recording.channels import TOPIC_FRAME, TOPIC_TICK
    from tactcal.recording.reader import decode_frame, decode_tick

    t0 = time.perf_counter()
    n_ours = sum(not isinstance(x, SessionEvent) for x in open_session(path, partial_hint=_WHOLE).samples())
    ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    sum(1 for _ in open_session(path, partial_hint=_WHOLE).ticks())
    ours_full = time.perf_counter() - t0
    t0 = time.perf_counter()
    n_theirs = 0
    with open(path, "rb") as fh:
        for _, channel, message in make_reader(fh, validate_crcs=True).iter_messages(
                topics=[TOPIC_TICK, TOPIC_FRAME], log_time_order=False):
            if channel.topic == TOPIC_TICK:
                decode_tick(message.data)
                n_theirs += 1
            else:
                decode_frame(message.data)
    theirs = time.perf_counter() - t0
    return {"walk_s": ours, "walk_ticks_s": ours_full, "mcap_reader_s": theirs,
            "ticks": n_ours, "mcap_ticks": n_theirs}


def bench_reestimation(path: Path) -> dict:
    """Time ``calibrate --replay``'s work end to end on a recorded calibration."""
    from tactcal.profile import load_procedure, load_robot
    from tactcal.run.reestimate import reestimate

    meta = open_session(path, partial_hint=_WHOLE).metadata

    def name(kind: str) -> str:
        entry = meta.get(kind)
        if not (isinstance(entry, dict) and isinstance(entry.get("name"), str)):
            raise InputError(f"{path}: the recording names no {kind} profile")
        return entry["name"]

    rp, sp, pp = load_robot(name("robot")), load_sensor(name("sensor")), load_procedure(
        name("procedure"))
    runs = []
    for _ in range(2):  # the first also loads (or, once per install, compiles) the kernels
        t0 = time.perf_counter()
        _, _, info = reestimate(path, rp, sp, pp, gate=False)  # timing, not a verdict
        runs.append(time.perf_counter() - t0)
    dt = runs[1]
    recorded = open_session(path, partial_hint=_WHOLE).duration_s
    return {"reestimate_s": dt, "first_reestimate_s": runs[0], "recorded_s": recorded,
            "x_realtime": recorded / dt, "ticks": info["ticks"]}


# bench replay times whole recordings: it has no --partial to offer
_WHOLE = ("bench replay times whole recordings only (`tactcal calibrate --replay FILE "
          "--partial` re-solves the readable part)")


@bench_app.command("replay")
def replay_command(
    file: Path = typer.Argument(None, help="A recording; without one a synthetic one is made"),
    seconds: float = typer.Option(60.0, min=1.0, help="Length of the synthetic recording"),
    rate_hz: float = typer.Option(250.0, min=1.0, help="Tick rate of the synthetic recording"),
    sensor: str = typer.Option("myrmex16", help="Sensor profile if the file names none"),
) -> None:
    """Replay speed (multiple of real time) and recording size per minute."""
    if file is None and not 1.0 <= seconds <= 3600.0:  # 'not' also catches nan
        raise InputError(f"--seconds {seconds:g}: the synthetic recording is 1 to 3600 s long")
    if file is None and not 1.0 <= rate_hz <= 10000.0:
        raise InputError(f"--rate-hz {rate_hz:g}: the synthetic tick rate is 1 to 10000 Hz")
    with tempfile.TemporaryDirectory(prefix="tactcal-bench-") as tmp:
        timings = None
        if file is None:
            file = Path(tmp) / "synthetic.mcap"
            timings = write_synthetic_session(file, seconds, rate_hz)
        r = bench_replay(file, None, sensor)
        walk = bench_mcap_reader(file)
        _say(f"recording      {r['recorded_s']:.1f} s, {r['ticks']} ticks, "
               f"{r['frames']} tactile frames")
    _say(f"size           {r['size_bytes'] / 1e6:.2f} MB, "
               f"{r['size_mb_per_min']:.2f} MB per recorded minute")
    _say(f"open + checks  {r['open_s'] * 1e3:.0f} ms")
    _say(f"read ticks     {r['read_s'] * 1e3:.0f} ms")
    _say(f"features       {r['features_s'] * 1e3:.0f} ms (Eq. 1 on every distinct frame)")
    _say(f"replay speed   {r['x_realtime_read']:.0f} x real time reading, "
               f"{r['x_realtime_read_features']:.0f} x with features "
               "(goal with the estimators: >= 100 x)")
    meta = (open_session(file, partial_hint=_WHOLE).metadata or {}) if timings is None else {}
    command = meta.get("command")
    if meta.get("procedure") and isinstance(command, list) and command[1:2] == ["calibrate"]:
        full = bench_reestimation(file)
        _say(f"re-estimation  {full['reestimate_s']:.2f} s for the whole session: "
                   f"{full['x_realtime']:.1f} x real time (read, features, kinematics, "
                   "estimators, batch refinement; the first run in this process, which also "
                   f"loads the compiled kernels: {full['first_reestimate_s']:.2f} s)")
    _say(f"walk vs mcap   tactcal's walk {walk['walk_s']:.2f} s (open, every check, samples), "
         f"{walk['walk_ticks_s']:.2f} s (every field decoded); mcap's reader "
         f"{walk['mcap_reader_s']:.2f} s (ticks and frames, CRCs but no sequence checks; "
         "the same decoders)")
    if timings:
        _say(f"recorder.tick  p50 {timings['tick_call_p50_s'] * 1e6:.1f} us, "
                   f"p99 {timings['tick_call_p99_s'] * 1e6:.1f} us, "
                   f"max {timings['tick_call_max_s'] * 1e6:.0f} us per call "
                   "(unpaced producer, writer thread running)")
