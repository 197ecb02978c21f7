"""The default sessions folder keeps a bounded history and never loses the last run's
recording, another run's recording in progress, or a file that is not one of its own."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from tactcal.commands.common import print_recording
from tactcal.recording import sessions


def _rec(folder: Path, name: str, age_s: float) -> Path:
    p = folder / name
    p.write_bytes(b"x")
    t = time.time() - age_s
    os.utime(p, (t, t))
    return p


def test_prune_keeps_the_newest(tmp_path: Path) -> None:
    old = [_rec(tmp_path, f"20261201-10000{i}-calibrate.mcap", 3600 * (10 - i)) for i in range(5)]
    mine = _rec(tmp_path, "my-run.mcap", 99999)  # a --record name: not ours to remove
    current = _rec(tmp_path, "20261222-080000-verify.mcap", 0)
    removed = sessions.prune(tmp_path, current, keep=3)
    assert sorted(removed) == old[:3]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [old[3].name, old[4].name, current.name, mine.name])


def test_prune_never_removes_the_current_or_a_busy_recording(tmp_path: Path) -> None:
    # the clock says the current run is the oldest (a clock set back): still kept
    current = _rec(tmp_path, "20261222-080000-calibrate.mcap", 5000)
    busy = _rec(tmp_path, "20261222-080001-calibrate-2.mcap", 10)  # another run writing it
    other = _rec(tmp_path, "20261222-080002-calibrate.mcap", 1000)
    assert sessions.prune(tmp_path, current, keep=1) == [other]  # the newest is the busy one
    assert current.exists() and busy.exists()
    assert sessions.prune(tmp_path, current, keep=0) == []  # 0 keeps all


@pytest.mark.parametrize("text,keep", [("", sessions.DEFAULT_KEEP), ("0", 0), (" 5 ", 5)])
def test_keep_count(monkeypatch, text: str, keep: int) -> None:
    monkeypatch.setenv(sessions.KEEP_VAR, text)
    assert sessions.keep_count() == keep


@pytest.mark.parametrize("text", ["-1", "many", "1e3", "100001"])
def test_a_bad_keep_count_is_refused_before_the_run(monkeypatch, capsys, text: str) -> None:
    from conftest import run_cli

    monkeypatch.setenv(sessions.KEEP_VAR, text)
    code, out, err = run_cli(monkeypatch, capsys, "calibrate", "--sim")
    assert code == 2 and f"tactcal: error: {sessions.KEEP_VAR}={text!r}" in err
    assert "recording:" not in err


def test_the_end_of_a_run_trims_the_default_folder_only(monkeypatch, capsys,
                                                        tmp_path: Path) -> None:
    folder = tmp_path / "sessions"
    folder.mkdir()
    monkeypatch.setenv("TACTCAL_SESSION_DIR", str(folder))
    monkeypatch.setenv(sessions.KEEP_VAR, "2")
    old = [_rec(folder, f"20261201-10000{i}-calibrate.mcap", 3600 * (5 - i)) for i in range(3)]
    current = _rec(folder, "20261222-080000-calibrate.mcap", 0)
    print_recording(str(current), None)
    assert not old[0].exists() and not old[1].exists() and old[2].exists() and current.exists()
    err = capsys.readouterr().err
    assert f"recording: {current}" in err and "removed the 2 oldest recording(s)" in err
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    others = [_rec(elsewhere, f"20261201-10000{i}-calibrate.mcap", 3600) for i in range(4)]
    print_recording(str(_rec(elsewhere, "20261222-090000-calibrate.mcap", 0)), None)
    assert all(p.exists() for p in others)  # --record into another folder: left alone
