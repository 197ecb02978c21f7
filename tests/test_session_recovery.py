"""Damage that loses no data is stepped over; every intact chunk is found without the header."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from session_util import record_in_small_chunks, same_tick

from tactcal.recording import SessionError, open_session

MAGIC = 8


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Small chunks (one per written item), as in test_session_damage."""
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    ticks = record_in_small_chunks(path, 400, seed=5)
    return ticks, path.read_bytes()


def _records(data: bytes):
    """(start, opcode, length) of the top-level records up to the data end."""
    p, out = MAGIC, []
    while True:
        op, ln = struct.unpack_from("<BQ", data, p)
        out.append((p, op, ln))
        if op == 0x0F:
            return out
        p += 9 + ln


def _all_back(path, ticks) -> None:
    s = open_session(path, allow_partial=True)
    assert s.n_ticks == len(ticks) and not s.complete
    assert all(same_tick(a, b) for a, b in zip(ticks, s.ticks(), strict=True))
    assert sum(e.kind == "mark" for e in s.events()) == 10


@pytest.mark.parametrize("bit", range(0, 8 * 8, 5))
def test_a_flipped_bit_in_the_magic_loses_nothing(recorded, tmp_path, bit):
    ticks, data = recorded
    bad = bytearray(data)
    bad[bit // 8] ^= 1 << (bit % 8)
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(bad))
    with pytest.raises(SessionError, match="magic at the start is damaged.*all 400 ticks"):
        open_session(path)
    _all_back(path, ticks)


def test_a_flipped_bit_anywhere_in_the_header_record_loses_nothing(recorded, tmp_path):
    ticks, data = recorded
    start, op, ln = _records(data)[0]
    assert op == 0x01
    path = tmp_path / "bad.mcap"
    rng = np.random.default_rng(0)
    for pos in [start, *range(start + 1, start + 9), *rng.integers(start + 9, start + 9 + ln, 8)]:
        for bit in (0, 5):
            bad = bytearray(data)
            bad[pos] ^= 1 << bit
            path.write_bytes(bytes(bad))
            try:
                s = open_session(path)
            except SessionError as exc:
                msg = str(exc)
                assert "not a tactcal session" not in msg and "all 400 ticks" in msg, msg
                assert "MCAP header" in msg or "damaged" in msg
                _all_back(path, ticks)
            else:  # a flip inside the header's strings: harmless
                assert s.n_ticks == len(ticks)


def test_a_damaged_first_chunk_length_loses_nothing(recorded, tmp_path):
    ticks, data = recorded
    start, op, ln = next(r for r in _records(data) if r[1] == 0x06)
    path = tmp_path / "bad.mcap"
    for byte in range(1, 9):
        for bit in (0, 3, 7):
            bad = bytearray(data)
            bad[start + byte] ^= 1 << bit
            path.write_bytes(bytes(bad))
            with pytest.raises(SessionError) as exc:
                open_session(path)
            msg = str(exc.value)
            assert f"length field of the chunk at byte {start} is damaged" in msg, msg
            assert "truncated" not in msg and "all 400 ticks" in msg
            _all_back(path, ticks)


def test_a_lost_chunk_ends_the_readable_part_even_if_later_chunks_are_intact(recorded,
                                                                             tmp_path):
    """A chunk holding only a tactile frame, lost: the ticks after it name that frame, so
    they are not used, although their chunks are sound and their own sequence follows on."""
    ticks, data = recorded
    import io

    import zstandard
    from mcap.reader import make_reader

    channels = make_reader(io.BytesIO(data)).get_summary().channels
    frame_topics = {c.id for c in channels.values()
                    if c.topic in ("/tactcal/tactile_frame", "/tactile/image",
                                   "/tactile/image_display")}
    frame_only = None
    for start, _, ln in [r for r in _records(data) if r[1] == 0x06][50:]:
        body = data[start + 9:start + 9 + ln]
        raw = zstandard.ZstdDecompressor().decompress(body[4 + 28 + 4 + 8:],
                                                      max_output_size=1 << 24)
        q, ids = 0, set()
        while q < len(raw):
            op, rl = struct.unpack_from("<BQ", raw, q)
            if op == 0x05:
                ids.add(struct.unpack_from("<H", raw, q + 9)[0])
            q += 9 + rl
        if ids and ids <= frame_topics:
            frame_only = (start, ln)
            break
    assert frame_only is not None
    start, ln = frame_only
    bad = bytearray(data)
    bad[start + 9 + ln - 20] ^= 0xFF  # inside its compressed data: the CRC fails
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(bad))
    s = open_session(path, allow_partial=True)
    assert 0 < s.n_ticks < len(ticks) and f"damaged at byte {start}" in s.problem
    assert "sound chunks after it" in s.problem and "not used" in s.problem  # named, not used
    back = list(s.ticks())  # every tick used names a frame that is there
    assert all(same_tick(a, b) for a, b in zip(ticks, back, strict=False))
