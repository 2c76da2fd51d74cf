"""Reading MCAP files front to back, with per-channel decoders, recovery of truncated recordings and damage reports.

We always read sequentially rather than through the summary section: it costs nothing for complete
files and it is the only way to read a recording that crashed before writing its footer, where every
complete chunk is still good. Records are parsed by :mod:`rwmu_data.mcap_records`, which checks every
length against the bytes that must hold it; the summary section, where the file has one, is only used
to check the data section against it (chunks where its index puts them, message counts) and to find
the next chunk after a damaged stretch.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from rwmu_data.errors import IngestError
from rwmu_data.mcap_records import (
    KNOWN_OPCODES,
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_MESSAGE,
    OP_SCHEMA,
    RECORD_HEAD,
    Damaged,
    Summary,
    chunk_data,
    parse_record,
    read_summary,
    split_records,
)

log = logging.getLogger(__name__)

Decoder = Callable[[bytes], Any]


class JsonDecoderFactory:
    """Decodes ``json`` message encoding (schema-less or with a jsonschema) into dicts."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Decoder | None:
        if message_encoding != "json":
            return None
        return json.loads


class RosbagsDecoderFactory:
    """ROS 2 CDR through rosbags' generated deserialisers: about 1.8x mcap-ros2-support's speed here.

    The schema text (``ros2msg``, dependencies appended after ``=====`` lines) is registered in a
    type store of its own, so the same type name may differ between files; the deserialiser made for
    a schema text is kept for the process (:data:`_ROSBAGS_CACHE`), as building it costs more than
    decoding a short log.
    """

    label = "rosbags"

    def __init__(self):
        self._decoders: dict[int, Decoder] = {}

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Decoder | None:
        if message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg":
            return None
        if schema.id not in self._decoders:
            key = (schema.name, bytes(schema.data))
            decoder = _ROSBAGS_CACHE.get(key)
            if decoder is None:
                decoder = _rosbags_decoder(schema)
                if len(_ROSBAGS_CACHE) >= _ROSBAGS_CACHE_SIZE:
                    _ROSBAGS_CACHE.clear()
                _ROSBAGS_CACHE[key] = decoder
            self._decoders[schema.id] = decoder
        return self._decoders[schema.id]


_ROSBAGS_CACHE: dict[tuple[str, bytes], Decoder] = {}
"""(schema name, schema text) -> deserialiser, shared by every file read in this process."""
_ROSBAGS_CACHE_SIZE = 256


def _rosbags_decoder(schema: Schema) -> Decoder:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    name = _ros2_name(schema.name)
    parts = schema.data.decode().split("=" * 80 + "\n")
    types = dict(get_types_from_msg(parts[0], name))
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        types.update(get_types_from_msg(body, _ros2_name(head.removeprefix("MSG:").strip())))
    store.register(types)
    deserialize = store.deserialize_cdr
    return lambda data: deserialize(data, name)


def _ros2_name(name: str) -> str:
    """``pkg/Type`` (old-style) -> ``pkg/msg/Type``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def decoder_factories() -> list:
    """Fresh decoder factories: they cache decoders by schema id, which is only unique within one file.

    rosbags first (fast); mcap-ros2-support takes what rosbags cannot parse.
    """
    return [RosbagsDecoderFactory(), Ros2DecoderFactory(), ProtobufDecoderFactory(), JsonDecoderFactory()]


@dataclass
class ChannelDecoders:
    """Builds one decoder per channel, once; remembers why a channel cannot be decoded."""

    factories: list = field(default_factory=decoder_factories)
    decoders: dict[int, Decoder | None] = field(default_factory=dict)
    errors: dict[int, str] = field(default_factory=dict)

    def get(self, channel: Channel, schema: Schema | None) -> Decoder | None:
        if channel.id in self.decoders:
            return self.decoders[channel.id]
        decoder, failures = None, []
        for factory in self.factories:
            try:
                # The ROS 2 schema parser prints to stderr before raising (a damaged schema: raw bytes); the
                # reason is kept in `errors`.
                with contextlib.redirect_stderr(io.StringIO()):
                    decoder = factory.decoder_for(channel.message_encoding, schema)
            except Exception as e:  # noqa: BLE001 - third-party schema parsers raise anything
                who = getattr(factory, "label", type(factory).__module__.split(".")[0])
                failures.append(f"{who}: {type(e).__name__}: {' '.join(str(e).split())}"[:160])
                continue
            if decoder is not None:
                break
        error = None if decoder is not None else "; ".join(failures) or None
        if decoder is None and error is None:
            schema_enc = schema.encoding if schema is not None else "none"
            error = f"no decoder for message encoding {channel.message_encoding!r} (schema encoding {schema_enc!r})"
        self.decoders[channel.id] = decoder
        if error:
            self.errors[channel.id] = error
        return decoder


MAX_LOG_TIME_NS = 2**63 - 1
"""Times past this do not fit the int64 nanoseconds every timeline is kept in."""
_UNKNOWN_RUN = 16
"""Unknown opcodes in a row after which the bytes are taken for damage, not for records of a newer MCAP."""


@dataclass
class Truncation:
    """What was lost from a recording that has no footer."""

    file_bytes: int
    good_bytes: int
    reason: str

    @property
    def lost_bytes(self) -> int:
        return self.file_bytes - self.good_bytes

    def describe(self) -> str:
        pct = 100.0 * self.lost_bytes / max(self.file_bytes, 1)
        return (f"truncated recording ({self.reason}): recovered everything up to byte {self.good_bytes:,}, "
                f"lost the last {self.lost_bytes:,} bytes ({pct:.1f}% of the file)")


class _Stop(Exception):
    """The data section cannot be read on from here (internal to :meth:`McapLog.messages`)."""


class McapLog:
    """One MCAP file, read front to back, with whatever damage it shows reported rather than raised.

    Iterate :meth:`messages` once; afterwards ``channels``, ``schemas``, ``truncation``, ``corrupt_chunks``
    and ``damage`` describe what was read.

    Args:
        path: the ``.mcap`` file.
        keep_damaged: also yield the messages of chunks that fail their CRC (or cannot be parsed to their
            end); by default they are dropped. Either way each such chunk is listed in ``corrupt_chunks``.

    Raises:
        IngestError: the file is missing or is not MCAP.
    """

    def __init__(self, path: str | Path, keep_damaged: bool = False):
        self.path = Path(path)
        if not self.path.is_file():
            raise IngestError(f"{self.path}: no such file")
        with open(self.path, "rb") as f:
            magic = f.read(8)
        if magic != MAGIC:
            raise IngestError(f"{self.path}: not an MCAP file (it starts with {magic[:8]!r}, "
                              "MCAP files start with b'\\x89MCAP0\\r\\n')")
        self.keep_damaged = keep_damaged
        self.header: Header | None = None
        """The MCAP header (profile, writer library); None if the file does not start with one."""
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.truncation: Truncation | None = None
        self.corrupt_chunks: list[tuple[int, str]] = []
        """(byte offset, reason) of each chunk that failed its CRC or would not decompress or parse."""
        self.damage: list[str] = []
        """Every other sign of damage: unreadable records, a summary that disagrees with the data, ..."""
        self.chunks: dict[str, int] = {}
        """Chunks read, per compression (``zstd``, ``lz4``, ``none`` for uncompressed)."""
        self.crc_chunks = 0
        """Chunks that carry a CRC of their records (checked on reading)."""
        self.data_crc = False
        """Whether the data section carried a CRC (in its DataEnd record), checked on reading."""
        self.metadata: dict[str, dict[str, str]] = {}
        """The file's named key-value records (MCAP Metadata), e.g. ``rwmu.collect``."""
        self.summary = Summary()
        self.message_counts: dict[int, int] = {}
        """Messages read per channel id, every topic (those of damaged chunks only with ``keep_damaged``)."""
        self._undefined: dict[int, int] = {}
        self._late = 0

    @property
    def checked(self) -> bool:
        """Whether damage to the messages can be detected: every chunk or the whole data section has a CRC."""
        n_chunks = sum(self.chunks.values())
        return self.data_crc or (n_chunks > 0 and self.crc_chunks == n_chunks)

    @property
    def integrity(self) -> str:
        """One line on how far the file can vouch for its own bytes."""
        n_chunks = sum(self.chunks.values())
        if self.data_crc:
            return "data section CRC: damage is detected"
        if n_chunks and self.crc_chunks == n_chunks:
            return f"chunk CRCs ({n_chunks:,} chunks): damage to messages is detected"
        if self.crc_chunks:
            return (f"only {self.crc_chunks:,} of {n_chunks:,} chunks carry a CRC: damage to the others cannot be "
                    "detected")
        return "no CRCs: damage to the messages cannot be detected"

    @property
    def damaged(self) -> bool:
        """Whether any damage was found (a truncation included)."""
        return bool(self.truncation or self.corrupt_chunks or self.damage)

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """Yield ``(channel, message)`` in file order, for ``topics`` only if given.

        Raises:
            IngestError: the file is damaged from its first record on, so that nothing in it can be read.
        """
        size = os.path.getsize(self.path)
        wanted: dict[int, bool] = {}
        seen_chunks: dict[int, int] = {}
        with open(self.path, "rb") as f:
            self.summary = read_summary(f, size)
            if self.summary.problem:
                self.damage.append(f"summary section unusable ({self.summary.problem}); the data section is read "
                                   "without it")
            end = self.summary.footer_offset if self.summary.footer is not None else size
            pos, good, data_crc, read_any = len(MAGIC), 0, zlib.crc32(MAGIC), False
            unknown_run = 0
            f.seek(pos)
            while True:
                try:
                    if pos >= end:
                        break
                    head = f.read(RECORD_HEAD)
                    if len(head) < RECORD_HEAD:
                        raise EOFError
                    opcode, length = struct.unpack("<BQ", head)
                    if opcode == 0:
                        raise _Stop(f"byte {pos:,}: opcode 0, which no record has")
                    if length > end - pos - RECORD_HEAD:
                        if self.summary.footer is None:
                            raise EOFError
                        raise _Stop(f"byte {pos:,}: a record claims {length:,} bytes, only {end - pos - RECORD_HEAD:,} "
                                    "are left before the footer")
                    body = f.read(length)
                    if opcode not in KNOWN_OPCODES:
                        unknown_run += 1
                        if unknown_run >= _UNKNOWN_RUN:
                            raise _Stop(f"byte {pos:,}: {_UNKNOWN_RUN} records in a row of no known kind")
                        self.damage.append(f"byte {pos:,}: a record of unknown opcode 0x{opcode:02x} "
                                           f"({length:,} bytes), skipped")
                    else:
                        unknown_run = 0
                except EOFError:
                    self.truncation = Truncation(file_bytes=size, good_bytes=good,
                                                 reason="no footer, file ends inside a record")
                    break
                except _Stop as stop:
                    resume = min((o for o in self.summary.chunk_index if o > pos), default=None)
                    if resume is None or not self.summary.usable:
                        if not read_any:
                            raise IngestError(f"{self.path}: damaged MCAP file, nothing in it can be read "
                                              f"({stop}); restore the file from its source") from None
                        self.damage.append(f"{stop}: the {end - pos:,} bytes from there on could not be read")
                        break
                    self.damage.append(f"{stop}: bytes {pos:,} to {resume:,} skipped, reading on at the next chunk "
                                       "the summary indexes")
                    pos = good = resume
                    f.seek(pos)
                    continue
                record_at, pos = pos, pos + RECORD_HEAD + length
                read_any = True
                if opcode != OP_DATA_END:  # the data section's CRC covers every byte before its DataEnd
                    data_crc = zlib.crc32(body, zlib.crc32(head, data_crc))
                try:
                    record = parse_record(opcode, body)
                except Damaged as e:
                    if opcode == OP_CHUNK:
                        self.chunks["unreadable"] = self.chunks.get("unreadable", 0) + 1
                        self.corrupt_chunks.append((record_at, f"{e}; its messages are lost"))
                    else:
                        self.damage.append(f"byte {record_at:,}: record 0x{opcode:02x} unreadable ({e}), skipped")
                    good = pos
                    continue
                if isinstance(record, DataEnd):
                    self._data_end(record, data_crc)
                    good = pos
                    break
                if record_at == len(MAGIC):
                    if isinstance(record, Header):
                        self.header = record
                    else:
                        self.damage.append("the file does not start with a Header record")
                if isinstance(record, Chunk):
                    seen_chunks[record_at] = pos - record_at
                    yield from self._chunk(record, record_at, wanted, topics)
                elif isinstance(record, Footer):
                    break
                else:
                    yield from self._route(record, wanted, topics)
                good = pos
        if self.truncation is None and self.summary.footer is None:
            self.truncation = Truncation(file_bytes=size, good_bytes=good, reason="no footer")
        if self.truncation is not None:
            log.warning("%s: %s", self.path, self.truncation.describe())
        self._cross_check(seen_chunks)

    def _data_end(self, record: DataEnd, crc: int) -> None:
        if record.data_section_crc:
            self.data_crc = True
            if record.data_section_crc != crc:
                self.damage.append("the data section fails its CRC (in its DataEnd record): some of its bytes "
                                   "changed after writing")

    def _chunk(self, chunk: Chunk, offset: int, wanted, topics) -> Iterator[tuple[Channel, Message]]:
        """The records of one chunk: all of them if it is whole, none (or those parsed, ``keep_damaged``) if not."""
        kind = chunk.compression or "none"
        self.chunks[kind] = self.chunks.get(kind, 0) + 1
        expects_crc = self.crc_chunks > 0  # a writer puts CRCs on all its chunks or on none (rosbag2: none)
        if chunk.uncompressed_crc:
            self.crc_chunks += 1
        records, problem = [], None
        try:
            data = chunk_data(chunk)
            if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
                problem = "fails its CRC"
            elif not chunk.uncompressed_crc and expects_crc:
                problem = "carries no CRC, where the rest of the file does"
            for opcode, body in split_records(data, "chunk"):
                if opcode not in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                    raise Damaged(f"chunk: a record of opcode 0x{opcode:02x}, which chunks do not hold")
                records.append(parse_record(opcode, body))
        except Damaged as e:
            problem = problem or str(e)
        if problem is None:
            for record in records:
                yield from self._route(record, wanted, topics)
            return
        n = sum(isinstance(r, Message) for r in records)
        fate = (f"{n:,} messages kept (--keep-damaged)" if self.keep_damaged else
                f"{n:,} messages dropped" if n else "its messages are lost")
        self.corrupt_chunks.append((offset, f"{problem}; {fate}"))
        log.warning("%s: damaged chunk at byte %d (%s): %s; the chunks after it are read", self.path, offset,
                    problem, fate)
        if self.keep_damaged:
            for record in records:
                yield from self._route(record, wanted, topics)

    def _route(self, record, wanted: dict[int, bool], topics: set[str] | None) -> Iterator[tuple[Channel, Message]]:
        """Keep channels and schemas; yield the messages of the wanted topics."""
        if isinstance(record, Message):
            self.message_counts[record.channel_id] = self.message_counts.get(record.channel_id, 0) + 1
            keep = wanted.get(record.channel_id)
            if keep is None:
                ch = self.channels.get(record.channel_id) or self._summary_channel(record.channel_id)
                if ch is None:
                    self._undefined[record.channel_id] = self._undefined.get(record.channel_id, 0) + 1
                    return
                keep = wanted[record.channel_id] = topics is None or ch.topic in topics
            if record.log_time > MAX_LOG_TIME_NS:
                self._late += 1
                return
            if keep:
                yield self.channels[record.channel_id], record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)

    def _summary_channel(self, channel_id: int) -> Channel | None:
        """A channel whose own record was lost (in a damaged chunk), from the summary's copy."""
        ch = self.summary.channels.get(channel_id) if self.summary.usable else None
        if ch is not None:
            self.channels[ch.id] = ch
            if ch.schema_id and ch.schema_id not in self.schemas and ch.schema_id in self.summary.schemas:
                self.schemas[ch.schema_id] = self.summary.schemas[ch.schema_id]
        return ch

    def _cross_check(self, seen_chunks: dict[int, int]) -> None:
        """What the summary says the data section holds, against what was read."""
        if self._undefined:
            self.damage.append(f"{sum(self._undefined.values()):,} messages on channel ids no record defines "
                               f"({', '.join(map(str, sorted(self._undefined)[:5]))}), skipped")
        if self._late:
            self.damage.append(f"{self._late:,} messages with a log_time past 2^63 - 1 ns, skipped")
        s = self.summary
        if not s.usable or self.truncation is not None:
            return
        for ch in s.channels.values():  # channels that never carried a message may be listed only here
            self.channels.setdefault(ch.id, ch)
        for schema in s.schemas.values():
            self.schemas.setdefault(schema.id, schema)
        missing = sorted(o for o, ix in s.chunk_index.items() if seen_chunks.get(o) != ix.chunk_length)
        extra = sorted(o for o in seen_chunks if o not in s.chunk_index)
        if missing or extra:
            self.damage.append(f"the data section does not match the summary's chunk index: {len(missing):,} of its "
                               f"{len(s.chunk_index):,} chunks are not where it puts them"
                               + (f" (first at byte {missing[0]:,})" if missing else "")
                               + (f", {len(extra):,} chunks it does not list (first at byte {extra[0]:,})"
                                  if extra else ""))
        if s.statistics is not None and not self.corrupt_chunks:
            counts = self.message_counts
            n = sum(counts.values())
            per_channel = {k: v for k, v in s.statistics.channel_message_counts.items() if v}
            if n != s.statistics.message_count or (per_channel and counts != per_channel):
                self.damage.append(f"the summary counts {s.statistics.message_count:,} messages, the data section "
                                   f"holds {n:,}" + ("" if n != s.statistics.message_count else
                                                     " but on other channels"))

    def schema_of(self, channel: Channel) -> Schema | None:
        return self.schemas.get(channel.schema_id) if channel.schema_id else None
