"""Sensor health (doctor's sensor half), ``tactcal sim sensor`` and ``tactcal bench parser``."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import time

import pytest
from rich.console import Console
from typer.testing import CliRunner

from tactcal.cli import _register, app
from tactcal.commands.doctor_sensor import print_sensor_report, sensor_health
from tactcal.drivers.agni.emulator import FaultPlan, StillPattern, start_emulated_sensor
from tactcal.errors import InputError
from tactcal.profile import load_sensor
from tactcal.registry import DeviceContext

# a generous stale limit: these tests are not about stalls, and a test process's garbage
# collector can pause every thread for tens of milliseconds
PROFILE = load_sensor("myrmex16").model_copy(
    update={"period_s": 0.002, "baseline_frames": 20, "max_frame_age_s": 0.5})
_register()


def _emulate(source, period_s, faults=None, **kwargs):
    """An emulator that rides out a stalled test process (a deep FIFO) instead of dropping."""
    kwargs.setdefault("max_backlog_s", 5.0)
    kwargs.setdefault("max_unread_bytes", 1 << 24)
    return start_emulated_sensor(source, period_s, faults, **kwargs)


def test_healthy_sensor_report_has_the_contract_keys():
    pattern = StillPattern(PROFILE, contact_mm=(6.0, -4.0), noise=1.0, onset_s=0.2)
    with _emulate(pattern, 0.002, profile=PROFILE) as emu:
        r = sensor_health(emu.url, 0.6, DeviceContext(sensor_profile=PROFILE))
    assert r["healthy"] is True, r["problems"]
    assert r["frames"] > 100
    assert r["rate_hz"] == pytest.approx(500.0, rel=0.01)
    assert r["checksum_errors"] == 0 and r["dropped"] == 0
    assert r["config"]["sensors"][0]["data_length"] == 512
    x, y = r["contact"]["centroid_mm"]
    assert x == pytest.approx(6.0, abs=0.5) and y == pytest.approx(-4.0, abs=0.5)
    json.dumps(r)  # JSON-ready as it is
    out = io.StringIO()
    print_sensor_report(r, Console(file=out, width=120))
    assert "sensor healthy" in out.getvalue() and "centroid x +6" in out.getvalue()


def test_doctors_table_shows_the_familys_own_rows(capsys):
    from tactcal.commands.doctor import _print

    with _emulate(StillPattern(PROFILE, contact_mm=None), 0.002, profile=PROFILE) as emu:
        r = sensor_health(emu.url, 0.3, DeviceContext(sensor_profile=PROFILE))
    assert "address_layout" not in r and r["stats"]["address_layout"]  # the family's, not ours
    _print({"healthy": r["healthy"], "sensor": r})
    text = capsys.readouterr().err
    # drivers/agni/doctor.py's rows: the module as it describes itself, its channel nibbles
    assert "protocol v" in text and "channel nibbles" in text and "frames refused" in text


def test_no_contact_gives_a_null_centroid():
    with _emulate(StillPattern(PROFILE, contact_mm=None), 0.002,
                               profile=PROFILE) as emu:
        r = sensor_health(emu.url, 0.2, DeviceContext(sensor_profile=PROFILE))
    assert r["healthy"] and r["contact"]["centroid_mm"] is None


def test_a_noisy_line_is_not_healthy():
    plan = FaultPlan(rate=0.05, seed=1)
    with _emulate(StillPattern(PROFILE), 0.002, plan, profile=PROFILE) as emu:
        r = sensor_health(emu.url, 0.4, DeviceContext(sensor_profile=PROFILE))
    assert r["healthy"] is False
    assert r["errors_total"] > 0
    assert any("framing errors" in p for p in r["problems"])


def test_a_wrong_timestamp_unit_is_caught():
    with _emulate(StillPattern(PROFILE), 0.002, profile=PROFILE) as emu:
        r = sensor_health(emu.url + "?tick_s=0.001", 0.7, DeviceContext(sensor_profile=PROFILE))
    assert r["healthy"] is False
    assert r["clock_ratio"] == pytest.approx(1000.0, rel=0.3)
    assert any("timestamp unit" in p for p in r["problems"])


def test_a_stall_is_reported_not_raised():
    with _emulate(StillPattern(PROFILE), 0.002, FaultPlan([(150, "pause", 1.0)]),
                               profile=PROFILE) as emu:
        r = sensor_health(emu.url, 1.5, DeviceContext(sensor_profile=PROFILE))
    assert r["healthy"] is False
    assert any("ms old" in p for p in r["problems"])


def test_no_device_is_reported_and_a_bad_url_raises():
    r = sensor_health("serial:///dev/does-not-exist-tactcal", 0.1,
                      DeviceContext(sensor_profile=PROFILE))
    assert r["healthy"] is False and "cannot open" in r["problems"][0]
    assert r["contact"]["centroid_mm"] is None and r["frames"] == 0
    with pytest.raises(InputError):
        sensor_health("serial:///dev/x?colour=red", 0.1, DeviceContext(sensor_profile=PROFILE))


def test_sim_sensor_command_serves_a_driver(tmp_path):
    url_file = tmp_path / "url"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from tactcal.cli import main; main()", "sim", "sensor", "--duration", "20",
         "--press-after", "0.1", "--path-file", str(url_file)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("agni:///dev/")  # the protocol's scheme; serial:// is its alias
        assert url_file.read_text().strip() == url
        r = sensor_health(url, 0.4, DeviceContext(sensor_profile=load_sensor("myrmex16").model_copy(
            update={"max_frame_age_s": 0.5})))
        assert r["frames"] > 0 and r["rate_hz"] == pytest.approx(250.0, rel=0.01)
        assert r["contact"]["found"] and r["checksum_errors"] == 0
    finally:
        proc.terminate()
        proc.wait(timeout=5)


def test_sim_sensor_rejects_bad_options():
    runner = CliRunner()
    res = runner.invoke(app, ["sim", "sensor", "--fault", "explode@3", "--duration", "0.1"])
    assert res.exit_code != 0 and isinstance(res.exception, InputError)
    res = runner.invoke(app, ["sim", "sensor", "--source", "tv", "--duration", "0.1"])
    assert isinstance(res.exception, InputError)


def test_bench_parser_reports_multiples_of_the_sensor_rate():
    runner = CliRunner()
    t0 = time.monotonic()
    res = runner.invoke(app, ["bench", "parser", "--frames", "300", "--chunk", "520",
                              "--chunk", "4096", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout[res.stdout.index("{"):])
    assert [p["chunk_bytes"] for p in data["parser"]] == [520, 4096]
    assert all(p["frames"] == 300 and p["fps"] > 0 for p in data["parser"])
    assert data["features"]["contact_fraction"] == 1.0
    assert data["sensor_rate_hz"] == 1900.0
    assert time.monotonic() - t0 < 30


def test_bench_parser_with_other_sensors_counts_only_the_modules_frames():
    res = CliRunner().invoke(app, ["bench", "parser", "--frames", "300", "--chunk", "4096",
                                   "--other-sensors", "2", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout[res.stdout.index("{"):])
    assert data["other_sensors"] == 2 and data["parser"][0]["frames"] == 300
    bad = CliRunner().invoke(app, ["bench", "parser", "--other-sensors", "9"])
    assert isinstance(bad.exception, InputError) and "--other-sensors" in str(bad.exception)
