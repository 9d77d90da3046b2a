"""An MCAP writer whose message path is one ``struct`` pack and two appends (pure: no rclpy).

A drop-in for the subset of ``mcap.writer.Writer`` that :class:`tsmc_ros.io.bag.BagWriter`
uses (start, register_schema, register_channel, add_message, add_metadata, finish), writing the
same bytes for the same calls: magic, header, chunks (schemas and channels inside the chunk in
progress, then messages) each followed by its message indexes, metadata records where they were
added, data end, then the summary
(schemas, channels, statistics, chunk indexes, metadata indexes, summary offsets) and the
footer with the summary CRC. Every record but Message and MessageIndex is written by the
``mcap`` package's own record classes. Why not ``mcap.writer.Writer`` itself: its
``add_message`` builds a record object and makes six buffered writes per message, about 5 us
here, which at eight 1 kHz topics was a third of the recorder's CPU; this one takes about 1 us.

A chunk is written whole once its uncompressed records pass ``chunk_size`` bytes (and at
:meth:`finish`), so a writer killed mid-run leaves every earlier chunk complete and readable.
"""
from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections.abc import Iterable, Mapping
from typing import IO, Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)

MAGIC = b'\x89MCAP0\r\n'
COMPRESSIONS = ('zstd', 'lz4', '')
# zstd level: the mcap package's (zstandard's default, 3) gives its very bytes; the recorder
# writes level 1: 43 % less compression time for 1 % more bytes on a recorded run's messages
# (1.86 against 3.26 ns per byte, ratio 3.03 against 3.06), 0.5-1.1 points less recorder CPU in
# 15 s realtime runs (2026-12-25).
ZSTD_LEVEL_MCAP = 3
ZSTD_LEVEL_RECORDER = 1
# opcode, record length, channel id, sequence, log time, publish time (the data follows)
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_INDEX_HEAD = struct.Struct('<BQHI')        # opcode, record length, channel id, array bytes
_LITTLE = sys.byteorder == 'little'


class McapWriter:
    """Write one MCAP file to ``stream`` (binary, positioned at its start)."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 1 << 20,
                 compression: str = 'zstd', zstd_level: int = ZSTD_LEVEL_MCAP) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of zstd, lz4 or "", got {compression!r}')
        self._compress = _compressor(compression, zstd_level)
        self.compression = compression
        self.stream = stream
        self.chunk_size = int(chunk_size)
        self._chunk = bytearray()
        # per channel: (log time, offset in the chunk) pairs of the chunk being built
        self._index: dict[int, array[int]] = {}
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_messages = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start = 0
        self._end = 0
        self._chunks = 0
        self._metadata = 0

    # -- the data section -------------------------------------------------------------------
    def start(self, profile: str = '', library: str = 'tsmc_ros') -> None:
        self.stream.write(MAGIC)
        self._record(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        s = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._schemas[sid] = s
        self._in_chunk(s)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        cid = len(self._channels) + 1
        c = Channel(id=cid, topic=topic, message_encoding=message_encoding,
                    schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels[cid] = c
        self._in_chunk(c)
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """One message (times in ns; ``sequence`` fits 32 bits)."""
        chunk = self._chunk
        ix = self._index.get(channel_id)
        if ix is None:
            ix = self._index[channel_id] = array('Q')
        ix.append(log_time)
        ix.append(len(chunk))
        chunk += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                               sequence, log_time, publish_time)
        chunk += data
        if self._chunk_messages:
            if log_time < self._chunk_start:
                self._chunk_start = log_time
            if log_time > self._chunk_end:
                self._chunk_end = log_time
        else:
            self._chunk_start = self._chunk_end = log_time
        self._chunk_messages += 1
        if len(chunk) > self.chunk_size:
            self._finish_chunk()

    def add_messages(self, entries: Iterable[tuple[int, Any, bytes]],
                     channel_ids: Mapping[Any, int]) -> None:
        """:meth:`add_message` of each ``(log_time, key, data)`` in turn, on channel
        ``channel_ids[key]``, publish time = log time, sequence 0: the same bytes, in one loop
        (the recorder's batch; the call per message was a third of the writer's cost)."""
        chunk, index, size = self._chunk, self._index, self.chunk_size
        pack, op = _MESSAGE.pack, Opcode.MESSAGE
        lo, hi, n = self._chunk_start, self._chunk_end, self._chunk_messages
        for log_time, key, data in entries:
            cid = channel_ids[key]
            ix = index.get(cid)
            if ix is None:
                ix = index[cid] = array('Q')
            ix.append(log_time)
            ix.append(len(chunk))
            chunk += pack(op, _MESSAGE_FIXED + len(data), cid, 0, log_time, log_time)
            chunk += data
            if not n:
                lo = hi = log_time
            elif log_time < lo:
                lo = log_time
            elif log_time > hi:
                hi = log_time
            n += 1
            if len(chunk) > size:
                self._chunk_start, self._chunk_end, self._chunk_messages = lo, hi, n
                self._finish_chunk()
                chunk, index, n = self._chunk, self._index, 0
        self._chunk_start, self._chunk_end, self._chunk_messages = lo, hi, n

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record in the data section (the chunk in progress goes on)."""
        offset = self.stream.tell()
        length = self._record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._metadata += 1

    # -- the summary --------------------------------------------------------------------------
    def finish(self) -> None:
        """Write the last chunk, the data end, the summary and the footer (the stream stays
        open)."""
        self._finish_chunk()
        self._record(DataEnd(data_section_crc=0))
        summary_start = self.stream.tell()
        b = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[Any]) -> None:
            at = b.count
            for r in records:
                r.write(b)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + at,
                                         group_length=b.count - at))
        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0,
            metadata_count=self._metadata, chunk_count=self._chunks,
            message_start_time=self._start, message_end_time=self._end,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 20, summary_start, offset_start),
                         crc)
        self.stream.write(summary)
        self._record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                            summary_crc=crc))
        self.stream.write(MAGIC)

    # -- internals ----------------------------------------------------------------------------
    def _record(self, record: Any) -> int:
        b = RecordBuilder()
        record.write(b)
        data = b.end()
        self.stream.write(data)
        return len(data)

    def _in_chunk(self, record: Any) -> None:
        b = RecordBuilder()
        record.write(b)
        self._chunk += b.end()
        if len(self._chunk) > self.chunk_size and self._chunk_messages:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if not self._chunk_messages:
            return
        raw = bytes(self._chunk)
        packed = self._compress(raw)
        chunk = Chunk(compression=self.compression, data=packed,
                      message_start_time=self._chunk_start, message_end_time=self._chunk_end,
                      uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw))
        at = self.stream.tell()
        length = self._record(chunk)
        index_at = self.stream.tell()
        offsets: dict[int, int] = {}
        parts = []
        pos = index_at
        for cid, pairs in self._index.items():
            if not _LITTLE:
                pairs = array('Q', pairs)
                pairs.byteswap()
            body = pairs.tobytes()
            rec = _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(body), cid, len(body)) + body
            offsets[cid] = pos
            pos += len(rec)
            parts.append(rec)
            self._counts[cid] = self._counts.get(cid, 0) + len(pairs) // 2
        self.stream.write(b''.join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=at, chunk_length=length, message_index_offsets=offsets,
            message_index_length=pos - index_at, compression=self.compression,
            compressed_size=len(packed), uncompressed_size=len(raw)))
        if self._message_count:
            self._start = min(self._start, self._chunk_start)
            self._end = max(self._end, self._chunk_end)
        else:
            self._start, self._end = self._chunk_start, self._chunk_end
        self._message_count += self._chunk_messages
        self._chunks += 1
        self._chunk = bytearray()
        self._index = {}
        self._chunk_messages = 0


def _compressor(compression: str, zstd_level: int) -> Any:
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdCompressor(level=zstd_level).compress
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.compress
    return bytes
