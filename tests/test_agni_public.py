"""The driver and doctor against a module written from the public facts alone (public_module.py).

The module reads falling, as the public code that reads it says (sources at the polarity tests);
a profile or a module the other way round is named in one line.

Every nibble layout the public facts allow is learnt; a pressed taxel shows where it is
pressed (the public placement); a frame with one misplaced nibble is refused after learning,
each one counted; check and an unlearnable module fail with the reason and what to try.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_for
from typer.testing import CliRunner

from tactcal.cli import _register, app
from tactcal.drivers.agni.driver import sensor_from_url
from tactcal.drivers.agni.module16 import Module16Codec
from tactcal.errors import DeviceError, InputError
from tactcal.perception.tactile import FeatureExtractor, load_from_reading, pressure_of, taxel_to_metres
from tactcal.profile import load_sensor
from tactcal.registry import DeviceContext

sys.path.insert(0, str(Path(__file__).parent))
from public_module import LAYOUTS, LUT, PublicModule, nibble

_register()
# a generous stale limit: the module shares this test process's interpreter
PROFILE = load_sensor("myrmex16").model_copy(update={"baseline_frames": 20,
                                                     "max_frame_age_s": 0.2})
PRESS = (3, 12)  # row, column: off every axis and diagonal, so a flip or a swap shows




def _open(url: str, query: str = ""):
    sensor = sensor_from_url(url + query, DeviceContext(sensor_profile=PROFILE))
    sensor.open()
    return sensor


@pytest.mark.parametrize("layout", [*LAYOUTS, "other"])
def test_every_public_layout_is_learnt_and_a_pressed_taxel_shows_at_its_place(layout):
    extractor = FeatureExtractor(PROFILE)
    with PublicModule(layout, press=PRESS, press_after_s=0.25) as module:
        sensor = _open(module.url)
        try:
            assert sensor.stats()["address_layout"] == (
                "learned-other" if layout == "other" else layout)
            assert wait_for(lambda: extractor(sensor.latest().pressure).found)
            c = extractor(sensor.latest().pressure)
            want = taxel_to_metres(PROFILE, col=PRESS[1], row=PRESS[0])
            assert c.x == pytest.approx(want[0], abs=2e-4) and c.y == pytest.approx(want[1], abs=2e-4)
            assert sensor.latest().pressure.argmax() == 16 * PRESS[0] + PRESS[1]

            before = sensor.stats()["frames"]
            module.misplace(1)
            assert wait_for(lambda: sensor.stats()["rejected_frames"] == 1)
            module.misplace(3)  # three in a row: one error episode, three refused frames
            assert wait_for(lambda: sensor.stats()["rejected_frames"] == 4)
            assert wait_for(lambda: sensor.stats()["frames"] > before + 10)  # and it streams on
            assert "word 37" in sensor.stats()["address_why"]
        finally:
            sensor.close()


def test_check_refuses_another_layout_and_says_why_and_what_to_try():
    with PublicModule("adc-major", press=None) as module:
        with pytest.raises(DeviceError) as err:
            _open(module.url, "?address=check")
    msg = str(err.value)
    assert "only 0 of 20 baseline frames" in msg
    assert "address_layout 'channel-major'" in msg and "?address=learn" in msg
    refused = int(msg.split(" frames refused")[0].rsplit(" ", 1)[1])
    assert refused > 20  # every refused frame counted, not once


def test_a_module_whose_nibbles_change_cannot_be_learnt():
    with PublicModule("varying", press=None) as module:
        with pytest.raises(DeviceError, match="differ from frame to frame.*address=ignore"):
            _open(module.url)


def test_ignore_checks_nothing():
    with PublicModule("varying", press=PRESS, press_after_s=0.0) as module:
        sensor = _open(module.url, "?address=ignore")
        try:
            module.misplace(2)
            n = module.frames_sent
            assert wait_for(lambda: module.frames_sent > n + 10)
            s = sensor.stats()
            assert s["address_layout"] == "ignored" and s["rejected_frames"] == 0
        finally:
            sensor.close()


@pytest.fixture
def public_module_process():
    """The public module in a process of its own (as hardware would be), by layout."""
    procs = []

    def start(layout: str, reading: str = "falling") -> str:
        proc = subprocess.Popen([sys.executable, str(Path(__file__).parent / "public_module.py"),
                                 layout, str(PRESS[0]), str(PRESS[1]), reading],
                                stdout=subprocess.PIPE, text=True)
        procs.append(proc)
        return proc.stdout.readline().strip()

    yield start
    for proc in procs:
        proc.terminate()
        proc.wait(5)


@pytest.fixture
def lenient_profile(tmp_path) -> str:
    """myrmex16 with the most generous stale limit a profile may have (a shared test machine)."""
    text = (Path(__file__).parents[1] / "profiles/sensors/myrmex16.yaml").read_text()
    path = tmp_path / "myrmex16_lenient.yaml"
    path.write_text(text.replace("max_frame_age_s: 0.05", "max_frame_age_s: 0.2"))
    return str(path)


def _tactcal(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """``tactcal ARGS`` in a process of its own, as an operator runs it: doctor's garbage
    collection in this large test process would hold its reader back far longer."""
    return subprocess.run([sys.executable, "-c", "from tactcal.cli import main; main()", *args],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, **(env or {})})


@pytest.mark.parametrize("layout", LAYOUTS)
def test_doctor_finds_the_contact_where_the_public_module_is_pressed(public_module_process,
                                                                     lenient_profile, layout):
    url = public_module_process(layout)
    res = _tactcal("doctor", "--sensor", url, "--duration", "0.6", "--json",
                   "--sensor-profile", lenient_profile)
    report = json.loads(res.stdout)["sensor"]
    assert res.returncode == 0, report["problems"]
    assert report["stats"]["address_layout"] == layout and report["stats"]["rejected_frames"] == 0
    want = taxel_to_metres(PROFILE, col=PRESS[1], row=PRESS[0]) * 1e3
    assert report["contact"]["centroid_mm"] == pytest.approx(want.tolist(), abs=0.2)


def test_watch_shows_the_pressed_taxel_at_its_place(public_module_process, lenient_profile):
    url = public_module_process("channel-major")
    res = _tactcal("doctor", "--sensor", url, "--watch", "--frames", "2",
                   "--sensor-profile", lenient_profile, env={"COLUMNS": "120"})
    assert res.returncode == 0, res.stderr
    views = res.stderr.split("seen from outside the pad")  # a view for a person: stderr
    assert len(views) == 3  # two views, then nothing more
    last = views[-1]
    assert f"nearest taxel row {PRESS[0]}, column {PRESS[1]} (marked)" in last
    lines = [ln for ln in last.splitlines() if ln.startswith("row ")]
    assert [int(ln.split()[1]) for ln in lines] == list(range(15, -1, -1))  # +y up: row 0 last
    row = lines[15 - PRESS[0]].split()[2:]  # the pressed row's 16 readings
    assert max(range(16), key=lambda c: float(row[c])) == PRESS[1]
    assert float(lines[0].split()[2 + PRESS[1]]) < 5  # far rows stay at their baseline


def test_watch_refuses_json_and_robot():
    res = CliRunner().invoke(app, ["doctor", "--sensor", "serial:///dev/null", "--watch",
                                   "--json"])
    assert isinstance(res.exception, InputError) and "--watch" in str(res.exception)


def test_our_emulator_places_each_taxel_in_the_public_word():
    codec = Module16Codec(load_sensor("myrmex16"))  # what tactcal sim sensor encodes with
    for row, col in [(0, 0), (0, 15), (15, 0), PRESS, (9, 6)]:
        img = np.zeros((16, 16), np.uint16)
        img[row, col] = 777
        words = struct.unpack("<256H", codec.encode(img))
        assert words[LUT[16 * row + col]] == (nibble("channel-major", LUT[16 * row + col]) << 12
                                               | 777)
        assert sum(w & 0x0FFF for w in words) == 777


def test_doctor_says_why_frames_were_refused_and_what_to_try():
    from tactcal.commands.doctor_sensor import sensor_health

    ctx = DeviceContext(sensor_profile=PROFILE)
    with PublicModule("pipelined", press=None) as module:
        # well after learning (8 frames) and the baseline (20): by frame count, not by a
        # timer, which a busy machine can fire before the learning ends
        module.misplace_at(8 + PROFILE.baseline_frames + 20, 10)
        r = sensor_health(module.url, 1.0, ctx)
    assert r["stats"]["address_layout"] == "pipelined" and r["stats"]["rejected_frames"] == 10
    assert not r["healthy"]
    assert any("10 frames refused" in p and "word 37" in p for p in r["problems"])

    with PublicModule("adc-major", press=None) as module:
        r = sensor_health(module.url + "?address=check", 0.5, ctx)
    assert r["stats"]["address_layout"] == "channel-major" and r["stats"]["rejected_frames"] > 20
    assert any("?address=learn" in p for p in r["problems"])


# --------------------------------------------------------------------------- polarity
# Force lowers this module's readings; an unloaded taxel reads near the 12-bit maximum:
#   llach/learn_placing
#     myrmex_gripper_controller/src/myrmex_gripper_controller/myrmex_processor.cpp: "zero force
#     on a taxel -> readout is the maximum value", force = MAX_READOUT_VALUE (4095) - reading
#   llach/myrmex_tools myrmex_tools/processing.py: normalised force 1 - reading / 4095,
#     "1 = maximum force"
#   ubi-agni/tactile_toolbox tactile_calibration/tactile_state_calibrator/config/test.calib.yaml:
#     reading 0 -> 1.0, reading 4095 -> 0.0


def test_the_module_reads_falling_as_the_public_code_that_reads_it_says():
    profile = load_sensor("myrmex16")
    assert profile.reading == "falling" and profile.full_scale == 4095
    raw = np.array([0, 1, 150, 2048, 3945, 4095], np.uint16)
    load = load_from_reading(raw, profile, np.float64)
    assert load.tolist() == (4095 - raw.astype(int)).tolist()  # learn_placing's MAX - raw
    assert (load / 4095).tolist() == pytest.approx((1 - raw / 4095).tolist())  # myrmex_tools
    assert load[0] / 4095 == 1.0 and load[-1] / 4095 == 0.0  # tactile_toolbox's calibration
    # and the pressure of a press is the baseline minus the reading, never the reverse
    base = load_from_reading(np.full((16, 16), 3945, np.uint16), profile)
    pressed = np.full((16, 16), 3945, np.uint16)
    pressed[3, 12] = 3045
    p = pressure_of(pressed, base, profile)
    assert p[3, 12] == 900 and p.sum() == 900


def test_the_public_module_reads_near_full_scale_unloaded_and_lower_pressed():
    with PublicModule("channel-major", press=PRESS, press_after_s=0.1) as module:
        unloaded, pressed = module.image(0.0), module.image(1.0)
    assert min(unloaded) > 3500
    assert pressed[16 * PRESS[0] + PRESS[1]] == min(pressed) < min(unloaded) - 500


@pytest.fixture
def rising_profile(tmp_path) -> str:
    """myrmex16 told the wrong polarity (the assumption tactcal made before the public code was
    read), with the lenient stale limit."""
    text = (Path(__file__).parents[1] / "profiles/sensors/myrmex16.yaml").read_text()
    path = tmp_path / "myrmex16_rising.yaml"
    path.write_text(text.replace("max_frame_age_s: 0.05", "max_frame_age_s: 0.2")
                    .replace("reading: falling", "reading: rising"))
    return str(path)


def test_doctor_names_a_profile_whose_polarity_is_the_wrong_way_in_one_line(
        public_module_process, rising_profile):
    url = public_module_process("channel-major")
    res = _tactcal("doctor", "--sensor", url, "--duration", "0.3", "--json",
                   "--sensor-profile", rising_profile)
    assert res.returncode == 1, res.stderr
    report = json.loads(res.stdout)["sensor"]
    assert report["problems"] == ["the pad reads near full scale unloaded and presses lower it: "
                                  "set reading: falling in sensor profile 'myrmex16'"]
    assert report["baseline"]["polarity"] and report["baseline"]["reading"] == "rising"


def test_doctor_names_a_module_that_reads_the_other_way_in_one_line(public_module_process,
                                                                     lenient_profile):
    url = public_module_process("channel-major", "rising")
    res = _tactcal("doctor", "--sensor", url, "--duration", "0.3", "--json",
                   "--sensor-profile", lenient_profile)
    assert res.returncode == 1, res.stderr
    problems = json.loads(res.stdout)["sensor"]["problems"]
    assert problems == ["the pad reads near 0 unloaded and presses raise it: set reading: rising "
                        "in sensor profile 'myrmex16'"]
    assert not any("damaged" in p for p in problems)
