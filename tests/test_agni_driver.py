"""The serial driver against the emulated module over a real pseudo-terminal."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from conftest import wait_for

from tactcal.devices import TactileSensor
from tactcal.drivers.agni.driver import AgniSensor, parse_serial_url, sensor_from_url
from tactcal.drivers.agni.emulator import FaultPlan, StillPattern, start_emulated_sensor
from tactcal.errors import DeviceError, InputError, SafetyStop
from tactcal.perception.tactile import FeatureExtractor
from tactcal.profile import load_sensor
from tactcal.registry import DeviceContext, UrlError

# a generous stale limit: a test process's garbage collector can pause every thread for
# tens of milliseconds; the stall test pauses the device far longer than this
PROFILE = load_sensor("myrmex16").model_copy(
    update={"period_s": 0.002, "baseline_frames": 20, "max_frame_age_s": 0.3})


def _agni(**settings):
    """PROFILE with these keys of its agni: section changed."""
    return PROFILE.model_copy(update={"agni": PROFILE.agni.model_copy(update=settings)})


def _emulate(source, period_s, faults=None, **kwargs):
    """An emulator that rides out a stalled test process (a deep FIFO) instead of dropping."""
    kwargs.setdefault("max_backlog_s", 5.0)
    kwargs.setdefault("max_unread_bytes", 1 << 24)
    return start_emulated_sensor(source, period_s, faults, **kwargs)




@pytest.fixture
def still():
    return StillPattern(PROFILE, contact_mm=(6.0, -4.0), noise=0.0)


@pytest.fixture
def emu(still):
    handle = _emulate(still, period_s=0.01, profile=PROFILE)
    yield handle
    handle.stop()


@pytest.fixture
def sensor(emu):
    drv = sensor_from_url(emu.url, DeviceContext(sensor_profile=PROFILE))
    drv.open()
    yield drv
    drv.close()


def _decoded_frames(sensor: AgniSensor) -> list[np.ndarray]:
    """Every image the parser passes on from now on (a spy on the driver's decoder)."""
    seen: list[np.ndarray] = []
    decode = sensor._codec.decode

    def spy(payload):
        raw = decode(payload)
        seen.extend(raw)
        return raw

    sensor._codec.decode = spy
    return seen


def _frames_after(sensor: AgniSensor, n: int) -> None:
    target = sensor.stats()["frames"] + n
    assert wait_for(lambda: sensor.stats()["frames"] >= target), sensor.stats()


# --------------------------------------------------------------------------- open, configure


def test_open_configures_period_and_streams(emu, sensor, still):
    assert isinstance(sensor, TactileSensor)
    d = sensor.describe()
    assert d["version"] == 1
    assert d["sensors"] == [{"id": 1, "type_id": 0x0200, "data_length": 512}]
    assert d["serial_number"] == "EMU-TM16-0001"
    assert d["topology"] == {"rows": 1, "cols": 1, "cells": [[1]]}
    assert emu.period_s == pytest.approx(PROFILE.period_s)  # the driver set the period
    _frames_after(sensor, 30)
    frame = sensor.latest()
    assert frame.raw.dtype == np.uint16 and frame.raw.shape == (16, 16)
    assert np.array_equal(frame.raw, still.image)  # exact, through the pty and back
    assert frame.pressure.dtype == np.float32 and frame.pressure.min() >= 0.0
    s = sensor.stats()
    assert s["rate_hz"] == pytest.approx(1.0 / PROFILE.period_s, rel=1e-3)  # device clock
    assert s["dropped"] == 0 and s["errors_total"] == 0
    assert frame.device_time > 0 and frame.seq == s["frames"] - 1


def test_baseline_is_recorded_unloaded_and_contact_seen_after():
    pattern = StillPattern(PROFILE, contact_mm=(6.0, -4.0), noise=0.0, onset_s=0.3)
    with _emulate(pattern, 0.002, profile=PROFILE) as emu2:
        with sensor_from_url(emu2.url, DeviceContext(sensor_profile=PROFILE)) as drv:
            assert np.array_equal(drv.baseline, pattern.unloaded.astype(np.float32))
            assert wait_for(lambda: drv.latest().pressure.max() > 100)
            frame = drv.latest()
            # myrmex16 reads falling: pressure is the baseline minus the reading
            assert (frame.raw <= pattern.unloaded).all() and frame.raw.min() < 3500
            expected = np.maximum(pattern.unloaded.astype(np.float32) - pattern.image, 0)
            assert np.array_equal(frame.pressure, expected)
            c = FeatureExtractor(PROFILE)(frame.pressure)
            assert c.found
            assert c.x == pytest.approx(0.006, abs=5e-4) and c.y == pytest.approx(-0.004, abs=5e-4)


def test_permuted_taxel_map_round_trips_over_the_wire():
    perm = np.random.default_rng(7).permutation(256).tolist()
    profile = PROFILE.model_copy(update={"taxel_map": perm})
    pattern = StillPattern(profile, contact_mm=(-10.0, 12.0), noise=0.0)
    with _emulate(pattern, 0.002, profile=profile) as emu2:
        with sensor_from_url(emu2.url, DeviceContext(sensor_profile=profile)) as drv:
            _frames_after(drv, 5)
            assert np.array_equal(drv.latest().raw, pattern.image)


def test_a_device_without_a_16x16_module_is_refused(still):
    with _emulate(still, 0.002, profile=PROFILE, data_length=120) as emu2:
        drv = sensor_from_url(emu2.url, DeviceContext(sensor_profile=PROFILE))
        with pytest.raises(DeviceError, match="no 16 x 16 module.*120 bytes"):
            drv.open()


def test_the_profile_type_id_is_checked(still):
    profile = PROFILE.model_copy(update={"agni": PROFILE.agni.model_copy(
        update={"sensor_type_id": 0x1234})})
    with _emulate(still, 0.002, profile=PROFILE, type_id=0x0200) as emu2:
        drv = sensor_from_url(emu2.url, DeviceContext(sensor_profile=profile))
        with pytest.raises(DeviceError, match="of type 0x1234.*type 0x0200"):
            drv.open()
    with _emulate(still, 0.002, profile=profile) as emu3:  # reports 0x1234
        with sensor_from_url(emu3.url, DeviceContext(sensor_profile=profile)) as drv:
            assert drv.sensor.type_id == 0x1234


# The configuration reply names the device type (byte 1) and, per sensor, its type and data
# length (ubi-agni/agni_serial_protocol serial_protocol.cpp: the public driver refuses a
# device type missing from its device_types.yaml, 0 "undefined" and 1 "prototype" by default,
# and a sensor type missing from registered_devices.yaml). A 16 x 16 board is a sensor of 512
# bytes; for several boards it makes one logical sensor each, myrmex_sensor0, 1, ... in
# configuration order (registered_sensors_impl.h, Sensor_myrmex_v2::board_count).
IMU = (0xDC10, 2)  # the public driver's built-in MPU9250 type, 2 bytes


def test_choose_board_refuses_another_512_byte_sensor_and_lists_the_bus():
    from tactcal.drivers.agni import protocol as P
    from tactcal.drivers.agni.driver import choose_board

    cfg = P.Configuration(1, 0x01, (P.SensorDescription(1, 0xDC10, 2),
                                    P.SensorDescription(2, 0x0333, 512)))
    typed = _agni(sensor_type_id=0x0200)
    with pytest.raises(DeviceError) as err:
        choose_board(cfg, typed, "serial://x")
    assert str(err.value) == (
        "tactile sensor serial://x: no sensor of type 0x0200 (sensor_type_id of profile "
        "'myrmex16'); 1 other 512-byte sensor(s) are not taken for it; the device reports: "
        "device type 0x01, #1 type 0xDC10 with 2 bytes, #2 type 0x0333 with 512 bytes")
    assert choose_board(cfg, PROFILE, "serial://x").sensor_id == 2  # no type named: not checked
    with pytest.raises(DeviceError, match="expects device_id 0x02.*device type 0x01, #1"):
        choose_board(cfg, _agni(device_id=0x02), "serial://x")
    # two kinds of 512-byte sensor and no type named: which one is the module is not guessed
    two = P.Configuration(1, 0x01, cfg.sensors + (P.SensorDescription(3, 0x0200, 512),))
    with pytest.raises(DeviceError, match=r"2 sensors with 512 bytes of data, of types 0x0200, "
                                          r"0x0333: set the module's as agni.sensor_type_id"):
        choose_board(two, PROFILE, "serial://x")
    assert choose_board(two, typed, "serial://x").sensor_id == 3
    with pytest.raises(DeviceError, match=r"takes board 1, the device has 1 \(0..0\)"):
        choose_board(cfg, _agni(board=1), "serial://x")


def test_of_several_boards_the_profiles_is_read_and_the_others_frames_dropped_quietly():
    # three sensors stream at once (start-all): an IMU, board 0 (unloaded) and board 1 (the
    # pressed one); the profile takes board 1, the other frames are no framing errors
    pattern = StillPattern(PROFILE, contact_mm=(6.0, -4.0), noise=0.0, onset_s=0.3)
    sensors = (IMU, (0x0200, 512), (0x0200, 512))
    profile = _agni(board=1, sensor_type_id=0x0200)
    with _emulate(pattern, 0.004, profile=PROFILE, sensors=sensors, module_did=3) as emu2:
        with sensor_from_url(emu2.url, DeviceContext(sensor_profile=profile)) as drv:
            assert drv.sensor.sensor_id == 3
            assert wait_for(lambda: drv.latest().pressure.max() > 100, timeout=10.0)
            s = drv.stats()
            assert s["errors_total"] == 0 and s["garbage_bytes"] == 0, s["errors"]
            assert s["other_board_frames"] >= 2 * s["frames"] - 4
            c = FeatureExtractor(profile)(drv.latest().pressure)
            assert c.found
            assert c.x == pytest.approx(0.006, abs=5e-4) and c.y == pytest.approx(-0.004, abs=5e-4)
        # board 0 is the unloaded one
        with sensor_from_url(emu2.url, DeviceContext(sensor_profile=PROFILE)) as drv:
            assert drv.sensor.sensor_id == 2
            wait_for(lambda: drv.stats()["frames"] >= 5, timeout=10.0)
            assert not FeatureExtractor(PROFILE)(drv.latest().pressure).found
            assert drv.stats()["errors_total"] == 0


def test_a_silent_port_gives_a_clear_error():
    master, slave = os.openpty()  # nobody answers on the other side
    try:
        path = os.ttyname(slave)
        drv = sensor_from_url(f"serial://{path}?timeout_s=0.05", DeviceContext(sensor_profile=PROFILE))
        with pytest.raises(DeviceError, match="no configuration reply"):
            drv.open()
    finally:
        os.close(master)
        os.close(slave)


def test_missing_port_and_bad_profile():
    drv = sensor_from_url("serial:///dev/does-not-exist-tactcal", DeviceContext(sensor_profile=PROFILE))
    with pytest.raises(DeviceError, match="cannot open the port"):
        drv.open()
    with pytest.raises(InputError, match="16 x 16"):
        sensor_from_url("serial://loop://", DeviceContext(
            sensor_profile=PROFILE.model_copy(update={"rows": 8, "cols": 8})))


def test_loop_url_is_handed_to_pyserial():
    # loop:// echoes our own commands: a clean "no configuration reply", not a crash
    drv = sensor_from_url("serial://loop://?timeout_s=0.02", DeviceContext(sensor_profile=PROFILE))
    with pytest.raises(DeviceError, match="no configuration reply"):
        drv.open()


def test_url_options():
    assert parse_serial_url("serial:///dev/ttyACM0") == ("/dev/ttyACM0", {})
    assert parse_serial_url("serial:///dev/ttyACM0?tick_s=0.001&address=ignore") == (
        "/dev/ttyACM0", {"tick_s": "0.001", "address": "ignore"})
    port, opts = parse_serial_url("serial://spy:///dev/ttyACM0?file=log.txt&tick_s=1e-6")
    assert port == "spy:///dev/ttyACM0?file=log.txt" and opts == {"tick_s": "1e-6"}
    for bad in ("serial://", "serial:///dev/x?colour=red", "sim://"):
        with pytest.raises(UrlError):
            parse_serial_url(bad)
    ctx = DeviceContext(sensor_profile=PROFILE)
    for bad in ("serial:///dev/x?tick_s=abc", "serial:///dev/x?tick_s=0", "serial:///dev/x?address=x"):
        with pytest.raises(UrlError):
            sensor_from_url(bad, ctx)
    assert sensor_from_url("serial:///dev/x?tick_s=0.001", ctx).tick_s == 0.001


# --------------------------------------------------------------------------- faults


@pytest.mark.parametrize("kind, error", [("garbage", "garbage"), ("bitflip", "checksum"),
                                         ("truncate", "truncated")])
def test_resynchronises_after_each_fault_and_never_hands_out_a_bad_frame(emu, sensor, still,
                                                                         kind, error):
    frames = _decoded_frames(sensor)
    _frames_after(sensor, 5)
    for _ in range(3):
        emu.inject(kind, 30 if kind == "garbage" else None)
        _frames_after(sensor, 5)
    s = sensor.stats()
    assert s["errors"][error] == 3
    assert s["errors_total"] == 3
    assert len(frames) >= 15
    assert all(np.array_equal(raw, still.image) for raw in frames)  # nothing corrupted got out
    expected_drops = 0 if kind == "garbage" else 3  # a damaged frame is a missing frame
    assert s["dropped"] == expected_drops


def test_random_fault_stream_keeps_every_good_frame(still):
    plan = FaultPlan(rate=0.05, seed=3)
    with _emulate(still, 0.002, plan, profile=PROFILE) as emu2:
        with sensor_from_url(emu2.url, DeviceContext(sensor_profile=PROFILE)) as drv:
            got = _decoded_frames(drv)
            _frames_after(drv, 300)
            s = drv.stats()
            assert len(got) >= 300
            assert all(np.array_equal(raw, still.image) for raw in got)
            assert s["errors_total"] > 0
            sent_bad = emu2.faults_done["bitflip"] + emu2.faults_done["truncate"]
            # every bit flip and truncation cost one frame, nothing else went missing
            assert s["dropped"] <= sent_bad


def test_drop_counting_from_device_timestamps(emu, sensor):
    _frames_after(sensor, 5)
    emu.inject("drop", 7)
    _frames_after(sensor, 10)
    assert sensor.stats()["dropped"] == 7


def test_stale_frame_stops_safely_and_recovers(emu, sensor):
    _frames_after(sensor, 5)
    emu.inject("pause", 1.0)
    with pytest.raises(SafetyStop, match="ms old"):
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            sensor.latest()
            time.sleep(0.005)
    with pytest.raises(SafetyStop):
        sensor.check()
    assert wait_for(lambda: _fresh(sensor), 3.0)
    assert sensor.stats()["dropped"] > 0  # the device clock ran on through the pause


def _fresh(sensor: AgniSensor) -> bool:
    try:
        sensor.check()
        return True
    except SafetyStop:
        return False


def test_disconnect_is_a_clear_device_error(emu, sensor):
    _frames_after(sensor, 5)
    emu.inject("disconnect")
    with pytest.raises(DeviceError, match="port lost|ms old"):
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            sensor.latest()
            time.sleep(0.005)
    assert wait_for(lambda: sensor.stats()["lost"] is not None, 2.0)
    with pytest.raises(DeviceError, match="port lost"):
        sensor.latest()
    sensor.close()  # closing a lost sensor is quiet


def test_close_stops_the_stream_and_reopen_works(emu, still):
    drv = sensor_from_url(emu.url, DeviceContext(sensor_profile=PROFILE))
    drv.open()
    _frames_after(drv, 3)
    drv.close()
    assert wait_for(lambda: not emu.streaming)
    drv2 = sensor_from_url(emu.url, DeviceContext(sensor_profile=PROFILE))
    drv2.open()  # the emulator still streams nothing; the new driver sets it up again
    _frames_after(drv2, 3)
    assert np.array_equal(drv2.latest().raw, still.image)
    drv2.close()


def test_doctor_is_healthy_on_a_device_with_several_sensors_and_says_what_it_took():
    from rich.console import Console

    from tactcal.commands.doctor_sensor import print_sensor_report, sensor_health

    pattern = StillPattern(PROFILE, contact_mm=(6.0, -4.0), noise=0.0, onset_s=0.3)
    with _emulate(pattern, 0.004, profile=PROFILE, sensors=(IMU, (0x0200, 512)),
                  module_did=2) as emu2:
        r = sensor_health(emu2.url, 0.8, DeviceContext(sensor_profile=PROFILE))
    assert r["healthy"], r["problems"]
    assert r["errors_total"] == 0 and r["stats"]["other_board_frames"] > 0
    assert r["config"]["module_sensor_id"] == 2 and r["config"]["sensor_type_id"] is None
    x, y = r["contact"]["centroid_mm"]
    assert x == pytest.approx(6.0, abs=0.5) and y == pytest.approx(-4.0, abs=0.5)
    console = Console(record=True, width=200)
    print_sensor_report(r, console)
    text = console.export_text()
    assert "#2, board 0; type not checked: the profile names no sensor_type_id (this one is " \
           "0x0200)" in text and "frames of other sensors dropped" in text


# --------------------------------------------------------------------------- port permissions


class _Group:
    def __init__(self, name: str, members: list[str]) -> None:
        self.gr_name, self.gr_mem = name, members


def test_permission_denied_says_which_group_or_rule_to_check(tmp_path, monkeypatch):
    import pwd

    from tactcal.drivers.agni import portaccess

    port = tmp_path / "ttyACM7"
    port.write_bytes(b"")
    port.chmod(0o660)
    user = pwd.getpwuid(os.getuid()).pw_name
    monkeypatch.setattr(portaccess.os, "getgroups", lambda: [])
    monkeypatch.setattr(portaccess.grp, "getgrgid", lambda gid: _Group("dialout", []))
    advice = portaccess.permission_advice(str(port))
    assert f"mode 0660: add {user} to group dialout (sudo usermod -aG dialout {user}, then log " \
           "out and in again), or install a udev rule for the module's USB id" in advice
    monkeypatch.setattr(portaccess.grp, "getgrgid", lambda gid: _Group("dialout", [user]))
    assert "was added to group dialout but this login does not have it yet: log out and in " \
           "again" in portaccess.permission_advice(str(port))
    # the driver refuses before a run makes its files, in one line
    monkeypatch.setattr(portaccess.os, "access", lambda path, mode: False)
    drv = sensor_from_url(f"serial://{port}", DeviceContext(sensor_profile=PROFILE))
    with pytest.raises(DeviceError, match=rf"permission denied on {port}: .*group dialout"):
        drv.preflight()
    # and where the port opens after all (root, an ACL) but pyserial is refused: the same line
    import serial as pyserial

    def refused(*args, **kwargs):
        raise pyserial.SerialException(13, f"could not open port {port}: [Errno 13] Permission "
                                           f"denied: '{port}'")

    monkeypatch.setattr(pyserial, "serial_for_url", refused)
    with pytest.raises(DeviceError, match=rf"permission denied on {port}: .*group dialout"):
        drv.open()
