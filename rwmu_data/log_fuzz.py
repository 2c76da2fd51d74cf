"""Damaged copies of a log, and what ingest and inspect make of each: the fuzz behind ``tests/test_damaged_logs.py``
and ``scripts/fuzz_logs.py``.

A log is rewritten in one of four MCAP layouts (:data:`LAYOUTS`), then damaged once per mutant: a bit flip,
a byte range overwritten, a truncation, a top-level record duplicated or deleted. Each mutant is inspected
and ingested in-process, and sorted into one :data:`OUTCOMES`: the project's own error, frames identical to
the undamaged log's, a successful ingest whose report names the damage, a silent change (different frames
and nothing reported), or a crash (any other exception). On a log with CRCs a silent change is a bug; on
one without, its report says that damage cannot be detected.
"""

from __future__ import annotations

import struct
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from rwmu_data.errors import ConfigError, RwmuError
from rwmu_data.ingest import FileReport, IngestConfig, read_log
from rwmu_data.inspect_mcap import inspect_mcap
from rwmu_data.mcap_io import McapLog
from rwmu_data.mcap_records import MAGIC, RECORD_HEAD
from rwmu_data.profile import Profile

LAYOUTS = {
    "zstd-crc": {"compression": CompressionType.ZSTD, "use_chunking": True, "enable_crcs": True},
    "lz4-crc": {"compression": CompressionType.LZ4, "use_chunking": True, "enable_crcs": True},
    "none-nocrc": {"compression": CompressionType.NONE, "use_chunking": True, "enable_crcs": False},
    "unchunked": {"compression": CompressionType.NONE, "use_chunking": False, "enable_crcs": False},
}
"""MCAP layouts: zstd and lz4 chunks with CRCs, uncompressed chunks without CRCs, no chunks (no CRCs)."""
MUTATIONS = ("bitflip", "overwrite", "truncate", "duplicate", "delete")
OUTCOMES = ("error", "identical", "reported", "silent", "crash")


def write_layout(src: str | Path, dst: str | Path, layout: str, chunk_size: int = 8 * 1024) -> Path:
    """Copy every schema, channel and message of ``src`` (bytes unchanged, file order) into ``dst`` in ``layout``.

    Raises:
        ConfigError: an unknown layout.
    """
    if layout not in LAYOUTS:
        raise ConfigError(f"`layout` must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    mlog = McapLog(src)
    with open(dst, "wb") as f:
        writer = Writer(f, chunk_size=chunk_size, **LAYOUTS[layout])
        writer.start(profile="ros2", library="rwmu log_fuzz")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for channel, message in mlog.messages():
            if channel.id not in channel_ids:
                schema = mlog.schema_of(channel)
                sid = 0
                if schema is not None:
                    if schema.id not in schema_ids:
                        schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                    sid = schema_ids[schema.id]
                channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, sid,
                                                                  dict(channel.metadata))
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time,
                               message.sequence)
        writer.finish()
    return Path(dst)


def record_spans(blob: bytes) -> list[tuple[int, int]]:
    """``(start, end)`` byte ranges of the top-level records of an undamaged MCAP file, footer included."""
    spans, pos = [], len(MAGIC)
    while pos + RECORD_HEAD <= len(blob) - len(MAGIC):
        _, length = struct.unpack_from("<BQ", blob, pos)
        spans.append((pos, pos + RECORD_HEAD + length))
        pos += RECORD_HEAD + length
    return spans


def mutate(blob: bytes, spans: list[tuple[int, int]], kind: str, rng: np.random.Generator) -> tuple[bytes, str]:
    """One damaged copy of ``blob`` and a line saying what was done to it."""
    n = len(blob)
    if kind == "bitflip":
        out = bytearray(blob)
        at = int(rng.integers(len(MAGIC), n))
        bit = int(rng.integers(8))
        out[at] ^= 1 << bit
        return bytes(out), f"bit {bit} of byte {at} flipped"
    if kind == "overwrite":
        at = int(rng.integers(len(MAGIC), n))
        k = int(min(rng.integers(1, 65), n - at))
        fill = [rng.bytes(k), b"\0" * k, b"\xff" * k][int(rng.integers(3))]
        return blob[:at] + fill + blob[at + k:], f"bytes {at}..{at + k} overwritten"
    if kind == "truncate":
        at = int(rng.integers(len(MAGIC), n))
        return blob[:at], f"cut at byte {at}"
    a, b = spans[int(rng.integers(len(spans)))]
    if kind == "duplicate":
        return blob[:b] + blob[a:b] + blob[b:], f"record at {a}..{b} duplicated"
    if kind == "delete":
        return blob[:a] + blob[b:], f"record at {a}..{b} deleted"
    raise ConfigError(f"`kind` must be one of {', '.join(MUTATIONS)}, got {kind!r}")


def same_frames(a: list, b: list) -> bool:
    """Whether two ingests gave the same episodes: lengths, start times and every value."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if len(x) != len(y) or x.meta.get("t0_ns") != y.meta.get("t0_ns") or x.data.keys() != y.data.keys():
            return False
        if not all(np.array_equal(x.data[k], y.data[k]) for k in x.data):
            return False
    return True


def reported(rep: FileReport) -> bool:
    """Whether an ingest report names damage: a truncation, a damaged chunk or record, rejected messages."""
    return rep.damaged or bool(rep.rejected or rep.skipped_channels)


@dataclass
class Tally:
    """Outcomes per layout, with an example of each crash and silent change."""

    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    examples: list[str] = field(default_factory=list)
    unflagged_silent: int = 0
    """Silent changes whose report did not say the log cannot vouch for its bytes (no CRCs): always a bug."""
    slowest_s: float = 0.0

    def add(self, layout: str, outcome: str) -> None:
        row = self.counts.setdefault(layout, dict.fromkeys(OUTCOMES, 0))
        row[outcome] += 1

    def total(self, outcome: str | None = None) -> int:
        return sum(sum(r.values()) if outcome is None else r[outcome] for r in self.counts.values())


def classify(path: Path, profile: Profile, config: IngestConfig, reference: list) -> tuple[str, str, FileReport | None]:
    """``(outcome, detail, report)`` of inspecting and ingesting one mutant."""
    try:
        inspect_mcap(path)
    except RwmuError:
        pass
    except Exception as e:  # noqa: BLE001 - any other exception is the finding
        return "crash", f"inspect: {type(e).__name__}: {e} at {_where(e)}", None
    try:
        episodes, rep = read_log(path, profile, config)
    except RwmuError as e:
        return "error", str(e)[:160], None
    except Exception as e:  # noqa: BLE001 - any other exception is the finding
        return "crash", f"ingest: {type(e).__name__}: {e} at {_where(e)}", None
    if same_frames(episodes, reference):
        return "identical", "", rep
    if reported(rep):
        return "reported", "", rep
    return "silent", f"{len(episodes)} episodes, {sum(map(len, episodes))} frames", rep


def _where(e: Exception) -> str:
    frame = traceback.extract_tb(e.__traceback__)[-1]
    return f"{Path(frame.filename).name}:{frame.lineno}"


def fuzz(logs: dict[str, Path], profile: Profile, mutants: int, seed: int, work: Path,
         config: IngestConfig | None = None, progress=None) -> Tally:
    """Damage each layout's log ``mutants / len(logs)`` times (mutation kinds in turn) and tally the outcomes.

    Args:
        logs: layout name -> an undamaged log in that layout (:func:`write_layout`).
        work: a folder for the mutant file (one at a time, overwritten).
        progress: called with (mutants done, mutants) now and then.
    """
    config = config or IngestConfig()
    tally = Tally()
    rng = np.random.default_rng(seed)
    per = {name: mutants // len(logs) + (i < mutants % len(logs)) for i, name in enumerate(logs)}
    done = 0
    for name, path in logs.items():
        blob = Path(path).read_bytes()
        spans = record_spans(blob)
        reference, _ = read_log(path, profile, config)
        target = Path(work) / f"mutant-{name}.mcap"
        for i in range(per[name]):
            kind = MUTATIONS[i % len(MUTATIONS)]
            damaged, what = mutate(blob, spans, kind, rng)
            target.write_bytes(damaged)
            t = time.perf_counter()
            outcome, detail, rep = classify(target, profile, config, reference)
            tally.slowest_s = max(tally.slowest_s, time.perf_counter() - t)
            tally.add(name, outcome)
            if outcome == "silent" and (rep is None or rep.checked):
                tally.unflagged_silent += 1
            if outcome in ("crash", "silent") and len(tally.examples) < 50:
                tally.examples.append(f"{name}: {what}: {outcome}: {detail}")
            done += 1
            if progress is not None and done % 100 == 0:
                progress(done, mutants)
    return tally


__all__ = ["LAYOUTS", "MUTATIONS", "OUTCOMES", "Tally", "classify", "fuzz", "mutate", "record_spans",
           "same_frames", "write_layout"]
