"""The compiled record walk over a chunk: what it takes, where it stops and why."""

from __future__ import annotations

import struct

import numpy as np

from tactcal.recording import walk as W

TICK, FRAME, OTHER_CH, MIRROR = 1, 2, 3, 4


def message(ch: int, seq: int, payload: bytes) -> bytes:
    body = struct.pack("<HIQQ", ch, seq, 0, 0) + payload
    return struct.pack("<BQ", 0x05, len(body)) + body


def tick_payload(t: float) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<dd", t, t) + bytes(16)


def run(buf: bytes, pos: int = 0, seqs=(-1, -1)):
    arr = np.frombuffer(buf, np.uint8)
    spans = np.zeros((64, 3), np.int64)
    times = np.full(64, np.nan)
    skip = np.zeros(1 << 16, np.bool_)
    skip[MIRROR] = True
    s = np.array(seqs, np.int64)
    out = W.walk(arr, pos, TICK, FRAME, skip, s, spans, 0, times)
    return out, spans[:out[2]], times[:out[2]], s


def test_ticks_and_frames_are_taken_mirrors_stepped_over_others_stop_the_walk():
    buf = (message(TICK, 0, tick_payload(1.5)) + message(MIRROR, 9, b"x" * 5)
           + message(FRAME, 0, b"\x00\x01\x00\x00" + bytes(30)) + message(TICK, 1, tick_payload(1.6)))
    stop = len(buf)
    buf += message(OTHER_CH, 0, b"{}")
    (code, pos, n, _, _), spans, times, seqs = run(buf)
    assert code == W.OTHER and pos == stop and n == 3
    assert spans[:, 2].tolist() == [0, 1, 0] and times[0] == 1.5 and times[2] == 1.6
    assert seqs.tolist() == [1, 0]
    assert bytes(buf[spans[0, 0]:spans[0, 1]]) == tick_payload(1.5)
    (code, pos, n, _, _), *_ = run(buf, stop + len(message(OTHER_CH, 0, b"{}")))
    assert code == W.DONE and n == 0


def test_damage_is_named():
    good = message(TICK, 5, tick_payload(2.0))
    assert run(good + message(TICK, 7, tick_payload(2.1)))[0][:1] == (W.GAP,)
    (code, _, _, ch, expect), *_ = run(good + message(TICK, 7, tick_payload(2.1)))
    assert (ch, expect) == (TICK, 6)
    assert run(good[:5])[0][0] == W.CUT_HEADER
    assert run(good[:-1])[0][0] == W.TOO_LONG
    assert run(message(TICK, 0, b"\x00\x01\x00\x00"))[0][0] == W.CUT_TICK
    short = struct.pack("<BQ", 0x05, 10) + bytes(10)
    assert run(short)[0][0] == W.CUT_MESSAGE
    assert run(struct.pack("<BQ", 0x03, 2) + b"ab")[0][0] == W.OTHER
