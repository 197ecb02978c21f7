"""ROS 2 CDR (XCDR1, little endian), encoder and decoder compiled from the field tables.

Hand-written rather than a dependency: the tick decoder must be fast (offline re-estimation
reads tens of thousands of ticks per second), so each message's encoder and decoder is
Python source generated once from its table in :mod:`tactcal.recording.messages` (no
per-field dispatch at run time). Alignment is relative to the end of the 4-byte
encapsulation header; sequences align their elements only when they have any (as rclcpp and
the mcap ROS 2 decoder do). float64 fields go in and come out bit for bit.

A message's values are a tuple in its field order (a nested message a tuple too); the
decoder returns a named tuple per message type, sequences of numbers as NumPy arrays.
"""

from __future__ import annotations

import struct
from collections import namedtuple
from collections.abc import Callable
from typing import Any

import numpy as np

from tactcal.recording import messages as M
from tactcal.recording.messages import PRIMITIVES, Message

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE


class Codec:
    """One message type's compiled ``encode(*values) -> bytes`` and ``decode(bytes)``."""

    def __init__(self, msg: Message, encode: Callable[..., bytes],
                 decode: Callable[[bytes], Any], value: type) -> None:
        self.msg = msg
        self.encode = encode
        self.decode = decode
        self.value = value  # the named tuple decode returns

    @property
    def name(self) -> str:
        return self.msg.name

    @property
    def schema(self) -> str:
        return self.msg.schema()


def _fn(msg: Message) -> str:
    return "_" + msg.name.replace("/", "_")


def _values(msg: Message) -> dict[str, type]:
    out: dict[str, type] = {}

    def visit(m: Message) -> None:
        out[_fn(m)] = namedtuple(m.short, [f.name for f in m.fields])
        for f in m.fields:
            if isinstance(f.type, Message) and _fn(f.type) not in out:
                visit(f.type)

    visit(msg)
    return out


class _Encoder:
    """Writes an encoder's lines, knowing the alignment where it can: the offset (from the end
    of the encapsulation header) is ``rem`` modulo ``mod``. Where that settles a field's
    padding, the padding is written as it is and consecutive primitives go in one ``pack``;
    elsewhere the line pads at run time. Every padding byte is where rclcpp puts it."""

    def __init__(self, consts: dict[str, Any]) -> None:
        self.lines: list[str] = []
        self.consts = consts
        self.mod, self.rem = 8, 0  # the payload starts aligned
        self._fmt = ""  # primitives not yet written: their struct format and values
        self._args: list[str] = []
        self._indent = "    "

    def _pending(self) -> None:
        if self._fmt:
            name = f"_W{len(self.consts)}"
            self.consts[name] = struct.Struct("<" + self._fmt).pack
            self.lines.append(f"{self._indent}b += {name}({', '.join(self._args)})")
            self._fmt, self._args = "", []

    def line(self, text: str, indent: str) -> None:
        self._pending()
        self.lines.append(indent + text)

    def align(self, size: int, indent: str) -> None:
        """Pad to ``size``: in the format if the offset is known that far, else at run time."""
        if size == 1:
            return
        if self.mod >= size:
            pad = -self.rem % size
            if pad:
                if self._fmt or indent == self._indent:
                    self._indent = indent
                    self._fmt += "x" * pad
                else:
                    self.line(f"b += {bytes(pad)!r}", indent)
            self.rem = (self.rem + pad) % self.mod
        else:
            self.line(f"b += _Z[(4 - len(b)) & {size - 1}]", indent)
            self.mod, self.rem = size, 0

    def primitive(self, value: str, ftype: str, indent: str) -> None:
        code, size = PRIMITIVES[ftype]
        self.align(size, indent)
        if self._fmt and indent != self._indent:
            self._pending()
        self._indent = indent
        self._fmt += code
        self._args.append(value)
        self.rem = (self.rem + size) % self.mod

    def unknown(self, mod: int = 1) -> None:
        """Past something of a length known only at run time, aligned to ``mod`` at its end."""
        self._pending()
        self.mod, self.rem = mod, 0


def _encoder_lines(msg: Message, value: str, enc: _Encoder, indent: str, depth: int) -> None:
    """Lines appending the fields of ``value`` (an expression: a tuple of msg's fields)."""
    for i, f in enumerate(msg.fields):
        v = f"{value}[{i}]"
        if f.sequence:
            enc.align(4, indent)
            if f.type == "string":
                enc.line(f"_strs(b, {v})", indent)
                enc.unknown()
            elif isinstance(f.type, Message):
                x = f"_e{depth}"
                enc.line(f"b += _U32P(len({v}))", indent)
                enc.line(f"for {x} in {v}:", indent)
                enc.unknown()  # an element starts after the count or after the one before
                _encoder_lines(f.type, x, enc, indent + "    ", depth + 1)
                enc.unknown()
            else:
                code, size = PRIMITIVES[f.type]
                enc.line(f"_a = _np.ascontiguousarray({v}, dtype='<{code}').reshape(-1)", indent)
                enc.line("b += _U32P(_a.size)", indent)
                if size > 1:  # the elements align only when there are any (as rclcpp)
                    enc.line("if _a.size:", indent)
                    enc.line(f"    b += _Z[(4 - len(b)) & {size - 1}]", indent)
                    enc.line("    b += _a.tobytes()", indent)
                else:
                    enc.line("b += _a.tobytes()", indent)
                enc.unknown(min(size, 4))  # after the count (4-aligned) or the elements
        elif isinstance(f.type, Message):
            _encoder_lines(f.type, v, enc, indent, depth)
        elif f.type == "string":
            enc.align(4, indent)
            enc.line(f"_r = {v}.encode()", indent)
            enc.line("b += _U32P(len(_r) + 1)", indent)
            enc.line("b += _r", indent)
            enc.line("b.append(0)", indent)
            enc.unknown()
        else:
            enc.primitive(v, f.type, indent)


def _prefix(msg: Message) -> tuple[int, str, int]:
    """The leading fixed-size primitive fields: (how many, struct format, end offset). They
    sit at the same offsets in every message, so one unpack reads them."""
    fmt, o, k = "<", 4, 0
    for f in msg.fields:
        if f.sequence or isinstance(f.type, Message) or f.type == "string":
            break
        code, size = PRIMITIVES[f.type]
        pad = -(o - 4) % size
        fmt += "x" * pad + code
        o += pad + size
        k += 1
    return k, fmt, o


def _decoder_lines(msg: Message, out: list[str], indent: str, depth: int,
                   consts: dict[str, Any], at_start: bool = False) -> str:
    """Lines decoding msg's fields at offset ``o`` of ``d``; returns the value expression.
    ``at_start``: o is the payload's first field (its fixed prefix is read in one go)."""
    names = [f"v{depth}_{i}" for i in range(len(msg.fields))]
    first = 0
    if at_start:
        first, fmt, end = _prefix(msg)
        if first:
            consts[f"_P{depth}"] = struct.Struct(fmt)
            out += [f"{indent}({', '.join(names[:first])},) = _P{depth}.unpack_from(d, 4)",
                    f"{indent}o = {end}"]
    for i, f in enumerate(msg.fields[first:], first):
        v = names[i]
        if f.sequence:
            out += [f"{indent}o += -o & 3", f"{indent}(_n,) = _U32.unpack_from(d, o)",
                    f"{indent}o += 4"]
            if f.type == "string":
                out += [f"{indent}{v} = []", f"{indent}for _ in range(_n):",
                        f"{indent}    _x, o = _rstr(d, o)", f"{indent}    {v}.append(_x)"]
            elif isinstance(f.type, Message):
                out += [f"{indent}{v} = []", f"{indent}for _ in range(_n):"]
                x = _decoder_lines(f.type, out, indent + "    ", depth + 1, consts)
                out.append(f"{indent}    {v}.append({x})")
            else:
                code, size = PRIMITIVES[f.type]
                dt = "'?'" if f.type == "bool" else f"'<{code}'" if size > 1 else f"'{code}'"
                align = f"{indent}    o += -(o - 4) & 7\n" if size == 8 else (
                    f"{indent}    o += -o & {size - 1}\n" if size > 1 else "")
                out.append(f"{indent}if _n:\n{align}"
                           f"{indent}    {v} = _np.frombuffer(d, {dt}, _n, o).copy()\n"
                           f"{indent}    o += {size} * _n\n"
                           f"{indent}else:\n{indent}    {v} = _np.empty(0, {dt})")
        elif isinstance(f.type, Message):
            x = _decoder_lines(f.type, out, indent, depth + 1, consts)
            out.append(f"{indent}{v} = {x}")
        elif f.type == "string":  # inline: a tick has four
            out += [f"{indent}o += -o & 3", f"{indent}(_n,) = _U32.unpack_from(d, o)",
                    f"{indent}o += 4",
                    f"{indent}if _n < 1 or o + _n > len(d):",
                    f"{indent}    raise ValueError('string runs past the message')",
                    f"{indent}{v} = d[o:o + _n - 1].decode() if _n > 1 else ''",
                    f"{indent}o += _n"]
        else:
            code, size = PRIMITIVES[f.type]
            if size == 8:
                out.append(f"{indent}o += -(o - 4) & 7")
            elif size > 1:
                out.append(f"{indent}o += -o & {size - 1}")
            out += [f"{indent}({v},) = _S['<{code}'].unpack_from(d, o)", f"{indent}o += {size}"]
    return f"_new({_fn(msg)}, ({', '.join(names)},))"


_Z = tuple(bytes(n) for n in range(8))  # padding of n bytes
_STRS: dict[tuple[int, tuple[str, ...]], bytes] = {}  # string sequences, as encoded


def _strs(b: bytearray, s: Any) -> None:
    """A sequence of strings (its count 4-aligned already). Its bytes depend only on the
    offset modulo 4 it starts at: a run's joint names are encoded once."""
    key = (len(b) & 3, tuple(s))
    raw = _STRS.get(key)
    if raw is None:
        out = bytearray(key[0])
        out += _U32.pack(len(key[1]))
        for x in key[1]:
            e = x.encode()
            out += _Z[-len(out) & 3]
            out += _U32.pack(len(e) + 1)
            out += e
            out.append(0)
        raw = bytes(out[key[0]:])
        if len(_STRS) < 256:
            _STRS[key] = raw
    b += raw


def _rstr(d: bytes, o: int) -> tuple[str, int]:
    """A string at ``o`` (4-aligned length with its NUL) -> (text, next offset)."""
    o += -o & 3
    (n,) = _U32.unpack_from(d, o)
    o += 4
    if n < 1 or o + n > len(d):
        raise ValueError("string runs past the message")
    return (d[o:o + n - 1].decode() if n > 1 else ""), o + n


_U32 = struct.Struct("<I")
_S = {f"<{code}": struct.Struct(f"<{code}") for code, _ in PRIMITIVES.values()}


def compile_codec(msg: Message) -> Codec:
    """Generate and compile ``msg``'s encoder and decoder from its field table."""
    consts: dict[str, Any] = {}
    writer = _Encoder(consts)
    _encoder_lines(msg, "v", writer, "    ", 0)
    writer.unknown()  # the last primitives
    enc = ["def encode(*v):", "    b = bytearray(_ENC)", *writer.lines, "    return bytes(b)"]
    dec = ["def decode(d):", "    if d[:2] != b'\\x00\\x01':",
           "        raise ValueError('not little-endian CDR')", "    o = 4"]
    result = _decoder_lines(msg, dec, "    ", 0, consts, at_start=True)
    dec.append(f"    return {result}")
    scope: dict[str, Any] = {"_ENC": ENCAPSULATION, "_Z": _Z, "_strs": _strs, "_rstr": _rstr,
                             "_U32": _U32, "_U32P": _U32.pack, "_S": _S, "_np": np,
                             "_new": tuple.__new__, **consts, **_values(msg)}
    exec(compile("\n".join(enc) + "\n" + "\n".join(dec) + "\n",
                 f"<cdr {msg.name}>", "exec"), scope)
    return Codec(msg, scope["encode"], scope["decode"], scope[_fn(msg)])


CODECS: dict[str, Codec] = {m.name: compile_codec(m) for m in M.ALL}
TICK = CODECS[M.TICK.name]
TACTILE_FRAME = CODECS[M.TACTILE_FRAME.name]
METADATA = CODECS[M.METADATA.name]
EVENT = CODECS[M.EVENT.name]
SIM_TRUTH = CODECS[M.SIM_TRUTH.name]
JOINT_STATE = CODECS[M.JOINT_STATE.name]
POSE_STAMPED = CODECS[M.POSE_STAMPED.name]
IMAGE = CODECS[M.IMAGE.name]
TF_MESSAGE = CODECS[M.TF_MESSAGE.name]
STRING = CODECS[M.STRING.name]


# --------------------------------------------------------------------------- the ROS views


def stamp(ns: int) -> tuple[int, int]:
    """builtin_interfaces/Time of an integer nanosecond time (the message's log time, exactly:
    a float of seconds since the epoch keeps only about 0.2 us)."""
    ns = max(0, int(ns))
    return min(ns // 1_000_000_000, 2**31 - 1), ns % 1_000_000_000


def header(ns: int, frame_id: str) -> tuple:
    return (stamp(ns), frame_id)


_EMPTY = np.empty(0)


def joint_state(ns: int, names: list[str], position: np.ndarray) -> bytes:
    return JOINT_STATE.encode(header(ns, ""), names, position, _EMPTY, _EMPTY)


def pose_stamped(ns: int, frame_id: str, xyz: np.ndarray, quat_xyzw: np.ndarray) -> bytes:
    return POSE_STAMPED.encode(header(ns, frame_id), (tuple(map(float, xyz)),
                                                      tuple(map(float, quat_xyzw))))


def mono16_image(ns: int, frame_id: str, raw: np.ndarray) -> bytes:
    rows, cols = raw.shape
    return IMAGE.encode(header(ns, frame_id), rows, cols, "mono16", 0, 2 * cols,
                        np.ascontiguousarray(raw, dtype="<u2").view(np.uint8))


def mono8_image(ns: int, frame_id: str, pixels: np.ndarray) -> bytes:
    rows, cols = pixels.shape
    return IMAGE.encode(header(ns, frame_id), rows, cols, "mono8", 0, cols,
                        np.ascontiguousarray(pixels, dtype=np.uint8))


def tf_message(ns: int, transforms: list[tuple[str, str, np.ndarray, np.ndarray]]) -> bytes:
    """tf2_msgs/msg/TFMessage of (parent, child, translation, quaternion xyzw), stamped ns."""
    return TF_MESSAGE.encode([(header(ns, parent), child, (tuple(map(float, xyz)),
                                                          tuple(map(float, quat))))
                              for parent, child, xyz, quat in transforms])
