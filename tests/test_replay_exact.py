"""A recording driven again through every replay path gives the live run's result, bit for bit.

The calibration recording holds a teach-in and every primitive of the default procedure
(settle, EP1, goto, EP3 with the motions active exploration chose from the data, EP2, retreat:
replay must choose them again); the verify recording a teach-in, a pivot and the tracking
square. Each is made by the command line and replayed by the command line, so the whole chain
(recording set-up, the replay drivers' states outside the ticks, the tick loop, the
estimators) is under test.
"""

from __future__ import annotations

import json

import pytest
from _verify_helpers import run_cli

from tactcal.recording import open_session
from tactcal.result.toolframe import load

SEED = 2


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    d = tmp_path_factory.mktemp("exact")
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "from tactcal.cli import main; main()",
                        "calibrate", "--sim", "--seed", str(SEED), "--json", "-o",
                        str(d / "live.yaml"), "--record", str(d / "live.mcap")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return d, json.loads(r.stdout)


def test_the_recording_holds_a_teach_in_and_every_primitive(live):
    d, _ = live
    session = open_session(d / "live.mcap")
    started = {e.text for e in session.events() if e.kind == "phase_start"}
    assert {"teach_in", "settle", "ep1", "goto", "ep3", "ep2", "retreat"} <= started
    ep3 = next(e for e in session.events() if e.kind == "phase_end" and e.text == "ep3")
    assert ep3.data["decisions"], "the recording keeps what was chosen, and why"


def test_replay_drivers_reproduce_the_live_frame(live, capsys):
    d, out = live
    code, stdout, err = run_cli(["calibrate", "--robot", f"replay://{d / 'live.mcap'}",
                                 "--sensor", f"replay://{d / 'live.mcap'}", "--json",
                                 "-o", str(d / "drivers.yaml"), "--record",
                                 str(d / "drivers.mcap")], capsys)
    assert code == 0, err
    again = json.loads(stdout)
    assert again["ticks"] == out["ticks"]
    assert again["phases"] == out["phases"]
    a, b = load(d / "live.yaml"), load(d / "drivers.yaml")
    assert a.T.tobytes() == b.T.tobytes()
    assert a.covariance.tobytes() == b.covariance.tobytes()
    # the replayed run decided as the live one did: the same commands, tick for tick
    assert again["replay"]["max_command_diff_rad"] == 0.0
    assert again["replay"]["ticks_left"] == 0 and again["replay"]["mode_mismatches"] == 0


def test_offline_reestimation_reproduces_the_live_frame(live, capsys):
    d, _ = live
    code, _, err = run_cli(["calibrate", "--replay", str(d / "live.mcap"),
                            "-o", str(d / "offline.yaml")], capsys)
    assert code == 0, err
    a, b = load(d / "live.yaml"), load(d / "offline.yaml")
    assert a.T.tobytes() == b.T.tobytes()
    assert a.covariance.tobytes() == b.covariance.tobytes()


def test_replay_drivers_reproduce_a_verify_verdict(live, capsys):
    d, _ = live
    rec = d / "verify.mcap"
    keys = ("passed", "pivot_drift_mm", "tracking_error_mm", "tracking_rms_mm", "chain_error_mm",
            "pivot", "tracking", "chain", "ticks")
    code, stdout, err = run_cli(["verify", str(d / "live.yaml"), "--sim", "--seed", str(SEED),
                                 "--json", "--record", str(rec)], capsys)
    assert code in (0, 1), err
    first = json.loads(stdout)
    code2, stdout, err = run_cli(["verify", str(d / "live.yaml"), "--robot", f"replay://{rec}",
                                  "--sensor", f"replay://{rec}", "--json",
                                  "--record", str(d / "verify2.mcap")], capsys)
    assert code2 == code, err
    again = json.loads(stdout)
    for key in keys:
        assert again[key] == first[key], key
    # the checks on the arm; the simulation adds its truth checks, which a replay has not
    assert again["checks"] == [c for c in first["checks"] if not c["name"].startswith("truth")]
