"""MCAP records parsed by us, every length and count checked against the bytes that must hold it.

The mcap library trusts a file's length fields: a corrupted one can ask for gigabytes, a run of zeros
is read as billions of empty records, and a bad string escapes as ``UnicodeDecodeError``. Here a record
is only read once its length fits in what is left of the file (or of its chunk), a chunk is
decompressed in bounded pieces up to the size it declares, and every failure is :class:`Damaged`,
which :class:`~rwmu_data.mcap_io.McapLog` reports. Records come back as ``mcap.records`` dataclasses,
built through their public constructors. The layout follows the MCAP specification
(https://mcap.dev/spec)::

    magic | Header | data records (Chunk, MessageIndex, Metadata, ...) | DataEnd | summary | Footer | magic
    record = opcode u8, length u64, body[length]
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field

import lz4.frame
import zstandard
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, Metadata, Schema, Statistics

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEAD = 9
"""Opcode (1 byte) and length (8 bytes) before every record body."""
FOOTER_BYTES = RECORD_HEAD + 20 + len(MAGIC)
"""Footer record (summary start, summary offset start, summary CRC) and the closing magic."""
MAX_CHUNK_BYTES = 1 << 31
"""Largest uncompressed chunk we read (2 GiB); recorders write 1 to 8 MiB chunks."""
_PIECE = 1 << 20

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_CHUNK_INDEX, OP_METADATA, OP_STATISTICS, OP_DATA_END = 0x08, 0x0C, 0x0B, 0x0F
KNOWN_OPCODES = frozenset(range(0x01, 0x10))
"""Opcodes the specification defines (0x00 is never a record)."""


class Damaged(Exception):
    """A record that cannot be what it claims to be. Internal: :class:`~rwmu_data.mcap_io.McapLog` reports it."""


class _Body:
    """A cursor over one record body; every read is checked against what is left."""

    def __init__(self, data: bytes | memoryview, what: str):
        self.data, self.pos, self.what = memoryview(data), 0, what

    def take(self, n: int) -> memoryview:
        if n > len(self.data) - self.pos:
            raise Damaged(f"{self.what}: a field of {n:,} bytes at byte {self.pos} of a {len(self.data):,}-byte record")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def text(self) -> str:
        raw = self.take(self.u32())
        try:
            return str(raw, "utf-8")
        except UnicodeDecodeError:
            raise Damaged(f"{self.what}: a string that is not UTF-8") from None

    def blob(self, width: int = 4) -> bytes:
        return bytes(self.take(self.u32() if width == 4 else self.u64()))

    def string_map(self) -> dict[str, str]:
        sub = _Body(self.take(self.u32()), self.what)
        out = {}
        while sub.pos < len(sub.data):
            key = sub.text()
            out[key] = sub.text()
        return out

    def int_map(self) -> dict[int, int]:
        raw = self.take(self.u32())
        if len(raw) % 10:
            raise Damaged(f"{self.what}: a map of {len(raw)} bytes, not a whole number of 10-byte entries")
        return {k: v for k, v in struct.iter_unpack("<HQ", raw)}

    def rest(self) -> bytes:
        return bytes(self.take(len(self.data) - self.pos))


def parse_record(opcode: int, body: bytes | memoryview):
    """The record of ``opcode`` from its body, or None for records rwmu does not use (indexes, attachments).

    Raises:
        Damaged: a field runs past the body or a string is not UTF-8.
    """
    b = _Body(body, f"record 0x{opcode:02x}")
    if opcode == OP_MESSAGE:
        channel_id, sequence, log_time, publish_time = b.u16(), b.u32(), b.u64(), b.u64()
        return Message(channel_id=channel_id, sequence=sequence, log_time=log_time, publish_time=publish_time,
                       data=b.rest())
    if opcode == OP_CHUNK:
        start, end, size, crc = b.u64(), b.u64(), b.u64(), b.u32()
        compression = b.text()
        return Chunk(message_start_time=start, message_end_time=end, uncompressed_size=size, uncompressed_crc=crc,
                     compression=compression, data=b.blob(width=8))
    if opcode == OP_CHANNEL:
        cid, sid, topic, encoding = b.u16(), b.u16(), b.text(), b.text()
        return Channel(id=cid, schema_id=sid, topic=topic, message_encoding=encoding, metadata=b.string_map())
    if opcode == OP_SCHEMA:
        sid, name, encoding = b.u16(), b.text(), b.text()
        return Schema(id=sid, name=name, encoding=encoding, data=b.blob())
    if opcode == OP_HEADER:
        return Header(profile=b.text(), library=b.text())
    if opcode == OP_FOOTER:
        return Footer(summary_start=b.u64(), summary_offset_start=b.u64(), summary_crc=b.u32())
    if opcode == OP_DATA_END:
        return DataEnd(data_section_crc=b.u32())
    if opcode == OP_METADATA:
        name = b.text()
        return Metadata(name=name, metadata=b.string_map())
    if opcode == OP_CHUNK_INDEX:
        start, end, offset, length = b.u64(), b.u64(), b.u64(), b.u64()
        index_offsets, index_length, compression = b.int_map(), b.u64(), b.text()
        return ChunkIndex(message_start_time=start, message_end_time=end, chunk_start_offset=offset,
                          chunk_length=length, message_index_offsets=index_offsets,
                          message_index_length=index_length, compression=compression, compressed_size=b.u64(),
                          uncompressed_size=b.u64())
    if opcode == OP_STATISTICS:
        count, schemas, channels, attachments, metadata, chunks = b.u64(), b.u16(), b.u32(), b.u32(), b.u32(), b.u32()
        start, end = b.u64(), b.u64()
        return Statistics(message_count=count, schema_count=schemas, channel_count=channels,
                          attachment_count=attachments, metadata_count=metadata, chunk_count=chunks,
                          message_start_time=start, message_end_time=end, channel_message_counts=b.int_map())
    return None


def split_records(data: bytes | memoryview, what: str):
    """Yield ``(opcode, body)`` of the records packed in ``data`` (a chunk's or the summary's).

    Raises:
        Damaged: a record's length runs past the end of ``data``, or an opcode is 0.
    """
    view, pos = memoryview(data), 0
    while pos < len(view):
        if len(view) - pos < RECORD_HEAD:
            raise Damaged(f"{what}: {len(view) - pos} stray bytes at its end")
        opcode, length = struct.unpack_from("<BQ", view, pos)
        if opcode == 0:
            raise Damaged(f"{what}: opcode 0 at byte {pos} (no record has it)")
        if length > len(view) - pos - RECORD_HEAD:
            raise Damaged(f"{what}: a record at byte {pos} claims {length:,} bytes, {len(view) - pos - RECORD_HEAD:,} "
                          "are left")
        yield opcode, view[pos + RECORD_HEAD:pos + RECORD_HEAD + length]
        pos += RECORD_HEAD + length


def chunk_data(chunk: Chunk) -> bytes:
    """A chunk's records, decompressed in bounded pieces: never more than the chunk declares, plus one piece.

    Raises:
        Damaged: unknown compression, data that does not decompress, or a size other than the declared one.
    """
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise Damaged(f"chunk declares {size:,} uncompressed bytes, more than rwmu reads in one chunk "
                      f"({MAX_CHUNK_BYTES:,})")
    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "zstd":
        data = _zstd(chunk.data, size)
    elif chunk.compression == "lz4":
        data = _lz4(chunk.data, size)
    else:
        raise Damaged(f"chunk compression {chunk.compression[:20]!r} is none of '', 'zstd', 'lz4'")
    if len(data) != size:
        raise Damaged(f"chunk holds {len(data):,} bytes of records, it declares {size:,}")
    return data


def _zstd(data: bytes, size: int) -> bytes:
    out, total = [], 0
    try:
        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=False) as r:
            while total <= size:
                piece = r.read(min(_PIECE, size + 1 - total))
                if not piece:
                    break
                out.append(piece)
                total += len(piece)
    except zstandard.ZstdError as e:
        raise Damaged(f"zstd data does not decompress ({e})") from None
    return b"".join(out)


def _lz4(data: bytes, size: int) -> bytes:
    d = lz4.frame.LZ4FrameDecompressor()
    out, total, first = [], 0, True
    try:
        while total <= size and not d.eof:
            piece = d.decompress(data if first else b"", max_length=min(_PIECE, size + 1 - total))
            first = False
            out.append(piece)
            total += len(piece)
            if d.needs_input:  # all input consumed before the frame's end
                break
    except RuntimeError as e:  # lz4.frame reports damage as RuntimeError
        raise Damaged(f"lz4 data does not decompress ({e})") from None
    if not d.eof:
        raise Damaged("lz4 data ends before its frame does")
    return b"".join(out)


@dataclass
class Summary:
    """What the summary section says the data section holds; ``problem`` says why it could not be used."""

    footer: Footer | None = None
    footer_offset: int | None = None
    """Byte offset of the Footer record; None when the file does not end in one (a truncated recording)."""
    chunk_index: dict[int, ChunkIndex] = field(default_factory=dict)
    """By chunk start offset."""
    statistics: Statistics | None = None
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    problem: str | None = None

    @property
    def usable(self) -> bool:
        return self.footer is not None and self.problem is None


def read_summary(f, size: int) -> Summary:
    """The Footer at the end of the file and, if its CRC holds, the summary section it points at."""
    out = Summary()
    if size < len(MAGIC) + FOOTER_BYTES:
        return out
    f.seek(size - FOOTER_BYTES)
    tail = f.read(FOOTER_BYTES)
    opcode, length = struct.unpack_from("<BQ", tail)
    if tail[-len(MAGIC):] != MAGIC or opcode != OP_FOOTER or length != 20:
        return out
    out.footer = parse_record(OP_FOOTER, tail[RECORD_HEAD:RECORD_HEAD + 20])
    out.footer_offset = footer_at = size - FOOTER_BYTES
    start = out.footer.summary_start
    if start == 0:
        return out
    if not len(MAGIC) <= start <= footer_at:
        out.problem = f"the footer puts the summary at byte {start:,}, outside the file's {footer_at:,} data bytes"
        return out
    f.seek(start)
    data = f.read(footer_at - start)
    if out.footer.summary_crc:
        crc = zlib.crc32(tail[:RECORD_HEAD + 16], zlib.crc32(data))
        if crc != out.footer.summary_crc:
            out.problem = "the summary section fails its CRC"
            return out
    try:
        for opcode, body in split_records(data, "summary section"):
            record = parse_record(opcode, body)
            if isinstance(record, ChunkIndex):
                out.chunk_index[record.chunk_start_offset] = record
            elif isinstance(record, Statistics):
                out.statistics = record
            elif isinstance(record, Channel):
                out.channels[record.id] = record
            elif isinstance(record, Schema):
                out.schemas[record.id] = record
    except Damaged as e:
        out.problem = str(e)
    return out


__all__ = ["MAGIC", "Damaged", "Summary", "chunk_data", "parse_record", "read_summary", "split_records"]
