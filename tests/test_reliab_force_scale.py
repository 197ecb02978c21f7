"""The force scale checked against something physical: a weight of known mass on the pad.

Every force a run acts on is the summed load times ``newton_per_unit``; the simulator renders
with the same figure, so only gravity can tell a typo. The pad here is a physical one in
miniature: its true scale (``PAD_NPU``) is the test's, not the profile's; the weight's ``m g``
spreads over the taxels as a foam's blob does; the profile is then right, 2.5 times or 10
times too small (the review's cases: 3.0 N at a 1 N set point, a 5 N cap of 50 N).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from conftest import run_cli

from tactcal.devices import TactileFrame
from tactcal.health.force_scale import G_N_PER_KG, weigh
from tactcal.perception.tactile import taxel_centres
from tactcal.profile import load_profile

PAD_NPU = 0.0005  # N per load unit: what the pad really does


class WeighedPad:
    """A pad at rest whose weight is put on ``put_on_s`` after open (None: never)."""

    def __init__(self, profile, weight_kg: float, put_on_s: float | None) -> None:
        self.profile, self.weight_kg, self.put_on_s = profile, weight_kg, put_on_s
        self.rng = np.random.default_rng(3)
        self.x, self.y = taxel_centres(profile)
        self.baseline: np.ndarray | None = None
        self._t0 = 0.0
        self._seq = 0
        self._lock = threading.Lock()

    def open(self) -> None:
        self._t0 = time.monotonic()
        self.baseline = np.full((self.profile.rows, self.profile.cols), 4000.0)

    def latest(self) -> TactileFrame:
        t = time.monotonic()
        load = np.zeros_like(self.baseline)
        if self.put_on_s is not None and t - self._t0 >= self.put_on_s:
            units = self.weight_kg * G_N_PER_KG / PAD_NPU
            s2 = 2.0 * 0.004 ** 2  # the foam's blob, 4 mm
            w = np.exp(-((self.x - 0.003) ** 2 + (self.y + 0.002) ** 2) / s2)
            load = w * units * self.profile.pitch_m ** 2 / (np.pi * s2)
        load = np.maximum(load + self.rng.normal(0.0, 2.0, load.shape), 0.0)
        with self._lock:
            self._seq += 1
            raw = np.clip(self.baseline - load, 0, 4095).astype(np.uint16)
            return TactileFrame(t, float("nan"), self._seq, raw, load.astype(np.float32))

    def close(self) -> None:
        pass


def _profile(npu: float):
    return load_profile("sensor", "myrmex16", {"newton_per_unit": npu})


def test_a_right_force_scale_passes_the_press_test():
    sp = _profile(PAD_NPU)
    pad = WeighedPad(sp, 0.2, put_on_s=0.2)
    pad.open()
    result = weigh(pad, sp, 0.2, timeout_s=5.0)
    assert result.healthy, result.problems
    assert result.measured_n == pytest.approx(0.2 * G_N_PER_KG, rel=0.05)
    assert result.pad_newton_per_unit == pytest.approx(PAD_NPU, rel=0.05)


@pytest.mark.parametrize("factor", [2.5, 10.0])
def test_a_force_scale_too_small_by_a_typo_is_found_by_a_known_weight(factor):
    npu = PAD_NPU / factor
    sp = _profile(npu)  # inside the pad's physical bounds: only the weight can tell
    pad = WeighedPad(sp, 0.2, put_on_s=0.2)
    pad.open()
    result = weigh(pad, sp, 0.2, timeout_s=5.0)
    assert not result.healthy
    (msg,) = result.problems
    assert msg.startswith("the 0.2 kg weight (1.96 N) reads"), msg
    assert f"newton_per_unit {npu:g} of sensor profile 'myrmex16'" in msg
    assert f"would be {factor:.2g} times what it reads" in msg
    assert "the weight says about 0.0005" in msg and "\n" not in msg


def test_no_weight_put_on_is_said_not_judged():
    sp = _profile(PAD_NPU)
    pad = WeighedPad(sp, 0.2, put_on_s=None)
    pad.open()
    result = weigh(pad, sp, 0.2, timeout_s=1.5)
    assert not result.healthy and result.measured_n is None
    assert result.problems == ["no steady contact of the 0.2 kg weight within 1.5 s: put it on "
                               "the pad, hands off, and run again with a longer --duration"]


@pytest.mark.parametrize("args,needle", [
    (["--weigh", "0.2"], "give --robot URL and/or --sensor URL"),
    (["--robot", "sim://", "--weigh", "0.2"], "--weigh checks one sensor's force scale: give "
                                               "--sensor URL"),
    (["--sensor", "sim://", "--weigh", "5"], "--weigh 5: the weight must be 0.0306..2.04 kg"),
    (["--sensor", "sim://", "--weigh", "0.2", "--watch"], "without --robot, --json and "
                                                           "--weigh"),
])
def test_doctor_refuses_a_press_test_it_cannot_do(monkeypatch, capsys, args, needle):
    code, out, err = run_cli(monkeypatch, capsys, "doctor", *args)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
