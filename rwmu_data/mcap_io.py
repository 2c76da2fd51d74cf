"""Reading MCAP files front to back, with per-channel decoders and recovery of truncated recordings.

We always read sequentially (``mcap.stream_reader.StreamReader``) rather than through the summary
section: it costs nothing for complete files and it is the only way to read a recording that
crashed before writing its footer, where every complete chunk is still good.
"""

from __future__ import annotations

import json
import logging
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from rwmu_data.errors import IngestError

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
    private type store per factory, so the same type name may differ between files.
    """

    label = "rosbags"

    def __init__(self):
        from rosbags.typesys import Stores, get_typestore

        self._store = get_typestore(Stores.EMPTY)
        self._decoders: dict[int, Decoder] = {}

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Decoder | None:
        if message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg":
            return None
        if schema.id not in self._decoders:
            from rosbags.typesys import get_types_from_msg

            name = _ros2_name(schema.name)
            parts = schema.data.decode().split("=" * 80 + "\n")
            types = dict(get_types_from_msg(parts[0], name))
            for part in parts[1:]:
                head, _, body = part.partition("\n")
                types.update(get_types_from_msg(body, _ros2_name(head.removeprefix("MSG:").strip())))
            self._store.register(types)
            deserialize = self._store.deserialize_cdr
            self._decoders[schema.id] = lambda data, _n=name: deserialize(data, _n)
        return self._decoders[schema.id]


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


class McapLog:
    """One MCAP file, read front to back.

    Iterate :meth:`messages` once; afterwards ``channels``, ``schemas`` and ``truncation``
    describe what was read.

    Raises:
        IngestError: the file is missing or is not MCAP.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise IngestError(f"{self.path}: no such file")
        with open(self.path, "rb") as f:
            magic = f.read(8)
        if magic != b"\x89MCAP0\r\n":
            raise IngestError(f"{self.path}: not an MCAP file (it starts with {magic[:8]!r}, "
                              "MCAP files start with b'\\x89MCAP0\\r\\n')")
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.truncation: Truncation | None = None
        self.corrupt_chunks: list[tuple[int, str]] = []
        """(byte offset, reason) of each chunk whose data would not decompress or failed its CRC: skipped."""
        self.chunks: dict[str, int] = {}
        """Chunks read, per compression (``zstd``, ``lz4``, ``none`` for uncompressed)."""
        self.metadata: dict[str, dict[str, str]] = {}
        """The file's named key-value records (MCAP Metadata), e.g. ``rwmu.collect``."""

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """Yield ``(channel, message)`` in file order, for ``topics`` only if given."""
        size = os.path.getsize(self.path)
        with open(self.path, "rb") as f:
            # Chunks are opened here, one at a time: a chunk whose bytes are damaged mid-file (its length field
            # intact) is skipped and reported, and the chunks after it are still read.
            reader = StreamReader(f, record_size_limit=size + 1, emit_chunks=True)
            wanted: dict[int, bool] = {}
            good = 0
            footer = False
            try:
                for outer in reader.records:
                    if isinstance(outer, Chunk):
                        kind = outer.compression or "none"
                        self.chunks[kind] = self.chunks.get(kind, 0) + 1
                        try:
                            inner = breakup_chunk(outer, validate_crc=True)
                        except Exception as e:  # noqa: BLE001 - zstd, lz4 and CRC errors all mean a bad chunk
                            self.corrupt_chunks.append((good, f"{type(e).__name__}: {str(e)[:80]}"))
                            log.warning("%s: corrupt chunk at offset %d (%s): its messages are skipped, the "
                                        "chunks after it are read", self.path, good, type(e).__name__)
                            good = f.tell()
                            continue
                    else:
                        inner = [outer]
                    for record in inner:
                        yield from self._route(record, wanted, topics)
                        footer = footer or isinstance(record, Footer)
                    good = f.tell()
            except (EndOfFile, McapError, InvalidMagic, ValueError, EOFError, struct.error) as e:
                # A crash leaves a partial record (usually a chunk) at the end; all before it is good.
                # mcap returns short reads at EOF, so a cut inside a length field surfaces as struct.error.
                ended = isinstance(e, (EndOfFile, struct.error))
                reason = "no footer, file ends inside a record" if ended else f"{type(e).__name__}: {e}"
                self.truncation = Truncation(file_bytes=size, good_bytes=good, reason=reason)
                log.warning("%s: %s", self.path, self.truncation.describe())
                return
            if not footer:
                self.truncation = Truncation(file_bytes=size, good_bytes=good, reason="no footer")
                log.warning("%s: %s", self.path, self.truncation.describe())

    def _route(self, record, wanted: dict[int, bool], topics: set[str] | None) -> Iterator[tuple[Channel, Message]]:
        """Keep channels and schemas; yield the messages of the wanted topics."""
        if isinstance(record, Message):
            keep = wanted.get(record.channel_id)
            if keep is None:
                ch = self.channels.get(record.channel_id)
                if ch is None:
                    raise McapError(f"message on unknown channel id {record.channel_id}")
                keep = wanted[record.channel_id] = topics is None or ch.topic in topics
            if keep:
                yield self.channels[record.channel_id], record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)

    def schema_of(self, channel: Channel) -> Schema | None:
        return self.schemas.get(channel.schema_id) if channel.schema_id else None
