"""SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1 and SIGUSR2 all lead to the same safe stop.

The first of these signals becomes one :class:`StopRequest`, a
``KeyboardInterrupt``: every place that already brings the arm to a safe stop
on Ctrl-C (:meth:`tactcal.run.loop.TickLoop._execute`, the FRI driver's hold, the
recording's close) handles the others the same way. Later signals only say
that the stop is under way: a second Ctrl-C must not cut the stop or the
recording's footer short (SIGKILL still ends the process at once).

Where it is raised matters. An exception raised by a handler lands in whatever
Python code runs then, and code called back from C (numba's compiled kernels
unpickling a constant, for one) turns it into a ``SystemError`` that no safe
stop catches. So while the arm is driven, and while the run closes its devices
and recording, the handler only notes the signal (:class:`deferred`); the
control loop raises it at a safe point, the start of its next tick
(:func:`poll`, at most one cycle later). Elsewhere (start-up, the estimation,
saving) the handler raises at once, and the CLI recognises a stop request
wrapped in another error.

The handlers are installed even where SIGINT was inherited as ignored (a
script's background job gets it so, and could then not be stopped with
``kill -INT``). SIGHUP inherited as ignored is left alone: that is ``nohup``,
an explicit wish that the run survive its terminal.

Exit codes after the stop: 128 + the signal's number, as a shell reports a
process killed by it (130 SIGINT, 143 SIGTERM, 129 SIGHUP, 131 SIGQUIT, 138 SIGUSR1, 140
SIGUSR2).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from tactcal.errors import TactcalError

# every signal whose default action ends the process and that a person or a script sends
# (SIGQUIT is Ctrl-\; SIGUSR1/2 end a process whose code does not handle them): each ends
# the run in the same safe stop, never at once without a hold, a message or the footer
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1,
                signal.SIGUSR2)

_WHAT = {
    signal.SIGINT: "interrupted by Ctrl-C (SIGINT)",
    signal.SIGTERM: "stopped by SIGTERM",
    signal.SIGHUP: "stopped by SIGHUP (the terminal closed)",
    signal.SIGQUIT: "stopped by Ctrl-\\ (SIGQUIT)",
    signal.SIGUSR1: "stopped by SIGUSR1",
    signal.SIGUSR2: "stopped by SIGUSR2",
}


class StopRequest(KeyboardInterrupt):
    """The operator (or the system) asked the run to stop with ``signum``."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    @property
    def what(self) -> str:
        return _WHAT.get(self.signum, f"stopped by signal {self.signum}")


def what_stopped(exc: KeyboardInterrupt) -> tuple[str, int]:
    """(what happened, exit code) of a stop request or a plain Ctrl-C."""
    if isinstance(exc, StopRequest):
        return exc.what, exc.exit_code
    return _WHAT[signal.SIGINT], 128 + signal.SIGINT


class _Handler:
    def __init__(self) -> None:
        self.first: int | None = None
        self.deferring = False  # inside deferred(): note the signal, raise it afterwards
        self.raised = False

    def __call__(self, signum: int, _frame: object) -> None:
        if self.first is None:
            self.first = signum
            if not self.deferring:
                self.raised = True
                raise StopRequest(signum)
        # a handler must not take locks the main thread may hold (the console's): raw write
        os.write(2, f"tactcal: {signal.Signals(signum).name} received; stopping safely first "
                    "(the arm is being held, the recording closed)\n".encode())


_active: _Handler | None = None


def poll() -> None:
    """A safe point inside a :class:`deferred` block: raise the stop noted meanwhile (once)."""
    h = _active
    if h is not None and h.first is not None and not h.raised:
        h.raised = True
        raise StopRequest(h.first)


def stop_in(exc: BaseException) -> StopRequest | None:
    """The stop request an error was raised from, if any (a handler's exception that C code
    wrapped into another one). Not through one of our own errors: an error raised while
    one of those was handled (a safe stop's clean-up failing) is that error, not the stop."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, StopRequest):
            return exc
        if isinstance(exc, TactcalError):
            return None
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


class deferred:  # used as a plain block, like contextlib's
    """A block no stop signal interrupts at a random point (driving the arm, closing the
    devices and the recording): a signal that comes meanwhile is raised by :func:`poll`
    or after the block, unless the block ends in an error of its own, which then goes on
    (the run was ending anyway; its message is the one to see)."""

    def __enter__(self) -> None:
        self._handler = _active
        self._was = self._handler.deferring if self._handler else False
        if self._handler is not None:
            self._handler.deferring = True

    def __exit__(self, exc_type: type | None, *_: object) -> None:
        h = self._handler
        if h is None:
            return
        h.deferring = self._was
        # an error already on its way out (this block sits in a ``finally``, the run's close
        # after a safety stop) is the message to see: raising now would replace it
        ending = exc_type is not None or sys.exc_info()[0] is not None
        if not ending and not self._was and h.first is not None and not h.raised:
            h.raised = True
            raise StopRequest(h.first)


@contextmanager
def stop_on_signals() -> Iterator[_Handler]:
    """Within this block each of STOP_SIGNALS raises one :class:`StopRequest` (main thread
    only; elsewhere the block changes nothing). The previous handlers come back after it.
    Yields the handler: its ``first`` is the signal that came first (None: none)."""
    global _active
    handler = _Handler()
    if threading.current_thread() is not threading.main_thread():
        yield handler
        return
    outer, _active = _active, handler
    old: dict[int, object] = {}
    for sig in STOP_SIGNALS:
        previous = signal.getsignal(sig)
        if sig == signal.SIGHUP and previous == signal.SIG_IGN:
            continue  # nohup: the operator wants the run to outlive the terminal
        old[sig] = previous
        signal.signal(sig, handler)
    try:
        yield handler
    finally:
        _active = outer
        for sig, previous in old.items():
            signal.signal(sig, signal.SIG_DFL if previous is None else previous)


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> bool:
    """Have the kernel send ``sig`` to this process when its parent dies (Linux
    ``prctl(PR_SET_PDEATHSIG)``), even on SIGKILL of the parent, which runs no clean-up.

    Returns False if the parent is already gone (it died before the request took
    effect) or is not ``parent_pid``; the caller then stops by itself. Elsewhere than on
    Linux only that check is made: the caller must also watch :func:`parent_alive`.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl: parent_alive() still catches it, a little later
    return parent_alive(parent_pid)


def parent_alive(parent_pid: int) -> bool:
    """Our parent is still ``parent_pid`` (an orphan is re-parented to init or a reaper)."""
    return os.getppid() == parent_pid
