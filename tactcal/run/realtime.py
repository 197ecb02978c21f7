"""Real-time scheduling for the thread that answers the robot's cycle.

At a 1 ms FRI cycle a thread of ordinary priority is preempted often enough
(another process, a kernel worker) to miss more than one answer in a thousand;
under ``SCHED_FIFO`` it runs as soon as its packet arrives. The kernel's
real-time throttle (``/proc/sys/kernel/sched_rt_runtime_us``) still leaves
the rest of the machine a share of every second, and the thread blocks on its
socket between packets, so it cannot lock the machine up.

Linux applies the policy per thread: call :func:`enter_realtime` from the
thread that runs the loop, and :func:`leave_realtime` when it is done.
"""

from __future__ import annotations

import os
import sys

MAX_PRIORITY = 99


def enter_realtime(priority: int) -> tuple[bool, str]:
    """Run the calling thread under SCHED_FIFO at ``priority`` (1..99).

    Returns (done, message); the message says why not, for the operator.
    """
    if not 1 <= priority <= MAX_PRIORITY:
        raise ValueError(f"real-time priority {priority}: must be in 1..{MAX_PRIORITY}")
    if not hasattr(os, "sched_setscheduler"):
        return False, f"real-time priority is not available on {sys.platform}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return False, ("no permission for real-time priority: run as a user with an rtprio "
                       "limit (/etc/security/limits.conf) or CAP_SYS_NICE")
    except OSError as exc:
        return False, f"real-time priority refused ({exc.strerror or exc})"
    return True, f"SCHED_FIFO priority {priority}"


def leave_realtime() -> None:
    """Back to ordinary scheduling for the calling thread (never fails loudly)."""
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def is_realtime() -> bool:
    return hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) == os.SCHED_FIFO
