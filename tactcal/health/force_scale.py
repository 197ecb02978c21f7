"""The force scale against a known weight: ``tactcal doctor --sensor URL --weigh KG``.

Every force tactcal acts on (the set point, the over-force cap) is the pad's summed load
times the sensor profile's ``newton_per_unit``; a typo in it scales them all, and the
simulator, rendering with the same figure, cannot show it. Gravity can: a weight of known
mass resting on the pad (on a tip, as the calibration's contact) presses with ``m g``. The
pad's baseline is taken unloaded on open; then the weight is put on and, once the contact
is steady, the force the profile's scale reads is compared with ``m g``.

Healthy means: a steady contact within the time given, and the force it reads within
``TOLERANCE`` of the weight's (foam creep and a contact spread beyond the region grown
around it cost some per cent; the typos this finds are factors).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tactcal.devices import TactileSensor
from tactcal.health.check import Check, Judged, Status
from tactcal.perception.tactile import FeatureExtractor
from tactcal.profile import MAX_CONTACT_FORCE_N, SensorProfile

G_N_PER_KG = 9.80665  # standard gravity; a site's differs by < 0.3 %
TOLERANCE = 0.25  # relative: the profile's force against the weight's
STEADY_S = 1.0  # the contact's summed load keeps within STEADY_SPREAD for this long
STEADY_SPREAD = 0.05  # relative (max - min) / mean
POLL_S = 0.01


def weight_limits(profile: SensorProfile) -> tuple[float, float]:
    """The masses (kg) a press test may use: one the pad sees as a contact, at most the
    largest contact force any procedure allows (more may damage the pad)."""
    return (2.0 * profile.min_contact_force_n / G_N_PER_KG, MAX_CONTACT_FORCE_N / G_N_PER_KG)


@dataclass
class ForceScale(Judged):
    """What the press test found; ``healthy`` when no check failed."""

    weight_kg: float
    newton_per_unit: float  # the profile's
    expected_n: float = 0.0
    load_units: float | None = None  # the steady contact's summed load above the baseline
    measured_n: float | None = None  # that load times the profile's newton_per_unit
    checks: list[Check] = field(default_factory=list)

    @property
    def healthy(self) -> bool:
        return not self.failed

    @property
    def pad_newton_per_unit(self) -> float | None:
        """The figure the weight says the pad has."""
        return None if not self.load_units else self.expected_n / self.load_units

    def as_dict(self) -> dict:
        return {"healthy": self.healthy, "problems": self.problems, "weight_kg": self.weight_kg,
                "expected_n": self.expected_n, "measured_n": self.measured_n,
                "load_units": self.load_units, "newton_per_unit": self.newton_per_unit,
                "pad_newton_per_unit": self.pad_newton_per_unit}


def weigh(sensor: TactileSensor, profile: SensorProfile, weight_kg: float, timeout_s: float,
          tell: Callable[[str], None] = lambda text: None) -> ForceScale:
    """With ``sensor`` open (its baseline taken unloaded), wait up to ``timeout_s`` for the
    weight's steady contact and judge the profile's force scale by it."""
    out = ForceScale(weight_kg=weight_kg, newton_per_unit=profile.newton_per_unit,
                     expected_n=weight_kg * G_N_PER_KG)
    extractor = FeatureExtractor(profile)
    tell(f"put the {weight_kg:g} kg weight on the pad now (resting on a tip, as the "
         f"calibration's contact), hands off; waiting up to {timeout_s:g} s for it to settle")
    end = time.monotonic() + timeout_s
    window: list[tuple[float, float]] = []  # (time, summed load) of the contact, newest last
    steady: float | None = None
    while time.monotonic() < end:
        frame = sensor.latest()
        now = time.monotonic()
        contact = extractor(frame.pressure) if frame is not None else None
        if contact is None or not contact.found:
            window.clear()
        else:
            window.append((now, float(contact.pressure)))
            while window and window[0][0] < now - STEADY_S:
                window.pop(0)
            loads = np.array([p for _, p in window])
            if (window[-1][0] - window[0][0] >= STEADY_S * 0.95
                    and loads.max() - loads.min() <= STEADY_SPREAD * loads.mean()):
                steady = float(loads.mean())
                break
        time.sleep(POLL_S)
    if steady is None:
        out.checks.append(Check("force scale", Status.FAIL,
                                f"no steady contact of the {weight_kg:g} kg weight within "
                                f"{timeout_s:g} s: put it on the pad, hands off, and run again "
                                "with a longer --duration"))
        return out
    out.load_units = round(steady, 1)
    out.measured_n = steady * profile.newton_per_unit
    ratio = out.measured_n / out.expected_n
    if abs(ratio - 1.0) > TOLERANCE:
        pad = out.pad_newton_per_unit
        out.checks.append(Check(
            "force scale", Status.FAIL,
            f"the {weight_kg:g} kg weight ({out.expected_n:.2f} N) reads {out.measured_n:.2f} N "
            f"with newton_per_unit {profile.newton_per_unit:g} of sensor profile "
            f"'{profile.name}': a run's true forces, its over-force cap's too, would be "
            f"{1.0 / ratio:.2g} times what it reads; the weight says about {pad:.2g}: set "
            "newton_per_unit to it and weigh again", ratio, TOLERANCE))
    else:
        out.checks.append(Check("force scale", Status.OK, "", ratio, TOLERANCE))
    return out


def weigh_url(url: str, ctx, weight_kg: float, timeout_s: float,
              tell: Callable[[str], None] = lambda text: None) -> ForceScale:
    """Open the sensor at ``url`` (its baseline unloaded), weigh, close. A device that fails
    to open is a failed check; a bad URL raises :class:`~tactcal.errors.InputError`."""
    from tactcal.errors import DeviceError
    from tactcal.health.sensor import sensor_context
    from tactcal.registry import open_sensor

    ctx = sensor_context(url, ctx)
    profile: SensorProfile = ctx.sensor_profile
    sensor = open_sensor(url, ctx)
    try:
        sensor.open()
    except DeviceError as exc:
        out = ForceScale(weight_kg=weight_kg, newton_per_unit=profile.newton_per_unit,
                         expected_n=weight_kg * G_N_PER_KG)
        out.checks.append(Check("force scale", Status.FAIL, str(exc)))
        return out
    try:
        return weigh(sensor, profile, weight_kg, timeout_s, tell)
    finally:
        sensor.close()
