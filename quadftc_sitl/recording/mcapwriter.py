"""A chunked, indexed MCAP writer with a cheap ``add_message``.

``mcap.writer.Writer`` costs about 5 µs per message (a ``Message`` dataclass, a ``BytesIO``
record builder that seeks back to patch each length, a ``MessageIndex`` entry...), which is
most of the recorder's budget at 20-30k frames/s.  This writer produces the same file layout
(magic, Header, chunks each followed by their MessageIndex records, Metadata/Attachment
records between chunks, DataEnd, then the summary: Schemas, Channels, Statistics,
ChunkIndexes, AttachmentIndexes, MetadataIndexes, SummaryOffsets, Footer with the summary
CRC) but writes a Message record with one ``struct.pack`` into a list, and builds the
MessageIndex records from flat ``array('Q')`` buffers once per chunk.  Every record other
than Message and MessageIndex is serialised by ``mcap.records`` itself, so the two agree by
construction; the tests read the files back with ``mcap.reader`` (indexed and streaming,
CRCs validated).

Same public subset as ``mcap.writer.Writer``: ``start``, ``register_schema``,
``register_channel``, ``add_message``, ``add_metadata``, ``add_attachment``, ``flush``,
``finish``.  Messages get sequence 0 like ``Writer``'s default.  Schemas and channels are
written into the chunk open when they are registered (as ``Writer`` does) and repeated in the
summary.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from typing import IO, Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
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

__all__ = ["FastWriter", "COMPRESSIONS"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_MSG_FIXED = 2 + 4 + 8 + 8
_MSG_HEAD_LEN = _MSG_HEAD.size
_IDX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel, records byte length
_LITTLE = sys.byteorder == "little"
_NO_TIME = (1 << 64) - 1


def _compressor(name: str):
    if name == "":
        return None
    if name == "zstd":
        import zstandard

        c = zstandard.ZstdCompressor(level=1)
        return c.compress
    if name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    raise ValueError(f"unknown MCAP chunk compression {name!r} (known: '', 'lz4', 'zstd')")


COMPRESSIONS = ("", "lz4", "zstd")


class FastWriter:
    def __init__(self, stream: IO[bytes], *, chunk_size: int = 1024 * 1024, compression: str = "zstd") -> None:
        self._stream = stream
        self._chunk_size = int(chunk_size)
        self.compression = compression
        self._compress = _compressor(compression)
        self._rb = RecordBuilder()
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}  # channel -> messages, whole file
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._chunk_count = 0
        self._metadata_count = 0
        self._attachment_count = 0
        self._pos = 0  # bytes written to the stream so far (no tell() calls)
        self._finished = False
        self._reset_chunk()

    # ------------------------------------------------------------ chunk state
    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._chunk_len = 0
        # message time range of the open chunk; start > end while it holds no message
        self._chunk_start = _NO_TIME
        self._chunk_end = 0
        self._index: dict[int, array] = {}  # channel -> flat (log_time, offset) pairs

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._pos += len(data)

    def _record(self, rec: Any) -> bytes:
        rec.write(self._rb)
        return self._rb.end()

    def _chunk_record(self, data: bytes) -> None:
        self._parts.append(data)
        self._chunk_len += len(data)

    # ------------------------------------------------------------ public API
    def start(self, profile: str = "", library: str = "") -> None:
        self._write(MCAP_MAGIC)
        self._write(self._record(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        sc = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._schemas[sid] = sc
        self._chunk_record(self._record(sc))
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict | None = None) -> int:
        cid = len(self._channels) + 1
        ch = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels[cid] = ch
        self._counts[cid] = 0
        self._chunk_record(self._record(ch))
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """Append one Message record to the open chunk (closed when it exceeds chunk_size).
        Message counts come from the chunk's index when it is closed, not per message."""
        off = self._chunk_len
        n = len(data)
        parts = self._parts
        parts.append(_MSG_HEAD.pack(5, _MSG_FIXED + n, channel_id, sequence, log_time, publish_time))
        parts.append(data)
        self._chunk_len = off + _MSG_HEAD_LEN + n
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = array("Q")
        idx.append(log_time)
        idx.append(off)
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        if log_time < self._chunk_start:
            self._chunk_start = log_time
        if self._chunk_len > self._chunk_size:
            self._finalize_chunk()

    def add_pair(self, cid_a: int, data_a: bytes, cid_b: int, data_b: bytes, log_time: int,
                 publish_time: int) -> None:
        """``add_message(cid_a, ...)`` then ``add_message(cid_b, ...)`` at the same times (a
        raw frame and its decoded copy), the bookkeeping done once."""
        off = self._chunk_len
        na, nb = len(data_a), len(data_b)
        off_b = off + _MSG_HEAD_LEN + na
        parts = self._parts
        parts.append(_MSG_HEAD.pack(5, _MSG_FIXED + na, cid_a, 0, log_time, publish_time))
        parts.append(data_a)
        parts.append(_MSG_HEAD.pack(5, _MSG_FIXED + nb, cid_b, 0, log_time, publish_time))
        parts.append(data_b)
        self._chunk_len = off_b + _MSG_HEAD_LEN + nb
        index = self._index
        idx = index.get(cid_a)
        if idx is None:
            idx = index[cid_a] = array("Q")
        idx.append(log_time)
        idx.append(off)
        idx = index.get(cid_b)
        if idx is None:
            idx = index[cid_b] = array("Q")
        idx.append(log_time)
        idx.append(off_b)
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        if log_time < self._chunk_start:
            self._chunk_start = log_time
        if self._chunk_len > self._chunk_size:
            self._finalize_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._pos
        rec = self._record(Metadata(name=name, metadata=dict(data)))
        self._write(rec)
        self._metadata_count += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        offset = self._pos
        rec = self._record(Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data))
        self._write(rec)
        self._attachment_count += 1
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=len(rec),
                create_time=create_time,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and flush the stream."""
        self._finalize_chunk()
        self._stream.flush()

    # ------------------------------------------------------------ chunks
    def _finalize_chunk(self) -> None:
        if not self._index:
            return  # schemas/channels registered since stay pending for the next chunk
        counts = self._counts
        chunk_msgs = 0
        for cid, flat in self._index.items():
            k = len(flat) >> 1
            counts[cid] += k
            chunk_msgs += k
        data = b"".join(self._parts)
        compressed = self._compress(data) if self._compress is not None else data
        chunk = Chunk(
            compression=self.compression,
            data=compressed,
            message_start_time=self._chunk_start,
            message_end_time=self._chunk_end,
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data),
        )
        chunk_start = self._pos
        chunk_bytes = self._record(chunk)
        self._write(chunk_bytes)
        index_start = self._pos
        offsets: dict[int, int] = {}
        out = []
        n = 0
        for cid, flat in self._index.items():
            if not _LITTLE:  # pragma: no cover - MCAP is little-endian
                flat = array("Q", flat)
                flat.byteswap()
            body = flat.tobytes()
            offsets[cid] = index_start + n
            rec = _IDX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(body), cid, len(body)) + body
            out.append(rec)
            n += len(rec)
        self._write(b"".join(out))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=self._chunk_start,
                message_end_time=self._chunk_end,
                chunk_start_offset=chunk_start,
                chunk_length=len(chunk_bytes),
                message_index_offsets=offsets,
                message_index_length=n,
                compression=self.compression,
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        if self._message_count == 0:
            self._start_time, self._end_time = self._chunk_start, self._chunk_end
        else:
            self._start_time = min(self._start_time, self._chunk_start)
            self._end_time = max(self._end_time, self._chunk_end)
        self._message_count += chunk_msgs
        self._chunk_count += 1
        self._reset_chunk()

    # ------------------------------------------------------------ summary
    def finish(self) -> None:
        """Last chunk, DataEnd, summary, footer, magic.  Does not close the stream."""
        if self._finished:
            return
        self._finished = True
        if self._parts and not self._index:
            # schemas/channels registered after the last message: keep them in the data section
            self._write(b"".join(self._parts))
            self._reset_chunk()
        self._finalize_chunk()
        self._write(self._record(DataEnd(data_section_crc=0)))
        summary_start = self._pos
        groups: list[tuple[int, list[bytes]]] = [
            (Opcode.SCHEMA, [self._record(s) for s in self._schemas.values()]),
            (Opcode.CHANNEL, [self._record(c) for c in self._channels.values()]),
            (
                Opcode.STATISTICS,
                [
                    self._record(
                        Statistics(
                            message_count=self._message_count,
                            schema_count=len(self._schemas),
                            channel_count=len(self._channels),
                            attachment_count=self._attachment_count,
                            metadata_count=self._metadata_count,
                            chunk_count=self._chunk_count,
                            message_start_time=self._start_time,
                            message_end_time=self._end_time,
                            channel_message_counts=dict(self._counts),
                        )
                    )
                ],
            ),
            (Opcode.CHUNK_INDEX, [self._record(c) for c in self._chunk_indexes]),
            (Opcode.ATTACHMENT_INDEX, [self._record(a) for a in self._attachment_indexes]),
            (Opcode.METADATA_INDEX, [self._record(m) for m in self._metadata_indexes]),
        ]
        body: list[bytes] = []
        offsets: list[bytes] = []
        pos = summary_start
        for opcode, recs in groups:
            data = b"".join(recs)
            offsets.append(self._record(SummaryOffset(group_opcode=opcode, group_start=pos, group_length=len(data))))
            body.append(data)
            pos += len(data)
        summary_offset_start = pos
        summary = b"".join(body) + b"".join(offsets)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(summary)
        self._write(self._record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc)))
        self._write(MCAP_MAGIC)
        self._stream.flush()
