"""Kernel receive time stamps on a UDP socket (SO_TIMESTAMPNS).

The kernel notes when each datagram arrived, before any process is woken, so
a late answer can be told from a late reader: the emulated KRC judges answers
by when they reached it, and the driver counts the time its packet waited
for it. Python's socket module names the option only on some versions; on
Linux its number is 35 (asm-generic; x86, ARM and RISC-V alike).
"""

from __future__ import annotations

import socket
import struct
import sys

SO_TIMESTAMPNS: int | None = getattr(socket, "SO_TIMESTAMPNS",
                                     35 if sys.platform.startswith("linux") else None)
ANC_SIZE = socket.CMSG_SPACE(16) if hasattr(socket, "CMSG_SPACE") else 0
_TS = struct.Struct("qq")


def enable_kernel_stamps(sock: socket.socket) -> bool:
    """Ask for arrival stamps on ``sock``; False where the platform has none."""
    if SO_TIMESTAMPNS is None or not ANC_SIZE:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def arrival_time(anc: list) -> float | None:
    """The kernel's arrival stamp (wall clock, seconds) in recvmsg's ancillary data."""
    for level, kind, data in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TS.size:
            sec, nsec = _TS.unpack_from(data)
            return sec + nsec * 1e-9
    return None
