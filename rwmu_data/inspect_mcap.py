"""What an MCAP file holds, per channel, and whether we can decode it: ``rwmu-data inspect FILE``.

One front-to-back pass over the file (:class:`~rwmu_data.mcap_io.McapLog`) counts messages and
times per channel; only each channel's first message is decoded, to say whether ingest can read it.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from mcap.records import Channel, Schema

from rwmu_data.mcap_io import ChannelDecoders, McapLog, Truncation

__all__ = ["ChannelSummary", "McapInspection", "format_inspection", "inspect_mcap"]


@dataclass(kw_only=True)
class ChannelSummary:
    """One channel of an MCAP file: what it carries, how much, how often, and whether it decodes."""

    channel_id: int
    topic: str
    schema_name: str
    """Message type, e.g. ``sensor_msgs/msg/JointState``; empty for schemaless channels."""
    schema_encoding: str
    """``ros2msg``, ``protobuf``, ``jsonschema``, ...; empty for schemaless channels."""
    message_encoding: str
    """``cdr``, ``protobuf``, ``json``, ..."""
    message_count: int = 0
    first_log_time_ns: int | None = None
    """Earliest ``log_time`` on the channel (None without messages)."""
    last_log_time_ns: int | None = None
    """Latest ``log_time`` on the channel (None without messages)."""
    decodes: bool | None = None
    """Whether the first message decoded; None when there was no message to try and a decoder exists."""
    decode_error: str | None = None
    """One-line reason when ``decodes`` is False."""

    @property
    def rate_hz(self) -> float | None:
        """Mean rate, ``(count - 1) / (last - first)``; None with fewer than two distinct times."""
        if self.message_count < 2 or self.last_log_time_ns == self.first_log_time_ns:
            return None
        return (self.message_count - 1) * 1e9 / (self.last_log_time_ns - self.first_log_time_ns)


@dataclass(kw_only=True)
class McapInspection:
    """File-level facts about one MCAP file and a :class:`ChannelSummary` per channel."""

    path: Path
    size_bytes: int
    profile: str | None
    """From the MCAP header (``ros2``, or empty); None if the header could not be read."""
    library: str | None
    """The writer library named in the MCAP header; None if the header could not be read."""
    channels: list[ChannelSummary] = field(default_factory=list)
    """Sorted by topic, then channel id."""
    truncation: Truncation | None = None
    """Set when the file has no footer (a recording that crashed); everything before the cut was read."""
    corrupt_chunks: list[tuple[int, str]] = field(default_factory=list)
    """(byte offset, reason) of damaged chunks (failed CRC, would not decompress); the chunks after them were read."""
    damage: list[str] = field(default_factory=list)
    """Every other sign of damage (unreadable records, a summary that disagrees with the data)."""
    integrity: str = ""
    """How far the file can vouch for its bytes: chunk CRCs, a data section CRC, or none (damage undetectable)."""
    chunks: dict[str, int] = field(default_factory=dict)
    """Chunks per compression (``zstd``, ``lz4``, ``none``); empty for an unchunked file."""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    """Named key-value records (MCAP Metadata), e.g. ``rwmu.collect``: how ``rwmu-data collect`` made the log."""

    @property
    def start_ns(self) -> int | None:
        """Earliest ``log_time``; None without messages."""
        return min((c.first_log_time_ns for c in self.channels if c.message_count), default=None)

    @property
    def end_ns(self) -> int | None:
        """Latest ``log_time``; None without messages."""
        return max((c.last_log_time_ns for c in self.channels if c.message_count), default=None)

    def to_json(self) -> dict:
        """Everything :func:`format_inspection` shows, as plain JSON types (``rwmu-data inspect --json``)."""
        return {"path": str(self.path), "size_bytes": self.size_bytes, "library": self.library,
                "profile": self.profile, "messages": self.message_count, "start_ns": self.start_ns,
                "end_ns": self.end_ns, "duration_s": self.duration_s, "chunks": self.chunks,
                "truncation": self.truncation.describe() if self.truncation else None,
                "corrupt_chunks": [{"offset": o, "reason": r} for o, r in self.corrupt_chunks],
                "damage": self.damage, "integrity": self.integrity,
                "metadata": self.metadata,
                "channels": [{**asdict(c), "rate_hz": c.rate_hz} for c in self.channels]}

    @property
    def message_count(self) -> int:
        return sum(c.message_count for c in self.channels)

    @property
    def truncated(self) -> bool:
        return self.truncation is not None

    @property
    def duration_s(self) -> float | None:
        """Span of ``log_time`` over all messages; None without messages."""
        return (self.end_ns - self.start_ns) / 1e9 if self.start_ns is not None else None

    def channel(self, topic: str) -> ChannelSummary:
        """The first channel on ``topic``.

        Raises:
            KeyError: no channel has that topic.
        """
        for c in self.channels:
            if c.topic == topic:
                return c
        topics = sorted({c.topic for c in self.channels})
        raise KeyError(f"{self.path}: no channel on topic {topic!r}; topics: {topics}")


def _one_line(e: Exception) -> str:
    text = f"{type(e).__name__}: {e}".strip().splitlines()
    return text[0][:200] if text else type(e).__name__


def _summary(channel: Channel, schema: Schema | None) -> ChannelSummary:
    return ChannelSummary(channel_id=channel.id, topic=channel.topic, schema_name=schema.name if schema else "",
                          schema_encoding=schema.encoding if schema else "", message_encoding=channel.message_encoding)


def _get_decoder(decoders: ChannelDecoders, channel: Channel, schema: Schema | None, summary: ChannelSummary):
    # The ROS 2 schema parser prints to stderr before raising; the reason is kept in `decode_error`.
    with contextlib.redirect_stderr(io.StringIO()):
        decoder = decoders.get(channel, schema)
    if decoder is None:
        summary.decodes, summary.decode_error = False, decoders.errors.get(channel.id, "no decoder")
    return decoder


def inspect_mcap(path: str | Path) -> McapInspection:
    """Read ``path`` once and summarize every channel, decoding only its first message.

    Raises:
        IngestError: the file is missing, is not MCAP, or is damaged from its first record on.
    """
    log = McapLog(path)
    decoders = ChannelDecoders()
    summaries: dict[int, ChannelSummary] = {}
    for channel, message in log.messages():
        s = summaries.get(channel.id)
        t = message.log_time
        if s is None:
            schema = log.schema_of(channel)
            s = summaries[channel.id] = _summary(channel, schema)
            s.first_log_time_ns = s.last_log_time_ns = t
            decoder = _get_decoder(decoders, channel, schema, s)
            if decoder is not None:
                try:
                    decoder(message.data)
                    s.decodes = True
                except Exception as e:  # noqa: BLE001 - third-party decoders raise anything
                    s.decodes, s.decode_error = False, _one_line(e)
        s.message_count += 1
        s.first_log_time_ns = min(s.first_log_time_ns, t)
        s.last_log_time_ns = max(s.last_log_time_ns, t)
    for channel in log.channels.values():
        if channel.id not in summaries:  # no messages: we can still say whether a decoder can be built
            schema = log.schema_of(channel)
            summaries[channel.id] = s = _summary(channel, schema)
            _get_decoder(decoders, channel, schema, s)
    header = log.header
    return McapInspection(
        path=log.path, size_bytes=log.path.stat().st_size, profile=header.profile if header else None,
        library=header.library if header else None, truncation=log.truncation, corrupt_chunks=log.corrupt_chunks,
        damage=log.damage, integrity=log.integrity, chunks=log.chunks, metadata=log.metadata,
        channels=sorted(summaries.values(), key=lambda c: (c.topic, c.channel_id)))


def _decodes_cell(c: ChannelSummary) -> str:
    if c.decodes:
        return "yes"
    if c.decodes is None:
        return "- (no messages)"
    return f"NO: {c.decode_error}"


def _stamp(t_ns: int | None) -> str:
    """``log_time`` as UTC date and time, with the raw nanoseconds (robot clocks may not be wall time)."""
    if t_ns is None:
        return "-"
    return f"{datetime.fromtimestamp(t_ns / 1e9, UTC).isoformat(timespec='milliseconds')} ({t_ns} ns)"


def _short(value: str, width: int = 60) -> str:
    """One line of at most ``width`` characters (rosbag2 stores a whole YAML document as one value)."""
    line = " ".join(value.split())
    return line if len(line) <= width else f"{line[:width]}... ({len(value):,} chars)"


def format_inspection(insp: McapInspection) -> str:
    """A few header lines and a fixed-width table of channels, for a terminal."""
    dur = f"{insp.duration_s:.3f} s" if insp.duration_s is not None else "-"
    n = len(insp.channels)
    lines = [
        f"file:      {insp.path}",
        f"size:      {insp.size_bytes:,} bytes",
        f"writer:    library {insp.library!r}, profile {insp.profile!r}" if insp.library is not None
        else "writer:    (no MCAP header)",
        f"messages:  {insp.message_count:,} on {n} channel{'s' if n != 1 else ''}",
        f"start:     {_stamp(insp.start_ns)}",
        f"end:       {_stamp(insp.end_ns)}",
        f"duration:  {dur}",
        "chunks:    " + (", ".join(f"{k} {v:,}" for k, v in sorted(insp.chunks.items())) or "none (unchunked)"),
        f"integrity: {insp.integrity}",
        f"truncated: {insp.truncation.describe() if insp.truncation else 'no'}",
        *(f"damaged chunk at byte {off:,}: {why}" for off, why in insp.corrupt_chunks),
        *(f"damage:    {what}" for what in insp.damage),
        *(f"metadata:  {name}: " + ", ".join(f"{k}={_short(v)}" for k, v in data.items())
          for name, data in sorted(insp.metadata.items())),
        "",
    ]
    head = ("topic", "type", "encoding", "count", "rate Hz", "decodes")
    rows = [(c.topic, c.schema_name or "-",
             c.message_encoding + (f" ({c.schema_encoding})" if c.schema_encoding else ""),
             f"{c.message_count:,}", f"{c.rate_hz:.1f}" if c.rate_hz is not None else "-", _decodes_cell(c))
            for c in insp.channels]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head) - 1)]
    right = {3, 4}  # numbers align right

    def fmt(row: tuple[str, ...]) -> str:
        cells = [v.rjust(w) if i in right else v.ljust(w)
                 for i, (v, w) in enumerate(zip(row[:-1], widths, strict=True))]
        return "  ".join([*cells, row[-1]])

    lines += [fmt(head), "  ".join("-" * w for w in [*widths, len(head[-1])]), *map(fmt, rows)]
    if not rows:
        lines.append("(no channels)")
    return "\n".join(lines)
