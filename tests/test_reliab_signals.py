"""SIGQUIT (Ctrl-\\), SIGUSR1 and SIGUSR2 end a run in the same safe stop as Ctrl-C.

Their default action ends the process at once: no hold, no message, no recording footer.
In process, each becomes the one stop request with its exit code and words; against a real
run (a subprocess, as tests/test_stop_signals.py does for the others), SIGQUIT ends in the
safe stop with the recording whole.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tactcal.recording import open_session
from tactcal.run.stopsignals import StopRequest, stop_on_signals

ENTRY = [sys.executable, "-c", "from tactcal.cli import main; main()"]
CASES = {signal.SIGQUIT: (131, "Ctrl-\\ (SIGQUIT)"), signal.SIGUSR1: (138, "SIGUSR1"),
         signal.SIGUSR2: (140, "SIGUSR2")}


@pytest.mark.parametrize("sig", list(CASES))
def test_each_signal_is_one_stop_request_with_its_code_and_words(sig):
    code, words = CASES[sig]
    with pytest.raises(StopRequest) as exc:
        with stop_on_signals():
            os.kill(os.getpid(), sig)
            time.sleep(1.0)  # the handler runs at the next bytecode
    assert exc.value.exit_code == code and words in exc.value.what
    assert signal.getsignal(sig) is signal.SIG_DFL  # given back after the block


def _run_and_signal(args: list[str], cwd: Path, sig: int, mark: str) -> tuple[int, str]:
    proc = subprocess.Popen([*ENTRY, *args], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    seen = threading.Event()

    def read() -> None:
        for line in proc.stderr:
            lines.append(line)
            if mark in line:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        t_end = time.monotonic() + 180
        while not seen.wait(0.1):
            assert proc.poll() is None, "".join(lines)
            assert time.monotonic() < t_end, "".join(lines)
        time.sleep(0.1)  # inside the phase, the arm moving
        proc.send_signal(sig)
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=5)
    return code, " ".join("".join(lines).split())


@pytest.mark.parametrize("sig", [signal.SIGQUIT,
                                 pytest.param(signal.SIGUSR1, marks=pytest.mark.slow)])
def test_a_calibration_ends_in_a_safe_stop_on_the_signal(tmp_path, sig):
    code, err = _run_and_signal(["calibrate", "--sim", "-o", "tool.yaml", "--record",
                                 "run.mcap"], tmp_path, sig, "EP1:")
    want, words = CASES[sig]
    assert code == want, err
    assert words in err and "monitor mode" in err and "Traceback" not in err, err
    s = open_session(tmp_path / "run.mcap")  # whole: every chunk and the footer
    assert s.complete and s.n_ticks > 100
    faults = [e.text for e in s.events() if e.kind == "fault"]
    assert faults and words in faults[0]
    stops = [e for e in s.events() if e.kind == "safe_stop"]
    assert len(stops) == 1 and stops[0].data["mode"] == "monitor"
    assert not (tmp_path / "tool.yaml").exists()
