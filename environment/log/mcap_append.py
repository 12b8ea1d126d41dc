"""Appending messages to an mcap Writer's open chunk: the same bytes as ``add_message``,
at a fraction of the cost (swarm.environment.log.recorder uses it). No Zenoh, no numpy."""

from __future__ import annotations

import struct

from mcap.records import MessageIndex
from mcap.writer import Writer

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIXED = 22  # channel (2) + sequence (4) + log time (8) + publish time (8)


class MessageAppender:
    """``Writer.add_message`` for a chunked writer, the same bytes at a fraction of the cost.

    The mcap writer builds each message record through a dataclass and five small
    writes, and pays about 10 us a message; a run log at 30 robots takes ~91 records a
    tick, which made this the largest single cost of the hub's tick (py-spy). This packs
    the record header in one ``struct`` call into the writer's own open chunk and keeps
    the writer's statistics and message indexes exactly as ``add_message`` does, so
    the file is byte for byte the same (tests/integration/test_mcap_log.py checks it).

    It reaches into the writer's private state, so it checks that state first
    (``usable``) and the Recorder falls back to ``add_message`` when the installed
    mcap is laid out otherwise.
    """

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.stats = getattr(writer, "_Writer__statistics", None)
        self.chunk = getattr(writer, "_Writer__chunk_builder", None)
        self.chunk_size = getattr(writer, "_Writer__chunk_size", None)
        self.finalize = getattr(writer, "_Writer__finalize_chunk", None)
        record_writer = getattr(self.chunk, "record_writer", None)
        buffer = getattr(record_writer, "_buffer", None)
        self.usable = (
            self.chunk is not None
            and isinstance(self.chunk_size, int)
            and callable(self.finalize)
            and callable(getattr(buffer, "write", None))
            and all(
                hasattr(self.stats, name)
                for name in (
                    "message_count",
                    "message_start_time",
                    "message_end_time",
                    "channel_message_counts",
                )
            )
            and all(
                hasattr(self.chunk, name)
                for name in ("message_indices", "message_start_time", "message_end_time")
            )
            and hasattr(self.chunk, "num_messages")
        )

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        self.add_many(((channel_id, log_time, data, publish_time),))

    def add_many(self, records) -> None:
        """``add(channel, t, data, publish_t)`` for each ``(channel, t, data, publish_t)``, in
        order: the same bytes, statistics and indexes as the mcap writer's add_message, the
        writer's state looked up once for the batch."""
        stats, chunk, pack, limit = self.stats, self.chunk, _MESSAGE_HEAD.pack, self.chunk_size
        counts, indices = stats.channel_message_counts, chunk.message_indices
        buffer = chunk.record_writer._buffer  # replaced by a new one when a chunk is finished
        for channel_id, log_time, data, publish_time in records:
            if stats.message_count == 0 or log_time < stats.message_start_time:
                stats.message_start_time = log_time
            if log_time > stats.message_end_time:
                stats.message_end_time = log_time
            counts[channel_id] += 1
            stats.message_count += 1
            if chunk.num_messages == 0 or log_time < chunk.message_start_time:
                chunk.message_start_time = log_time
            if log_time > chunk.message_end_time:
                chunk.message_end_time = log_time
            offset = buffer.tell()
            index = indices.get(channel_id)
            if not index:  # (as ChunkBuilder: an index with no records yet is replaced)
                index = indices[channel_id] = MessageIndex(channel_id, [])
            index.records.append((log_time, offset))
            chunk.num_messages += 1
            size = len(data)
            buffer.write(
                pack(_MESSAGE_OPCODE, _MESSAGE_FIXED + size, channel_id, 0, log_time, publish_time)
            )
            buffer.write(data)
            if offset + _MESSAGE_HEAD.size + size > limit:
                self.finalize()
                buffer = chunk.record_writer._buffer  # a finished chunk's buffer is replaced
