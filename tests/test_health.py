"""The health checks as a library (tactcal.health): typed figures and verdicts, no typer."""

from __future__ import annotations

import json
import socket

import numpy as np

from tactcal.health.check import Status
from tactcal.health.robot import RobotHealth, check_robot, margin_checks
from tactcal.health.sensor import SensorHealth, check_sensor
from tactcal.kinematics import ArmModel
from tactcal.profile import load_robot, load_sensor
from tactcal.registry import DeviceContext

RP, SP = load_robot("lwr4plus"), load_sensor("myrmex16")


def test_a_simulated_robot_is_healthy_with_typed_figures():
    h = check_robot("sim://", 0.2, DeviceContext(RP, SP))
    assert isinstance(h, RobotHealth) and h.healthy and h.linked
    assert h.packets > 0 and h.cycle_s == RP.cycle_s
    assert h.q_rad.shape == (7,) and np.allclose(h.q_rad, RP.home_q, atol=1e-3)
    assert np.allclose(h.g_T_e, ArmModel(RP).fk(h.q_rad))
    assert not [c for c in h.checks if c.status is Status.FAIL]
    d = h.as_dict()
    assert d["healthy"] is True and d["q_deg"] == [float(v) for v in np.degrees(h.q_rad)]
    json.dumps(d)


def test_a_robot_that_never_answers_is_a_failed_link_check_not_an_exception():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    h = check_robot(f"fri://127.0.0.1:{port}?krc=127.0.0.1&timeout=0.3", 0.2,
                    DeviceContext(RP, SP))
    assert not h.healthy and not h.linked and h.packets == 0
    assert [c.name for c in h.checks] == ["link"] and h.checks[0].status is Status.FAIL
    assert "tactcal_fri.src" in h.problems[0]
    assert "warnings" not in h.as_dict() and h.as_dict()["state"] == "no link"


def test_a_joint_inside_its_margin_is_a_warning_with_its_depth():
    q = np.array(RP.home_q, float)
    q[3] = ArmModel(RP).limits.lower[3] - np.radians(2.0)
    (c,) = margin_checks(q, RP)
    assert c.status is Status.WARN and c.name == "joint 4 limit margin"
    assert abs(np.degrees(c.value) - 2.0) < 1e-9
    assert "jog joint 4 out of its limit by 2.0 deg" in c.advice


def test_a_simulated_sensor_streams_but_its_timing_is_not_checked():
    h = check_sensor("sim://", 0.2, DeviceContext(RP, SP))
    assert isinstance(h, SensorHealth) and h.healthy and h.opened
    assert h.frames > 0 and h.expected_rate_hz == round(1 / SP.period_s, 2)
    assert h.baseline is not None and h.baseline.n_saturated == 0
    (timing,) = [c for c in h.checks if c.name == "frame rate"]
    assert timing.status is Status.WARN and "does not time its stream" in timing.advice
    assert h.warnings == [timing.advice] and h.as_dict()["warnings"] == h.warnings


def test_a_missing_port_is_a_failed_link_check():
    h = check_sensor("serial:///dev/does-not-exist-tactcal", 0.1, DeviceContext(sensor_profile=SP))
    assert not h.healthy and not h.opened and h.frames == 0
    assert h.checks[0].name == "link" and "cannot open" in h.checks[0].advice
    assert "config" not in h.as_dict() and h.as_dict()["contact"]["centroid_mm"] is None
