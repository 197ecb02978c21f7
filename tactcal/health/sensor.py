"""The tactile sensor's health: open it, let it stream for a while, judge the stream.

Healthy means: the sensor opened, streamed for the whole duration without a stale frame or a
lost port, at the commanded rate (within 10 %, device clock), its clock agrees with the
host's, at most 1 % of frames were dropped and at most 0.1 % of frames met a framing error,
the device family's own checks (its ``sensor_checks``) pass, the unloaded pad reads at the end
of its scale the profile's ``reading`` says (a pad the other way round is named in one line),
and no taxel reads near its pressed end of the scale, nor further from its unloaded end than
``max_baseline``, while unloaded.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field, replace

import numpy as np

from tactcal.devices import Describes, HasBaseline, TactileSensor, sensor_stats
from tactcal.errors import DeviceError, SafetyStop
from tactcal.health.check import Check, Judged, Status
from tactcal.perception.tactile import FeatureExtractor, load_from_reading, polarity_problem
from tactcal.profile import SensorProfile, load_sensor
from tactcal.registry import DeviceContext, doctor_checks, open_sensor, split_url

RATE_TOLERANCE = 0.10
CLOCK_TOLERANCE = 0.2  # a wrong timestamp unit is off by 10x or more
CLOCK_MIN_SPAN_S = 0.5
MAX_DROP_FRACTION = 0.01
MAX_ERROR_FRACTION = 0.001
SATURATED_FRACTION = 0.9  # of full scale in load units (its pressed end), unloaded
POLL_S = 0.01


@dataclass(frozen=True)
class ContactFigures:
    """The contact in the last frame (paper Eq. 1), centroid in the sensor frame."""

    found: bool = False
    pressure: float = 0.0
    force_n: float = 0.0
    centroid_m: tuple[float, float] | None = None
    taxels: int = 0
    peak: float = 0.0

    def as_dict(self) -> dict:
        c = self.centroid_m
        return {"found": self.found, "pressure": self.pressure, "force_n": self.force_n,
                "centroid_mm": [round(c[0] * 1e3, 3), round(c[1] * 1e3, 3)] if c else None,
                "taxels": self.taxels, "peak": self.peak}


@dataclass(frozen=True)
class BaselineFigures:
    """The unloaded baseline the driver recorded on open() (mean, min, max: readings)."""

    mean: float
    min: float
    max: float
    saturated_taxels: list[tuple[int, int]]  # (row, column), the first 16
    n_saturated: int
    reading: str = "falling"  # the profile's polarity the figures were judged by
    polarity: str | None = None  # why the pad reads the other way round, if it does
    max_load: float = 0.0  # the largest unloaded distance from the unloaded end (load units)
    n_loaded: int = 0  # taxels beyond the profile's max_baseline

    def as_dict(self) -> dict:
        return {"mean": self.mean, "min": self.min, "max": self.max,
                "saturated_taxels": [[r, c] for r, c in self.saturated_taxels],
                "n_saturated": self.n_saturated, "reading": self.reading,
                "polarity": self.polarity, "max_load": self.max_load,
                "n_loaded": self.n_loaded}


@dataclass
class SensorHealth(Judged):
    """What ``doctor --sensor`` found; ``healthy`` when no check failed."""

    url: str
    profile: str
    expected_rate_hz: float
    max_frame_age_s: float  # the profile's stale limit
    opened: bool = False  # config and baseline are only known then
    duration_s: float = 0.0
    config: dict = field(default_factory=dict)  # what the device says it is (Describes)
    baseline: BaselineFigures | None = None
    timed: bool = False  # the driver measures its stream (not the in-process simulation)
    frames: int = 0
    rate_hz: float = 0.0  # device clock
    host_rate_hz: float = 0.0
    clock_ratio: float | None = None  # device seconds per host second
    clock_span_s: float | None = None
    dropped: int = 0
    checksum_errors: int = 0
    errors: dict[str, int] = field(default_factory=dict)  # framing errors by kind
    garbage_bytes: int = 0
    last_device_error: str = ""
    max_age_s: float | None = None  # the newest frame's largest age seen (timed drivers)
    # the driver's statistics as it gave them: its family's checks and rows read its own keys
    stats: dict = field(default_factory=dict)
    contact: ContactFigures = ContactFigures()
    checks: list[Check] = field(default_factory=list)

    @property
    def errors_total(self) -> int:
        return int(sum(self.errors.values()))

    @property
    def healthy(self) -> bool:
        return not self.failed

    def as_dict(self) -> dict:
        """The ``sensor`` object of ``doctor --json``."""
        out: dict = {"url": self.url, "healthy": self.healthy, "problems": self.problems,
                     "warnings": self.warnings, "profile": self.profile,
                     "duration_s": self.duration_s}
        if self.opened:
            out["config"] = self.config
            out["baseline"] = self.baseline.as_dict() if self.baseline else None
        out.update({
            "frames": self.frames, "rate_hz": self.rate_hz, "host_rate_hz": self.host_rate_hz,
            "clock_ratio": self.clock_ratio, "clock_span_s": self.clock_span_s,
            "expected_rate_hz": self.expected_rate_hz, "dropped": self.dropped,
            "checksum_errors": self.checksum_errors, "errors": dict(self.errors),
            "errors_total": self.errors_total, "garbage_bytes": self.garbage_bytes,
            "last_device_error": self.last_device_error, "max_age_s": self.max_age_s,
            "max_frame_age_s": self.max_frame_age_s, "contact": self.contact.as_dict(),
            "stats": self.stats})
        return out


def sensor_context(url: str, ctx: DeviceContext | None = None) -> DeviceContext:
    """``ctx`` with a sensor profile (myrmex16 by default), and a simulated world for sim://."""
    ctx = ctx or DeviceContext()
    profile = ctx.sensor_profile if ctx.sensor_profile is not None else load_sensor("myrmex16")
    ctx = replace(ctx, sensor_profile=profile)
    if split_url(url)[0] == "sim" and ctx.world is None:  # doctor brings its own simulated world
        from tactcal.profile import load_robot
        from tactcal.sim.world import SimWorld

        robot = ctx.robot_profile if ctx.robot_profile is not None else load_robot("lwr4plus")
        ctx = replace(ctx, robot_profile=robot, world=SimWorld(robot, profile, seed=0))
    return ctx


def check_sensor(url: str, duration_s: float, ctx: DeviceContext | None = None) -> SensorHealth:
    """Open the sensor at ``url``, let it stream for ``duration_s`` and judge it.

    A bad URL raises :class:`~tactcal.errors.InputError`; every device problem is a failed
    check instead of an exception.
    """
    ctx = sensor_context(url, ctx)
    profile: SensorProfile = ctx.sensor_profile
    health = SensorHealth(url=url, profile=profile.name,
                          expected_rate_hz=round(1.0 / profile.period_s, 2),
                          max_frame_age_s=profile.max_frame_age_s)
    sensor = open_sensor(url, ctx)  # bad URL: InputError to the caller
    extractor = FeatureExtractor(profile)
    frame = None
    max_age = 0.0
    # as the procedure does before its devices open: a full collection of this process's
    # objects (0.1 s, far more inside a large process) with the reader thread running would
    # starve it past the sensor's stale limit
    gc.collect()
    gc.freeze()
    try:
        try:
            sensor.open()
        except DeviceError as exc:
            health.checks.append(Check("link", Status.FAIL, str(exc)))
            _take_stats(health, sensor_stats(sensor), 0.0)
            return health  # nothing streamed: nothing more to judge
        health.opened = True
        health.config = sensor.describe() if isinstance(sensor, Describes) else {}
        t0 = time.monotonic()
        end = t0 + max(duration_s, 0.0)
        try:
            while True:
                frame = sensor.latest()
                if frame is not None:
                    max_age = max(max_age, time.monotonic() - frame.host_time)
                if time.monotonic() >= end:
                    break
                time.sleep(POLL_S)
        except (SafetyStop, DeviceError) as exc:
            health.checks.append(Check("link", Status.FAIL, str(exc)))
        health.duration_s = round(time.monotonic() - t0, 3)
        stats = sensor_stats(sensor)
        health.baseline = _baseline(sensor, profile)
    finally:
        gc.unfreeze()
        sensor.close()
    _take_stats(health, stats, max_age)
    if frame is not None:
        health.contact = _contact(extractor, frame.pressure)
    health.checks += _judge(health, profile)
    # the family's own judgements; one a failure already said (the driver's stop names what
    # its check found) is not said twice
    said = health.problems
    health.checks += [c for c in doctor_checks("sensor", url, stats, profile)
                      if not (c.advice and any(c.advice in p for p in said))]
    return health


def _contact(extractor: FeatureExtractor, pressure: np.ndarray) -> ContactFigures:
    c = extractor(pressure)
    return ContactFigures(found=bool(c.found), pressure=float(c.pressure),
                          force_n=float(c.force_n),
                          centroid_m=(float(c.x), float(c.y)) if c.found else None,
                          taxels=int(c.n_taxels), peak=float(c.peak))


def _baseline(sensor: TactileSensor, profile: SensorProfile) -> BaselineFigures | None:
    if not isinstance(sensor, HasBaseline) or sensor.baseline is None:
        return None
    base = np.asarray(sensor.baseline, dtype=np.float64)
    load = load_from_reading(base, profile, np.float64)
    hot = np.argwhere(load >= SATURATED_FRACTION * profile.full_scale)
    return BaselineFigures(mean=float(base.mean()), min=float(base.min()), max=float(base.max()),
                           saturated_taxels=[(int(r), int(c)) for r, c in hot[:16]],
                           n_saturated=int(hot.shape[0]), reading=profile.reading,
                           polarity=polarity_problem(base, profile),
                           max_load=round(float(load.max()), 1),
                           n_loaded=int(np.count_nonzero(load > profile.max_baseline)))


def _take_stats(h: SensorHealth, stats: dict, max_age: float) -> None:
    """The driver's statistics into the typed figures (a driver may keep only some)."""
    errors = {str(k): int(v) for k, v in dict(stats.get("errors", {})).items()}
    h.timed = "rate_hz" in stats
    h.frames = int(stats.get("frames", 0))
    h.rate_hz = round(float(stats.get("rate_hz", 0.0)), 2)
    h.host_rate_hz = round(float(stats.get("host_rate_hz", 0.0)), 2)
    h.clock_ratio = stats.get("clock_ratio")
    h.clock_span_s = stats.get("clock_span_s")
    h.dropped = int(stats.get("dropped", 0))
    h.checksum_errors = int(stats.get("checksum_errors", errors.get("checksum", 0)))
    h.errors = errors
    h.garbage_bytes = int(stats.get("garbage_bytes", 0))
    h.last_device_error = stats.get("last_device_error", "")
    h.max_age_s = round(max_age, 4) if h.timed else None
    h.stats = stats


def _judge(h: SensorHealth, profile: SensorProfile) -> list[Check]:
    failed = bool(h.problems)  # the link's own failure says it already
    out: list[Check] = []
    frames = h.frames
    if frames == 0 and not failed:
        out.append(Check("frames", Status.FAIL, "no frames arrived", 0.0))
    expected = h.expected_rate_hz
    if not h.timed:
        out.append(Check("frame rate", Status.WARN, "this driver does not time its stream: "
                         "rate and clock not checked"))
    elif frames and abs(h.rate_hz - expected) > RATE_TOLERANCE * expected:
        out.append(Check("frame rate", Status.FAIL,
                         f"frame rate {h.rate_hz:.1f} Hz (device clock), expected "
                         f"{expected:.1f} Hz from the profile's period_s = {profile.period_s} s",
                         h.rate_hz, expected))
    ratio, span = h.clock_ratio, h.clock_span_s or 0.0
    if ratio is not None and span >= CLOCK_MIN_SPAN_S and abs(ratio - 1.0) > CLOCK_TOLERANCE:
        out.append(Check("device clock", Status.FAIL,
                         f"the device clock ran {ratio:.3g} s per host second over {span:.1f} "
                         "s: wrong timestamp unit? set ?tick_s=... in the URL", ratio, 1.0))
    total = frames + h.dropped
    if total and h.dropped > MAX_DROP_FRACTION * total:
        out.append(Check("dropped frames", Status.FAIL, f"{h.dropped} of {total} frames dropped",
                         h.dropped / total, MAX_DROP_FRACTION))
    elif h.dropped:
        out.append(Check("dropped frames", Status.WARN, f"{h.dropped} frames dropped",
                         h.dropped / total, MAX_DROP_FRACTION))
    n_errors = h.errors_total
    if frames and n_errors > MAX_ERROR_FRACTION * frames:
        kinds = ", ".join(f"{k} {v}" for k, v in h.errors.items() if v)
        out.append(Check("framing errors", Status.FAIL,
                         f"{n_errors} framing errors in {frames} frames ({kinds})",
                         n_errors / frames, MAX_ERROR_FRACTION))
    elif n_errors:
        out.append(Check("framing errors", Status.WARN, f"{n_errors} framing errors",
                         n_errors / frames if frames else None, MAX_ERROR_FRACTION))
    base = h.baseline
    if base and base.min == base.max:
        # a measuring pad's taxels each have their own offset and noise: a baseline with no
        # two taxels apart is no measurement (a pad of zeros also read as 'unloaded')
        out.append(Check("baseline", Status.FAIL,
                         f"every taxel reads exactly {base.min:g} unloaded, as no measuring pad "
                         "does (each taxel has its own offset and noise): the module sends no "
                         "data from its taxels; check the pad's connection to the module"))
    elif base and base.polarity:  # the whole pad at the far end: one line, not 256 damaged taxels
        out.append(Check("polarity", Status.FAIL, base.polarity))
    elif base and base.n_saturated:
        end = "0" if base.reading == "falling" else "full scale"
        out.append(Check("baseline", Status.FAIL,
                         f"{base.n_saturated} taxels read near {end} (fully pressed) unloaded "
                         f"(first: {[list(t) for t in base.saturated_taxels[:4]]}): pressed "
                         "during start, or damaged", float(base.n_saturated), 0.0))
    elif base and base.n_loaded:
        out.append(Check("baseline", Status.FAIL,
                         f"{base.n_loaded} taxels read up to {base.max_load:.0f} from their "
                         f"unloaded end of the scale, over max_baseline "
                         f"{profile.max_baseline:g}: the pad was pressed during start (calibrate "
                         "would refuse to start); lift the tool off and run doctor again",
                         base.max_load, profile.max_baseline))
    return out
