"""The packed MCAP writer writes the file byte for byte as the library's own Writer does."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from tactcal.recording.mcap_packed import PackedWriter


def _write(cls: type[Writer], compression: CompressionType, chunk_size: int, flush_every: int,
           seed: int = 3) -> bytes:
    rng = np.random.default_rng(seed)
    buf = io.BytesIO()
    w = cls(buf, chunk_size=chunk_size, compression=compression)
    w.start(profile="ros2", library="test")
    schema = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
    channels = [w.register_channel(f"/t{i}", "cdr", schema, {"k": str(i)}) for i in range(4)]
    t = 1_700_000_000_000_000_000
    for k in range(3000):
        t += int(rng.integers(0, 5_000_000))
        ch = channels[int(rng.integers(0, len(channels)))]
        # a late message too: the chunk's start time is the smallest log time, not the first
        log = t - int(rng.integers(0, 50_000_000)) if k % 97 == 0 else t
        data = rng.bytes(int(rng.integers(0, 300)))
        w.add_message(ch, log, data, log + 7, sequence=k % 70_000)
        if k % flush_every == 0:
            w.flush()
    w.add_metadata("end", {"n": "3000"})
    w.finish()
    return buf.getvalue()


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD,
                                         CompressionType.LZ4])
@pytest.mark.parametrize("chunk_size,flush_every", [(1 << 20, 250), (4096, 10_000), (64, 999)])
def test_the_same_bytes_as_the_library(compression, chunk_size, flush_every) -> None:
    ours = _write(PackedWriter, compression, chunk_size, flush_every)
    assert ours == _write(Writer, compression, chunk_size, flush_every)
    # and a reader agrees: every message, through the index
    msgs = list(make_reader(io.BytesIO(ours)).iter_messages())
    assert len(msgs) == 3000


def test_without_chunks_the_library_writes_them() -> None:
    def plain(cls: type[Writer]) -> bytes:
        buf = io.BytesIO()
        w = cls(buf, use_chunking=False)
        w.start(profile="", library="test")
        ch = w.register_channel("/a", "raw", 0)
        for k in range(20):
            w.add_message(ch, 1000 + k, bytes([k]) * k, 1000 + k, k)
        w.finish()
        return buf.getvalue()

    assert plain(PackedWriter) == plain(Writer)
