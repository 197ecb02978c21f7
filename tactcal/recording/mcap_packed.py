"""mcap's Writer with each message record packed in one call.

The library builds a message record field by field (a pack and a write for each of its six
fields, then a seek back for the length) and a chunk's message index entry by entry: at a
calibration's 58 000 messages that is about half of the writer thread's time, and the writer
thread holds the interpreter lock the control loop needs. :class:`PackedWriter` writes the
same records with one pack each, so the file is byte for byte what the library writes.

It keeps the library's own statistics and chunk builder (attributes of its Writer and the
chunk builder's buffer, mcap 1.x); a Writer without them (another version) or without
chunking writes through the library's own ``add_message``.
"""

from __future__ import annotations

import io
import struct

from mcap._chunk_builder import ChunkBuilder
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

# a message record: opcode, content length, then channel id, sequence, log and publish time
_MESSAGE = struct.Struct("<BQHIQQ")
_OP_MESSAGE = int(Opcode.MESSAGE)
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, content length, channel id, entries' length


class _PackedIndex(MessageIndex):
    """A chunk's message index for one channel, written in one pack."""

    def write(self, stream: RecordBuilder) -> None:
        n = len(self.records)
        stream.write(_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 16 * n, self.channel_id, 16 * n))
        stream.write(struct.pack(f"<{2 * n}Q", *(v for entry in self.records for v in entry)))


class PackedWriter(Writer):
    """:class:`mcap.writer.Writer`; ``add_message`` packs each record in one call."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        stats = getattr(self, "_Writer__statistics", None)
        chunk = getattr(self, "_Writer__chunk_builder", None)
        finalize = getattr(self, "_Writer__finalize_chunk", None)
        size = getattr(self, "_Writer__chunk_size", None)
        known = (isinstance(chunk, ChunkBuilder) and callable(finalize) and isinstance(size, int)
                 and isinstance(getattr(chunk, "record_writer", None), RecordBuilder)
                 and isinstance(getattr(chunk.record_writer, "_buffer", None), io.BytesIO)
                 and isinstance(getattr(chunk, "message_indices", None), dict)
                 and all(hasattr(stats, a) for a in ("message_count", "message_start_time",
                                                     "message_end_time",
                                                     "channel_message_counts")))
        self._packed = (stats, chunk, finalize, size) if known else None

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        if self._packed is None:
            super().add_message(channel_id, log_time, data, publish_time, sequence)
            return
        stats, chunk, finalize, size = self._packed
        # the library's bookkeeping, in its order (Writer.add_message, ChunkBuilder.add_message)
        if stats.message_count == 0:
            stats.message_start_time = log_time
        else:
            stats.message_start_time = min(log_time, stats.message_start_time)
        stats.message_end_time = max(log_time, stats.message_end_time)
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        if chunk.num_messages == 0:
            chunk.message_start_time = log_time
        else:
            chunk.message_start_time = min(chunk.message_start_time, log_time)
        chunk.message_end_time = max(chunk.message_end_time, log_time)
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = _PackedIndex(channel_id, [])
        out = chunk.record_writer._buffer  # a new one after each chunk: looked up every time
        index.records.append((log_time, out.tell()))
        chunk.num_messages += 1
        out.write(_MESSAGE.pack(_OP_MESSAGE, _MESSAGE_FIELDS + len(data), channel_id,
                                sequence, log_time, publish_time))
        out.write(data)
        if out.tell() > size:  # the chunk is full (Writer.__maybe_finalize_chunk)
            finalize()
