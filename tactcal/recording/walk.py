"""The per-record walk over a decompressed MCAP chunk of a session, compiled.

A minute of recording is some 30 000 records, almost all ticks and tactile
frames; checking each in Python (record bounds, message sequence numbers,
the tick's time) cost more than re-estimating the session. The walk here
handles those two channels and stops at any other record, which the caller
reads in Python and then resumes after: schemas and channels (once, in the
first chunk), metadata and phase events (a few per run).
"""

from __future__ import annotations

import numpy as np

from tactcal.jit import kernel
from tactcal.recording import messages as M
from tactcal.recording.messages import PRIMITIVES, Message

OP_MESSAGE = 0x05
MSG_HEAD = 31  # opcode 1, length 8, channel 2, sequence 4, log time 8, publish time 8
# what stopped a walk
DONE, OTHER, CUT_HEADER, TOO_LONG, CUT_MESSAGE, GAP, CUT_TICK = range(7)


@kernel
def walk(buf, pos, tick_ch, frame_ch, skip, seqs, spans, n_spans, times, time_at=4):
    """Walk records of ``buf`` (uint8) from ``pos`` while they are tick or frame messages,
    or messages on a channel whose ``skip[channel]`` is set (the copies for other tools).

    ``seqs[0]``/``seqs[1]``: the last sequence number seen on the tick / frame
    channel (-1: none yet), updated. Appends (payload start, end, 0 tick / 1
    frame) rows to ``spans`` from row ``n_spans``, and each tick's host time (the float64
    at payload offset ``time_at``, :data:`TICK_TIME_AT`) to ``times`` (same row). Returns
    (code, pos, n_spans, channel, expected seq): pos is where the walk stopped (the record
    that is not ours, or the damage).
    """
    n = buf.shape[0]
    while pos < n:
        if pos + 9 > n:
            return CUT_HEADER, pos, n_spans, 0, 0
        op = buf[pos]
        ln = 0
        for k in range(8):
            ln |= np.int64(buf[pos + 1 + k]) << (8 * k)
        end = pos + 9 + ln
        if ln < 0 or end > n:
            return TOO_LONG, pos, n_spans, 0, 0
        if op != OP_MESSAGE:
            return OTHER, pos, n_spans, 0, 0
        if ln < MSG_HEAD - 9:
            return CUT_MESSAGE, pos, n_spans, 0, 0
        ch = np.int64(buf[pos + 9]) | (np.int64(buf[pos + 10]) << 8)
        if ch == tick_ch:
            kind = 0
        elif ch == frame_ch:
            kind = 1
        elif skip[ch]:
            pos = end
            continue
        else:
            return OTHER, pos, n_spans, 0, 0
        seq = np.int64(0)
        for k in range(4):
            seq |= np.int64(buf[pos + 11 + k]) << (8 * k)
        prev = seqs[kind]
        if prev >= 0 and seq != prev + 1:
            return GAP, pos, n_spans, ch, prev + 1
        seqs[kind] = seq
        if kind == 0:
            at = pos + MSG_HEAD + time_at
            if at + 8 > end:
                return CUT_TICK, pos, n_spans, 0, 0
            times[n_spans] = buf[at:at + 8].view(np.float64)[0]
        spans[n_spans, 0] = pos + MSG_HEAD
        spans[n_spans, 1] = end
        spans[n_spans, 2] = kind
        n_spans += 1
        pos = end
    return DONE, pos, n_spans, 0, 0


# --------------------------------------------------------------------------- payloads

STRING = 16  # layout code of a string; a primitive's is its size, a sequence's 32 + its size


def layout(msg: Message) -> np.ndarray:
    """The field table of a flat message as the codes :func:`fields` walks."""
    codes = []
    for f in msg.fields:
        if isinstance(f.type, Message) or (f.sequence and f.type == "string"):
            raise ValueError(f"{msg.name}.{f.name}: the compiled walk reads flat messages only")
        size = 0 if f.type == "string" else PRIMITIVES[f.type][1]
        codes.append(STRING if f.type == "string" else (32 + size if f.sequence else size))
    return np.array(codes, np.int64)


def fixed_offset(msg: Message, name: str) -> int:
    """Offset of field ``name`` in every message of type msg (the fields before it have
    fixed sizes; a string's or sequence's: of its length), counted from the payload's start
    (the encapsulation header)."""
    o = 4
    for code, f in zip(layout(msg).tolist(), msg.fields, strict=True):
        if code >= STRING:
            o += -o & 3
            if f.name == name:
                return o
            break
        o += -(o - 4) % code
        if f.name == name:
            return o
        o += code
    raise ValueError(f"{msg.name}.{name} has no fixed offset")


TICK_CODES, FRAME_CODES = layout(M.TICK), layout(M.TACTILE_FRAME)
TICK_TIME_AT = fixed_offset(M.TICK, "host_time")
# the fields re-estimation reads, by index into their message's table
TICK_AT = np.array([M.TICK.index(n) for n in ("host_time", "q", "frame_seq")], np.int64)
FRAME_AT = np.array([M.TACTILE_FRAME.index(n) for n in (
    "host_time", "device_time", "seq", "rows", "cols", "raw", "pressure", "pressure64")], np.int64)


@kernel
def _u32(buf, o):
    return (np.int64(buf[o]) | (np.int64(buf[o + 1]) << 8) | (np.int64(buf[o + 2]) << 16)
            | (np.int64(buf[o + 3]) << 24))


@kernel
def fields(buf, a, end, codes, off, count):
    """Where each field of the payload buf[a:end] is, by its layout ``codes``.

    ``off[k]``: absolute offset of field k's value (a sequence's first element, a string's
    first byte); ``count[k]``: a sequence's element count or a string's byte count (its
    NUL included). Alignment is relative to the payload's start plus 4 (the encapsulation
    header); a sequence aligns its elements only if it has any. False if the fields do not
    fit the payload.
    """
    o = np.int64(4)
    n = end - a
    for k in range(codes.shape[0]):
        c = codes[k]
        if c < STRING:
            o += -(o - 4) & (c - 1)
            off[k] = a + o
            count[k] = 1
            o += c
        else:
            o += -o & 3
            if o + 4 > n:
                return False
            m = _u32(buf, a + o)
            o += 4
            size = np.int64(1) if c == STRING else c - 32
            if m and size > 1:
                o += -(o - 4) & (size - 1)
            off[k] = a + o
            count[k] = m
            o += size * m
        if o > n:
            return False
    return True


@kernel
def _f64(buf, o):
    return buf[o:o + 8].view(np.float64)[0]


@kernel
def essentials(buf, spans, n_joints, tick_codes, tick_at, frame_codes, frame_at,
               q_out, seq_out, t_out, data_out):
    """What re-estimation reads of each tick and frame payload in ``spans`` (of one chunk).

    Field positions come from the messages' layout codes (:func:`layout`) and the indices
    ``tick_at`` (host time, q, frame seq) and ``frame_at`` (host time, device time, seq,
    rows, cols, raw, pressure, pressure64) into them. Per row: ticks give ``t_out[i, 0]``
    host time, ``q_out[i]`` the measured joints and ``seq_out[i]`` the frame they used;
    frames give ``seq_out[i]``, ``t_out[i]`` (host, device time) and ``data_out[i]``
    (pressure offset, count, 4 or 8 bytes per value, rows, cols). Returns the first row
    that does not decode, or -1.
    """
    n_fields = max(tick_codes.shape[0], frame_codes.shape[0])
    off = np.zeros(n_fields, np.int64)
    count = np.zeros(n_fields, np.int64)
    for i in range(spans.shape[0]):
        a, end, kind = spans[i, 0], spans[i, 1], spans[i, 2]
        if kind == 2:
            continue
        if end - a < 4 or buf[a] != 0 or buf[a + 1] != 1:
            return i
        if kind == 0:
            if not fields(buf, a, end, tick_codes, off, count):
                return i
            if count[tick_at[1]] != n_joints:
                return i
            t_out[i, 0] = _f64(buf, off[tick_at[0]])
            o = off[tick_at[1]]
            q_out[i] = buf[o:o + 8 * n_joints].view(np.float64)
            o = off[tick_at[2]]
            seq_out[i] = buf[o:o + 8].view(np.int64)[0]
        else:
            if not fields(buf, a, end, frame_codes, off, count):
                return i
            t_out[i, 0] = _f64(buf, off[frame_at[0]])
            t_out[i, 1] = _f64(buf, off[frame_at[1]])
            o = off[frame_at[2]]
            seq_out[i] = buf[o:o + 8].view(np.int64)[0]
            o = off[frame_at[3]]
            rows = np.int64(buf[o]) | (np.int64(buf[o + 1]) << 8)
            o = off[frame_at[4]]
            cols = np.int64(buf[o]) | (np.int64(buf[o + 1]) << 8)
            if count[frame_at[5]] != rows * cols:
                return i
            p = frame_at[6] if count[frame_at[6]] else frame_at[7]
            if count[p] != rows * cols:
                return i
            data_out[i, 0] = off[p]
            data_out[i, 1] = count[p]
            data_out[i, 2] = 4 if p == frame_at[6] else 8
            data_out[i, 3] = rows
            data_out[i, 4] = cols
    return -1
