"""``tactcal sim cell`` as another computer: a child process, its first line (the URLs it
serves, and the truth where it prints it) read, its stderr kept for a failure's message.

A robot family whose driver blocks the interpreter while it waits for the robot (pylibfranka
holds the lock in libfranka's receive) is never served by an emulator in the test's own
process, so the contract suite and the FR3 tests both start their cells here.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading

ENTRY = [sys.executable, "-c", "from tactcal.cli import main; main()"]


class CellProcess:
    """``tactcal sim cell ARGS...`` running; ``hello`` is the first line it printed."""

    def __init__(self, *args: str, what: str = "the cell") -> None:
        self.proc = subprocess.Popen([*ENTRY, "sim", "cell", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.err: list[str] = []
        threading.Thread(target=lambda: self.err.extend(self.proc.stderr), daemon=True).start()
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait(timeout=30)
            raise AssertionError(f"{what} did not start: " + "".join(self.err))
        self.hello: dict = json.loads(line)
        self.final: dict = {}

    @property
    def url(self) -> str:
        return self.hello["robot_url"]

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        """Gone at once, as a pulled cable."""
        if self.alive:
            self.proc.kill()
        self.proc.wait(timeout=30)

    def stop(self, timeout_s: float = 60.0) -> dict:
        """Ctrl-C, as an operator's; the last line it printed (its final statistics), if any."""
        if self.alive:
            self.proc.send_signal(signal.SIGINT)
            try:
                out, _ = self.proc.communicate(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.kill()
                return self.final
            lines = [ln for ln in out.splitlines() if ln.strip()]
            self.final = json.loads(lines[-1]) if lines else {}
        return self.final
