"""``calibrate --sim --seed 1`` and ``calibrate --replay`` of its recording write the bytes they
wrote before: a change of the house (folders, device families, names) must not move a digit.

The digests are of the tool-frame file in two parts, the frame (up to its quality) and the
quality (up to the provenance, which holds the time and the paths), and of the ``--json``
answer without its wall time and paths. A change that is meant to
move the numbers (an estimator's, the simulated world's) updates them here and says so in its
commit. They last moved with the batch fit's taxel pitch and the delay fitted in the pad's plane
(cd714cc, da7bd0e: the frame's digits), the plain-loop IK step (9608b1a: the online
estimate's last digits) and the grasp test's candidate splits (c2f7e5a: the quality's
consistency figures) and active exploration (the run's motions chosen by what they teach: every
digit) and the retreat covering its whole distance (the answers' robot time; the frame as it
was), and a phase's clock starting when the mode switch before it is done (the answers' phase
durations; the frame as it was), and the grasp test under two models of the sensor's delay
and the pitch scale, each at half the false-alarm rate (the quality's consistency figures);
the device families and the stage folders left them as they were.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pytest
import yaml

FRAME = "0f058be47af03f3e84a111938af6b47cad431c783715bdc740782e1637a662ed"
QUALITY = "47359927bfd99e0a30cc8388127bf3695a0f78e19b107ba9d84ae63af013a064"
SIM_JSON = "6ce47a977cee32cfceb950d5485847234089e3fb1e9b53ae2228eecc8e31ea11"
REPLAY_JSON = "322c1a27cef3ea7a92d271de8caa052f725c279b34c17348c4d5a3e66c9badb2"
# what differs from one run to the next, or with the machine's paths
UNSTABLE = {"wall_time_s", "output", "recording", "replay", "tactcal_version"}


def _digests(text: str) -> tuple[str, str]:
    """(the frame's, the quality's) digest of a tool-frame file's text."""
    quality, provenance = text.index("\nquality:") + 1, text.index("\nprovenance:") + 1
    return (hashlib.sha256(text[:quality].encode()).hexdigest(),
            hashlib.sha256(text[quality:provenance].encode()).hexdigest())


def _json_digest(answer: dict) -> str:
    kept = {k: v for k, v in answer.items() if k not in UNSTABLE}
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()


def _tactcal(*args: str, cwd) -> dict:
    r = subprocess.run([sys.executable, "-c", "from tactcal.cli import main; main()", *args,
                        "--json"], capture_output=True, text=True, timeout=900, cwd=cwd)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("pinned")
    sim = _tactcal("calibrate", "--sim", "--seed", "1", "-o", str(d / "sim.yaml"),
                   "--record", str(d / "sim.mcap"), cwd=d)
    replay = _tactcal("calibrate", "--replay", str(d / "sim.mcap"), "-o", str(d / "replay.yaml"),
                      cwd=d)
    return d, sim, replay


def test_the_simulated_run_writes_the_pinned_frame(runs):
    d, sim, _ = runs
    text = (d / "sim.yaml").read_text()
    assert _digests(text) == (FRAME, QUALITY), text
    assert _json_digest(sim) == SIM_JSON, sim
    provenance = yaml.safe_load(text)["provenance"]
    assert provenance["simulation"] == {"seed": 1, "noise": "realistic", "sim_tool": None}
    assert provenance["devices"] == {"robot": "sim://", "sensor": "sim://"}


def test_its_replay_writes_the_same_frame(runs):
    d, _, replay = runs
    text = (d / "replay.yaml").read_text()
    assert _digests(text) == (FRAME, QUALITY), text
    assert _json_digest(replay) == REPLAY_JSON, replay


def test_a_changed_digit_changes_the_digest(runs):
    d, _, _ = runs
    text = (d / "sim.yaml").read_text()
    head, tail = text.split("translation_m: [0.", 1)
    moved = head + "translation_m: [0." + tail[:5] + str((int(tail[5]) + 1) % 10) + tail[6:]
    assert _digests(moved)[0] != _digests(text)[0]
    assert _digests(moved)[1] == _digests(text)[1]
    assert _digests(text.replace("time_utc:", "time_utc: 'later' #")) == _digests(text)
