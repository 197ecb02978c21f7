"""The recording's writer in a child process (``python -m tactcal.recording.writer_process``).

Encoding a run's messages costs about a third of the CPU the control loop does, and a writer
thread holds the interpreter lock the loop needs while it encodes. A child process does
the same writing (:class:`tactcal.recording.writer.Writing`, the same bytes) on the other
core. The recorder's thread hands it what the run enqueued, pickled in batches, through
its standard input; the child says how its recording stands (its
:class:`~tactcal.recording.writer.WriterState`: the name taken, a failure, done) through a
pipe of its own. A length-prefixed pickle frames each message both ways.

The child has a session of its own, and ignores the stop signals: a Ctrl-C at the terminal
reaches the run only, and a stop sent to all of a service's processes leaves the child
writing while the run stops safely and then closes the recording. A child that ends before
the run closes it is a failure of the recording, said at close with what was lost; a run
that dies leaves the child its input's end, on which it closes the file as it would at
close.
"""

from __future__ import annotations

import os
import pickle
import queue
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

_LEN = struct.Struct("<I")
_SEND_PAUSE_S = 0.02  # between batches: about fifty writes a second, not one a tick
_BATCH = 1024  # items a batch holds at most


class NoWriterProcess(Exception):
    """No child could be started (or its settings do not pickle): write in this process."""


def _frame(obj: object) -> bytes:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return _LEN.pack(len(data)) + data


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _read_exactly(fd: int, n: int) -> bytes | None:
    parts, left = [], n
    while left:
        part = os.read(fd, min(left, 1 << 20))
        if not part:
            return None  # the other end closed (mid-frame: what it was writing is lost)
        parts.append(part)
        left -= len(part)
    return b"".join(parts)


def _read_frame(fd: int) -> object | None:
    head = _read_exactly(fd, _LEN.size)
    if head is None:
        return None
    data = _read_exactly(fd, _LEN.unpack(head)[0])
    return None if data is None else pickle.loads(data)


class WriterProcess:
    """The run's side of a writer process: :meth:`feed` (the recorder's thread) sends what
    the run enqueues, :meth:`finish` waits for the child once the feed has sent the close."""

    def __init__(self, fd: int, config: dict, items: queue.SimpleQueue) -> None:
        from tactcal.recording.writer import WriterState

        self.state = WriterState(config["target"])
        self._tmp = Path(config["tmp"])
        self._interval = config["flush_interval_s"]
        self._items = items
        try:
            self._config = _frame(config)
        except (pickle.PicklingError, TypeError, AttributeError) as exc:
            raise NoWriterProcess(str(exc)) from None
        status_r, status_w = os.pipe()
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "tactcal.recording.writer_process", str(fd), str(status_w)],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                pass_fds=(fd, status_w), start_new_session=True)
        except OSError as exc:
            os.close(status_r)
            raise NoWriterProcess(str(exc)) from None
        finally:
            os.close(status_w)
        os.close(fd)  # the child's now
        self._status = status_r
        self._done = False

    def feed(self) -> None:
        """Send the settings, then the run's items in batches, up to and with the close."""
        pipe = self._proc.stdin
        assert pipe is not None
        try:
            alive = self._send(pipe.fileno(), self._config)
            get = self._items.get
            while True:
                batch = [get()]
                while len(batch) < _BATCH:
                    try:
                        batch.append(get(block=False))
                    except queue.Empty:
                        break
                closing = any(item[0] == "close" for item in batch)
                if alive:
                    alive = self._send_batch(pipe.fileno(), batch)
                self._poll()
                if closing:
                    break
                time.sleep(_SEND_PAUSE_S)
        finally:  # whatever happened here, the child's input ends: it closes the file
            try:
                pipe.close()
            except OSError:
                pass

    def _send_batch(self, fd: int, batch: list[tuple]) -> bool:
        try:
            data = _frame(batch)
        except Exception as exc:  # a record that does not pickle: nothing after it is sent
            if self.state.failure is None:
                self.state.failure = (f"a record could not be handed to its writer process "
                                      f"({type(exc).__name__}: {exc}): the file holds the run "
                                      "up to that point")
            return False
        return self._send(fd, data)

    def _send(self, fd: int, data: bytes) -> bool:
        try:
            _write_all(fd, data)
            return True
        except OSError:  # the child has ended: the run goes on, close() says what was lost
            if self.state.failure is None:
                self.state.failure = "its writer process ended before the run did"
            return False

    def _poll(self) -> None:
        while select.select([self._status], [], [], 0)[0]:
            if not self._said():
                break

    def _said(self) -> bool:
        """Take one report of the child's; False at the end of its reports."""
        said = _read_frame(self._status)
        if said is None:
            return False
        assert isinstance(said, dict)
        self._done = bool(said.pop("done"))
        ours = self.state.failure  # a report sent before the child ended does not undo it
        for key, value in said.items():
            setattr(self.state, key, value)
        self.state.failure = self.state.failure or ours
        return True

    def finish(self) -> KeyboardInterrupt | None:
        """After the feed ended: the child's last reports and its end. A stop signal meanwhile
        is returned, to be raised once the recording is closed."""
        stop: KeyboardInterrupt | None = None
        while True:
            try:
                while self._said():
                    pass
                self._proc.wait()
                break
            except KeyboardInterrupt as exc:  # the footer first, then the stop
                stop = exc
        os.close(self._status)
        if not self._done:
            self._ended_early()
        return stop

    def _ended_early(self) -> None:
        rc = self._proc.returncode
        how = f"signal {signal.Signals(-rc).name}" if rc < 0 else f"exit code {rc}"
        st = self.state
        if not st.published:  # no tick written yet: nothing of the run to keep
            self._tmp.unlink(missing_ok=True)
            st.path = None
            st.failure = (f"its writer process ended ({how}) before it wrote the run's first "
                          "tick: nothing was recorded")
            return
        st.failure = (f"its writer process ended ({how}) before the run closed it: the file "
                      f"holds the run up to the writer's last flush (at most {self._interval:g} s "
                      "before it ended), without its footer (read it with --partial); the rest "
                      "of the run is not recorded")


def main(argv: list[str]) -> int:
    """The child: write the recording the settings on standard input describe."""
    # the stop signals a run stops safely on (tactcal.run.stopsignals), sent to a whole
    # service's processes at once, say: the run stops first, then ends our input
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1,
                signal.SIGUSR2):
        signal.signal(sig, signal.SIG_IGN)
    fd, status_fd = int(argv[0]), int(argv[1])
    config = _read_frame(0)
    if config is None:  # the run ended before it sent the settings
        return 0
    assert isinstance(config, dict)
    from tactcal.recording.writer import WriterState, Writing

    def report(state: WriterState, done: bool = False) -> None:
        try:
            _write_all(status_fd, _frame({**state.said(), "done": done}))
        except OSError:  # the run has gone: the file is still closed properly
            pass

    try:
        writing = Writing(os.fdopen(fd, "wb"), report=report, **config)
    except Exception as exc:  # said at close, as a failure of the recording
        Path(config["tmp"]).unlink(missing_ok=True)
        state = WriterState(config["target"])
        state.path, state.failure = None, f"{type(exc).__name__}: {exc}"
        report(state, done=True)
        return 1
    items: queue.SimpleQueue = queue.SimpleQueue()

    def read() -> None:
        try:
            while (batch := _read_frame(0)) is not None:
                for item in batch:  # type: ignore[attr-defined]
                    items.put(item)
        except Exception as exc:  # never a writer left waiting: the failure, then the close
            items.put(("unreadable", f"{type(exc).__name__}: {exc}"))
        finally:
            items.put(("close",))  # the run closed (or died): close the file as at close

    threading.Thread(target=read, name="tactcal-recorder-input", daemon=True).start()
    writing.run(items.get)
    report(writing, done=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
