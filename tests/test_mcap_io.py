"""McapLog failure paths (not MCAP, truncated recordings) and per-file ChannelDecoders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.records import Chunk, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk

from rwmu_data.errors import IngestError
from rwmu_data.mcap_io import ChannelDecoders, McapLog
from rwmu_data.robot_log import RobotLogWriter

NS = 1_000_000_000


def read_all(path: Path) -> tuple[McapLog, list[tuple[str, int, bytes]]]:
    log = McapLog(path)
    return log, [(ch.topic, m.log_time, m.data) for ch, m in log.messages()]


@pytest.fixture(scope="module")
def chunked_log(tmp_path_factory) -> Path:
    """300 joint states and 300 actions in ~4 kB zstd chunks (about a dozen chunks)."""
    path = tmp_path_factory.mktemp("mcap") / "chunked.mcap"
    with RobotLogWriter(path, chunk_size=4096) as w:
        for i in range(300):
            t = NS + i * 2_500_000
            w.joint_state("/joint_states", t, t, ["a", "b"], [i, -i], [0.0, 0.0], [1.0, 2.0])
            w.array("/action", t + 1000, [float(i)] * 4)
    return path


def record_spans(path: Path) -> list[tuple[object, int, int]]:
    """``(record, start byte, end byte)`` for every top-level record, chunks kept whole."""
    spans, start = [], 8  # after the magic
    with open(path, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            spans.append((record, start, f.tell()))
            start = f.tell()
    return spans


def cut(src: Path, dst: Path, n_bytes: int) -> Path:
    dst.write_bytes(src.read_bytes()[:n_bytes])
    return dst


@pytest.mark.parametrize("content", [b"", np.random.default_rng(0).bytes(4096)], ids=["empty", "garbage"])
def test_not_mcap_raises_ingest_error_naming_the_file(tmp_path, content):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(IngestError, match="bad.mcap: not an MCAP file"):
        McapLog(path)


def test_missing_file_raises_ingest_error(tmp_path):
    with pytest.raises(IngestError, match="nope.mcap: no such file"):
        McapLog(tmp_path / "nope.mcap")


def test_complete_file_is_not_truncated(chunked_log):
    log, msgs = read_all(chunked_log)
    assert log.truncation is None and len(msgs) == 600
    assert {ch.topic for ch in log.channels.values()} == {"/joint_states", "/action"}


def test_truncated_file_recovers_every_complete_chunk(chunked_log, tmp_path):
    # Cut in the middle of the first chunk that ends past 60% of the file: everything in earlier chunks survives.
    size = chunked_log.stat().st_size
    spans = record_spans(chunked_log)
    chunks = [(r, a, b) for r, a, b in spans if isinstance(r, Chunk)]
    k = next(i for i, (_, _, b) in enumerate(chunks) if b > 0.6 * size)
    assert k >= 2, "expected several chunks before the cut"
    n_before = sum(isinstance(r, Message) for c, _, _ in chunks[:k] for r in breakup_chunk(c))
    start, end = chunks[k][1:]
    good = max(b for _, _, b in spans if b <= start)  # end of the last whole record (a message index)

    _, full = read_all(chunked_log)
    log, got = read_all(cut(chunked_log, tmp_path / "cut.mcap", (start + end) // 2))
    assert got == full[:n_before]
    t = log.truncation
    assert t is not None and t.good_bytes == good and t.lost_bytes == (start + end) // 2 - good
    assert f"lost the last {t.lost_bytes:,} bytes" in t.describe()


def test_file_of_only_magic_is_truncated_with_no_messages(chunked_log, tmp_path):
    log, got = read_all(cut(chunked_log, tmp_path / "magic.mcap", 8))
    assert got == [] and log.truncation is not None and log.truncation.good_bytes == 0


@pytest.mark.parametrize("where", ["message_index", "record_length", "trailing_magic"])
def test_truncated_inside_small_record_is_recovered(chunked_log, tmp_path, where):
    spans = record_spans(chunked_log)
    size = chunked_log.stat().st_size
    chunk_ends = [b for r, _, b in spans if isinstance(r, Chunk)]
    index_start = next(a for r, a, _ in spans if isinstance(r, MessageIndex) and a >= chunk_ends[2])
    n_bytes = {"message_index": index_start + 20, "record_length": chunk_ends[2] + 4, "trailing_magic": size - 3}[where]
    _, full = read_all(chunked_log)
    log, got = read_all(cut(chunked_log, tmp_path / "cut.mcap", n_bytes))
    assert got and got == full[:len(got)] and log.truncation is not None


def test_fresh_decoders_per_file_when_schema_ids_are_reused(tmp_path):
    # Schemas get ids in order of first use, so id 1 is String in one file and Float64MultiArray in the other.
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    with RobotLogWriter(a) as w:
        w.marker(NS, "start")
        w.array("/action", NS + 1, [1.0, 2.0])
    with RobotLogWriter(b) as w:
        w.array("/action", NS, [3.0, 4.0, 5.0])
        w.marker(NS + 1, "end")
    decoded = {}
    for path in (a, b):
        log, decoders = McapLog(path), ChannelDecoders()
        for ch, m in log.messages():
            decoded[path.name, ch.topic] = decoders.get(ch, log.schema_of(ch))(m.data)
        assert not decoders.errors
        decoded[path.name, "schema 1"] = log.schemas[1].name
    assert decoded["a.mcap", "schema 1"] == "std_msgs/msg/String"
    assert decoded["b.mcap", "schema 1"] == "std_msgs/msg/Float64MultiArray"
    assert decoded["a.mcap", "/episode"].data == "start" and decoded["b.mcap", "/episode"].data == "end"
    assert list(decoded["a.mcap", "/action"].data) == [1.0, 2.0]
    assert list(decoded["b.mcap", "/action"].data) == [3.0, 4.0, 5.0]


def test_a_corrupt_chunk_mid_file_is_skipped_and_the_chunks_after_it_kept(chunked_log, tmp_path):
    spans = record_spans(chunked_log)
    chunks = [(r, a, b) for r, a, b in spans if isinstance(r, Chunk)]
    assert len(chunks) >= 4
    bad, start, end = chunks[1]
    blob = bytearray(chunked_log.read_bytes())
    for i in range(end - 40, end - 8):  # inside the compressed records, the length fields untouched
        blob[i] ^= 0x5A
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(blob))
    _, full = read_all(chunked_log)
    log, got = read_all(damaged)
    lost = sum(isinstance(r, Message) for r in breakup_chunk(bad))
    assert len(got) == len(full) - lost
    assert [off for off, _ in log.corrupt_chunks] == [start] and log.truncation is None
    # Every message of the other chunks, in order.
    n0 = sum(isinstance(r, Message) for r in breakup_chunk(chunks[0][0]))
    assert got[:n0] == full[:n0] and got[n0:] == full[n0 + lost:]
