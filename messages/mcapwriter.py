"""The MCAP chunk writer under :class:`~zentrack.messages.logfile.McapLog`: the bytes of the
log's one layout (zstd chunks, message indexes, summary, CRCs), nothing about zentrack's keys,
schemas or runs.  ``tests/test_logger.py`` pins it byte for byte to the mcap library's
``Writer``; the layout is described in ``docs/logging.md``.

:class:`McapLog` inlines :meth:`ChunkedMcap.add_message` on its hot path and so reads
``buf``, ``index`` and ``chunk_size`` and packs :data:`MESSAGE_HEAD` itself.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections.abc import Iterable, Mapping
from typing import IO, Any

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

_MAGIC = b"\x89MCAP0\r\n"
#: a Message record's head: opcode, record length, channel id, sequence, log and publish time
MESSAGE_HEAD = struct.Struct("<BQHIQQ").pack
OP_MESSAGE = int(Opcode.MESSAGE)
_OP_CHUNK = int(Opcode.CHUNK)
#: a zstd Chunk record's head: opcode, length, start/end time, uncompressed size and CRC,
#: the compression name (length-prefixed), the records' length
_CHUNK_HEAD = struct.Struct("<BQQQQII4sQ").pack
_BIG_ENDIAN = sys.byteorder == "big"
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI").pack


class ChunkedMcap:
    """A minimal MCAP writer for the log's one layout: every record in zstd chunks (schemas
    and channels too, before their first message), each chunk followed by its message
    indexes; metadata between chunks; a summary with the schemas, channels, statistics, chunk
    indexes and metadata indexes; CRCs of every chunk, of the data section and of the summary.

    The layout is the one the mcap library's ``Writer`` (``IndexType.ALL``, ``enable_crcs``,
    ``enable_data_crcs``) writes, and the rare records are serialised by its record classes;
    only the per-message work is done here, and cheaply: a message is one ``struct.pack`` of
    its head and two bytearray appends, its index entry two appends to an ``array('Q')``
    (written out per chunk as it is)."""

    def __init__(self, stream: IO[bytes], chunk_size: int, profile: str, library: str) -> None:
        self._stream = stream
        self.chunk_size = chunk_size
        self._data_crc = 0
        self._zstd = zstandard.ZstdCompressor()
        self.schemas: list[Schema] = []
        self.channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.metadata_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        #: the open chunk: its uncompressed records, and per channel the flat (log_time,
        #: offset) pairs of its message index (payloads are copied in at once, so a chunk
        #: holds ~its size in memory, not a Python object per message)
        self.buf = bytearray()
        self.index: dict[int, array[int]] = {}
        self._emit(_MAGIC)
        rb = RecordBuilder()
        Header(profile=profile, library=library).write(rb)
        self._emit(rb.end())

    def _emit(self, data: bytes) -> None:
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._stream.write(data)

    def _record_in_chunk(self, record: Schema | Channel) -> None:
        rb = RecordBuilder()
        record.write(rb)
        data = rb.end()
        self.buf += data

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self.schemas) + 1, data=data, encoding=encoding, name=name)
        self.schemas.append(schema)
        self._record_in_chunk(schema)
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]
    ) -> int:
        ch = Channel(
            id=len(self.channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            metadata=dict(metadata),
            schema_id=schema_id,
        )
        self.channels.append(ch)
        self._record_in_chunk(ch)
        return ch.id

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> None:
        """One message (the slow, general form of what :meth:`zentrack.messages.logfile.McapLog.write` inlines)."""
        buf = self.buf
        idx = self.index.get(channel_id)
        if idx is None:
            idx = self.index[channel_id] = array("Q")
        idx.append(log_time)
        idx.append(len(buf))
        buf += MESSAGE_HEAD(
            OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time
        )
        buf += data
        if len(buf) > self.chunk_size:
            self.finish_chunk()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        rb = RecordBuilder()
        Metadata(name=name, metadata=dict(data)).write(rb)
        rec = rb.end()
        self._metadata_indexes.append(
            MetadataIndex(offset=self._stream.tell(), length=len(rec), name=name)
        )
        self.metadata_count += 1
        self._emit(rec)

    def finish_chunk(self) -> None:
        """Write the open chunk (if it holds a message) and its message indexes."""
        if not self.index:
            return
        data = self.buf
        t0 = min(min(v[0::2]) for v in self.index.values())
        t1 = max(max(v[0::2]) for v in self.index.values())
        compressed = self._zstd.compress(data)
        # the Chunk record (as mcap.records.Chunk writes it), without copying the data again
        head = _CHUNK_HEAD(
            _OP_CHUNK,
            44 + len(compressed),
            t0,
            t1,
            len(data),
            zlib.crc32(data),
            4,
            b"zstd",
            len(compressed),
        )
        chunk_start = self._stream.tell()
        self._emit(head)
        self._emit(compressed)
        chunk_len = len(head) + len(compressed)
        index_start = chunk_start + chunk_len
        offsets: dict[int, int] = {}
        pieces: list[bytes] = []
        at = index_start
        for cid, flat in self.index.items():
            n = len(flat)
            self._channel_counts[cid] = self._channel_counts.get(cid, 0) + n // 2
            self.message_count += n // 2
            if _BIG_ENDIAN:  # pragma: no cover - the index is little-endian
                flat.byteswap()
            body = flat.tobytes()
            head = _MESSAGE_INDEX_HEAD(Opcode.MESSAGE_INDEX, 6 + 8 * n, cid, 8 * n)
            offsets[cid] = at
            pieces.append(head)
            pieces.append(body)
            at += len(head) + len(body)
        self._emit(b"".join(pieces))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=t0,
                message_end_time=t1,
                chunk_start_offset=chunk_start,
                chunk_length=chunk_len,
                message_index_offsets=offsets,
                message_index_length=at - index_start,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        self._start_time = t0 if self._start_time is None else min(self._start_time, t0)
        self._end_time = max(self._end_time, t1)
        self.buf = bytearray()
        self.index = {}

    def flush(self) -> None:
        self.finish_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """The last chunk, DataEnd, the summary, the footer and the closing magic.  (Schemas
        and channels never followed by a message are only in the summary, as with the mcap
        library's Writer.)"""
        self.finish_chunk()
        rb = RecordBuilder()
        DataEnd(data_section_crc=self._data_crc).write(rb)
        self._stream.write(rb.end())
        summary_start = self._stream.tell()
        sb = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: int, records: Iterable[Any]) -> None:
            start = sb.count
            for r in records:
                r.write(sb)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + start,
                    group_length=sb.count - start,
                )
            )

        group(Opcode.SCHEMA, self.schemas)
        group(Opcode.CHANNEL, self.channels)
        stats = Statistics(
            attachment_count=0,
            channel_count=len(self.channels),
            channel_message_counts=dict(self._channel_counts),
            chunk_count=len(self._chunk_indexes),
            message_count=self.message_count,
            message_end_time=self._end_time,
            message_start_time=self._start_time or 0,
            metadata_count=self.metadata_count,
            schema_count=len(self.schemas),
        )
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])  # none, but the group is listed as by the library
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc
        )
        self._stream.write(summary)
        rb = RecordBuilder()
        Footer(
            summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc
        ).write(rb)
        self._stream.write(rb.end())
        self._stream.write(_MAGIC)
