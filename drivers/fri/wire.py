"""FRI 1.x wire format (KRC2lr, LWR 4 / 4+), byte for byte.

Two UDP datagrams, little-endian, 4-byte aligned, every real a float32:

* measurement (MSR, KRC -> remote): 916 bytes, datagram id 0x2006;
* command (CMD, remote -> KRC): 376 bytes, datagram id 0x1005.

Both are NumPy structured dtypes built once at import; the byte offsets are
checked against the reference table when the module loads, so a typo in a
field list cannot go unnoticed. :func:`classify_msr` / :func:`classify_cmd`
decide whether a datagram may be parsed at all; nothing here raises on
malformed input.
"""

from __future__ import annotations

import math
import struct

import numpy as np

# --------------------------------------------------------------------------- constants

MSR_SIZE = 916
CMD_SIZE = 376
MSR_DATAGRAM_ID = 0x2006
CMD_DATAGRAM_ID = 0x1005
DEFAULT_PORT = 49938
N_JOINTS = 7
N_CART = 12  # 3x4 frame, row-major
SEQ_MOD = 1 << 16

# interface state (MSR intf.state)
STATE_OFF, STATE_MON, STATE_CMD = 0, 1, 2
STATE_NAMES = {STATE_OFF: "off", STATE_MON: "monitor", STATE_CMD: "command"}

# link quality (MSR intf.quality)
QUALITY_UNACCEPTABLE, QUALITY_BAD, QUALITY_OK, QUALITY_PERFECT = 0, 1, 2, 3
QUALITY_NAMES = {0: "UNACCEPTABLE", 1: "BAD", 2: "OK", 3: "PERFECT"}

# robot control scheme (MSR robot.control)
CONTROL_OTHER, CONTROL_POSITION, CONTROL_CART_IMP, CONTROL_JNT_IMP = 0, 1, 2, 3
CONTROL_NAMES = {0: "other", 1: "joint position", 2: "Cartesian impedance", 3: "joint impedance"}

# CMD cmdFlags bits
FLAG_JNTPOS = 0x0001
FLAG_JNTTRQ = 0x0004
FLAG_JNTSTIFF = 0x0010
FLAG_JNTDAMP = 0x0020
FLAG_CARTPOS = 0x0100
FLAG_TCPFT = 0x0400
FLAG_CARTSTIFF = 0x1000
FLAG_CARTDAMP = 0x2000
ALL_FLAGS = (FLAG_JNTPOS | FLAG_JNTTRQ | FLAG_JNTSTIFF | FLAG_JNTDAMP | FLAG_CARTPOS
             | FLAG_TCPFT | FLAG_CARTSTIFF | FLAG_CARTDAMP)

# --------------------------------------------------------------------------- dtypes

_HEADER = [
    ("sendSeqCount", "<u2"),
    ("reflSeqCount", "<u2"),
    ("packetSize", "<u2"),
    ("datagramId", "<u2"),
]
_KRL = [
    ("krl_real", "<f4", (16,)),
    ("krl_int", "<i4", (16,)),
    ("krl_bool", "<u2"),
    ("krl_fill", "<u2"),
]
_INTF = [
    ("timestamp", "<f4"),
    ("state", "<u2"),
    ("quality", "<u2"),
    ("desiredMsrSampleTime", "<f4"),
    ("desiredCmdSampleTime", "<f4"),
    ("safetyLimits", "<f4"),
    ("answerRate", "<f4"),
    ("latency", "<f4"),
    ("jitter", "<f4"),
    ("missRate", "<f4"),
    ("missCounter", "<u4"),
]
_ROBOT_STATE = [
    ("power", "<u2"),
    ("control", "<u2"),
    ("error", "<u2"),
    ("warning", "<u2"),
    ("temperature", "<f4", (N_JOINTS,)),
]
_ROBOT_DATA = [
    ("msrJntPos", "<f4", (N_JOINTS,)),
    ("msrCartPos", "<f4", (N_CART,)),
    ("cmdJntPos", "<f4", (N_JOINTS,)),
    ("cmdJntPosFriOffset", "<f4", (N_JOINTS,)),
    ("cmdCartPos", "<f4", (N_CART,)),
    ("cmdCartPosFriOffset", "<f4", (N_CART,)),
    ("msrJntTrq", "<f4", (N_JOINTS,)),
    ("estExtJntTrq", "<f4", (N_JOINTS,)),
    ("estExtTcpFT", "<f4", (6,)),
    ("jacobian", "<f4", (42,)),
    ("massMatrix", "<f4", (49,)),
    ("gravity", "<f4", (N_JOINTS,)),
]
_COMMAND = [
    ("cmdFlags", "<u4"),
    ("jntPos", "<f4", (N_JOINTS,)),
    ("cartPos", "<f4", (N_CART,)),
    ("addJntTrq", "<f4", (N_JOINTS,)),
    ("addTcpFT", "<f4", (6,)),
    ("jntStiffness", "<f4", (N_JOINTS,)),
    ("jntDamping", "<f4", (N_JOINTS,)),
    ("cartStiffness", "<f4", (6,)),
    ("cartDamping", "<f4", (6,)),
]

# numpy packs a plain field list without padding: every field here is already 4-byte aligned
MSR_DTYPE = np.dtype(_HEADER + _KRL + _INTF + _ROBOT_STATE + _ROBOT_DATA)
CMD_DTYPE = np.dtype(_HEADER + _KRL + _COMMAND)

# the reference's offsets, checked once (a wrong field list must fail at import, not on a robot)
_EXPECTED_OFFSETS = {
    MSR_DTYPE: {"krl_real": 8, "timestamp": 140, "power": 180, "msrJntPos": 216,
                "msrCartPos": 244, "cmdJntPos": 292, "cmdJntPosFriOffset": 320,
                "cmdCartPos": 348, "cmdCartPosFriOffset": 396, "msrJntTrq": 444,
                "estExtJntTrq": 472, "estExtTcpFT": 500, "jacobian": 524,
                "massMatrix": 692, "gravity": 888},
    CMD_DTYPE: {"krl_real": 8, "cmdFlags": 140, "jntPos": 144, "cartPos": 172,
                "addJntTrq": 220, "addTcpFT": 248, "jntStiffness": 272, "jntDamping": 300,
                "cartStiffness": 328, "cartDamping": 352},
}


def _check_layout() -> None:
    if MSR_DTYPE.itemsize != MSR_SIZE or CMD_DTYPE.itemsize != CMD_SIZE:
        raise AssertionError(f"FRI dtype sizes {MSR_DTYPE.itemsize}/{CMD_DTYPE.itemsize}")
    for dt, table in _EXPECTED_OFFSETS.items():
        for name, off in table.items():
            if dt.fields[name][1] != off:
                raise AssertionError(f"FRI field {name} at {dt.fields[name][1]}, expected {off}")


_check_layout()

# --------------------------------------------------------------------------- validation

# why a datagram was not parsed (the driver and the emulator count each)
DROP_SIZE = "size"  # not exactly 916 / 376 bytes
DROP_ID = "datagram_id"  # wrong datagramId (another protocol or version)
DROP_PACKET_SIZE = "packet_size"  # header packetSize disagrees with the datagram
DROP_SOURCE = "source"  # not from the configured peer
DROP_FIELD = "field"  # state / quality / control code out of range
DROP_NONFINITE = "nonfinite"  # NaN or inf in joint values
DROP_IMPLAUSIBLE = "implausible"  # joint values no arm can have
DROP_DUPLICATE = "duplicate"  # same sequence number as the last accepted packet
DROP_STALE = "stale"  # older than the last accepted packet (reordered)
DROP_REASONS = (DROP_SIZE, DROP_ID, DROP_PACKET_SIZE, DROP_SOURCE, DROP_FIELD,
                DROP_NONFINITE, DROP_IMPLAUSIBLE, DROP_DUPLICATE, DROP_STALE)

_MAX_ABS_JOINT = 2.0 * np.pi  # rad; no LWR joint turns further, anything beyond is garbage

# precompiled views for the checks (struct is several times faster than numpy on a few fields)
_HDR = struct.Struct("<4H")
_INTF_CODES = struct.Struct("<f2H")  # timestamp, state, quality at 140
_U16 = struct.Struct("<H")
_J7 = struct.Struct("<7f")
_J14 = struct.Struct("<14f")
_U32 = struct.Struct("<I")


def header_fields(buf: bytes | bytearray | memoryview) -> tuple[int, int, int, int]:
    """(sendSeqCount, reflSeqCount, packetSize, datagramId) of any datagram of >= 8 bytes."""
    return _HDR.unpack_from(buf, 0)


def _framing(buf: bytes | bytearray | memoryview, nbytes: int, want_size: int,
             want_id: int) -> str | None:
    """The drop reason of a datagram whose size, datagram id or packetSize is wrong, else None."""
    if nbytes != want_size:
        return DROP_SIZE
    _, _, size, dgram = _HDR.unpack_from(buf, 0)
    if dgram != want_id:
        return DROP_ID
    if size != want_size:
        return DROP_PACKET_SIZE
    return None


def classify_msr(buf: bytes | bytearray | memoryview, nbytes: int) -> str | None:
    """None if ``buf[:nbytes]`` is a measurement packet that may be parsed, else the drop reason.

    Checks framing first (size, id, packetSize), then the fields the driver
    acts on: state, quality and control codes, and finite, plausible joint
    values. Sequence and source checks are the caller's (they need history).
    """
    reason = _framing(buf, nbytes, MSR_SIZE, MSR_DATAGRAM_ID)
    if reason is not None:
        return reason
    stamp, state, quality = _INTF_CODES.unpack_from(buf, 140)
    if state > STATE_CMD or quality > QUALITY_PERFECT or _U16.unpack_from(buf, 182)[0] > 3:
        return DROP_FIELD
    msr = _J7.unpack_from(buf, 216)  # msrJntPos
    cmd = _J14.unpack_from(buf, 292)  # cmdJntPos, cmdJntPosFriOffset
    if not (math.isfinite(stamp) and all(map(math.isfinite, msr))
            and all(map(math.isfinite, cmd))):
        return DROP_NONFINITE
    if max(map(abs, msr)) > _MAX_ABS_JOINT or max(map(abs, cmd)) > 2 * _MAX_ABS_JOINT:
        return DROP_IMPLAUSIBLE
    return None


def classify_cmd(buf: bytes | bytearray | memoryview, nbytes: int) -> str | None:
    """None if ``buf[:nbytes]`` is a command packet that may be parsed, else the drop reason."""
    reason = _framing(buf, nbytes, CMD_SIZE, CMD_DATAGRAM_ID)
    if reason is not None:
        return reason
    if _U32.unpack_from(buf, 140)[0] & ~ALL_FLAGS:
        return DROP_FIELD
    if not all(map(math.isfinite, _J7.unpack_from(buf, 144))):
        return DROP_NONFINITE
    return None


def seq_newer(a: int, b: int) -> bool:
    """True if uint16 sequence number ``a`` comes after ``b`` (wrap-aware, RFC 1982 style)."""
    d = (a - b) % SEQ_MOD
    return 0 < d < SEQ_MOD // 2


# --------------------------------------------------------------------------- buffers


class PacketBuffer:
    """A preallocated datagram with a structured view: ``recv_into`` fills it, fields read it.

    ``rec`` is a 0-d structured array over ``data``; ``rec['msrJntPos']`` and
    the like are views, so reading a field allocates no packet copy.
    """

    __slots__ = ("data", "mem", "rec", "dtype")

    def __init__(self, dtype: np.dtype) -> None:
        self.dtype = dtype
        # one spare byte so an oversized datagram is seen as oversized, not silently truncated
        self.data = bytearray(dtype.itemsize + 1)
        self.mem = memoryview(self.data)
        self.rec = np.ndarray((), dtype, buffer=self.data)


def new_cmd() -> np.ndarray:
    """A zeroed command record with its header filled (size and datagram id)."""
    rec = np.zeros((), CMD_DTYPE)
    rec["packetSize"] = CMD_SIZE
    rec["datagramId"] = CMD_DATAGRAM_ID
    return rec


def new_msr() -> np.ndarray:
    """A zeroed measurement record with its header filled (size and datagram id)."""
    rec = np.zeros((), MSR_DTYPE)
    rec["packetSize"] = MSR_SIZE
    rec["datagramId"] = MSR_DATAGRAM_ID
    return rec


def parse_msr(data: bytes) -> np.ndarray:
    """A copy of a measurement packet as a 0-d record; raises ValueError if it may not be parsed."""
    reason = classify_msr(data, len(data))
    if reason is not None:
        raise ValueError(f"not an FRI measurement packet ({reason})")
    return np.frombuffer(data, MSR_DTYPE, 1)[0].copy()
