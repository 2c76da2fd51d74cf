"""Damaged logs and datasets: the project's own error, or damage reported, or the undamaged frames; never a crash,
a hang, a huge allocation or a silent change where the file carries CRCs (issue 37, issue 38 items 2 and 7)."""

from __future__ import annotations

import json
import logging
import shutil
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from cli import data
from cli.data_report import format_file_report
from rwmu_data.catalog import Catalog
from rwmu_data.demo import DemoLogConfig, write_demo_log
from rwmu_data.errors import IngestError
from rwmu_data.ingest import IngestConfig, ingest_logs, read_log
from rwmu_data.ingest_lerobot import ingest_lerobot
from rwmu_data.inspect_mcap import format_inspection, inspect_mcap
from rwmu_data.log_fuzz import LAYOUTS, fuzz, record_spans, same_frames, write_layout
from rwmu_data.mcap_io import McapLog
from rwmu_data.mcap_records import MAGIC, OP_CHUNK
from tests.factories import make_dataset, make_episode

CONFIG = IngestConfig(min_frames=5)
MUTANTS = 300
"""About 15 s on one core: 75 mutants per layout."""


@pytest.fixture(scope="module")
def logs(tmp_path_factory, anymal) -> dict[str, Path]:
    """A 0.6 s demo log (about 700 messages, 30 frames) in each of the four layouts, 8 kB chunks."""
    root = tmp_path_factory.mktemp("layouts")
    demo = write_demo_log(root / "demo.mcap", anymal, DemoLogConfig(duration_s=0.6, habits="real"))
    return {name: write_layout(demo, root / f"{name}.mcap", name) for name in LAYOUTS}


def chunk_spans(path: Path) -> list[tuple[int, int]]:
    blob = path.read_bytes()
    return [(a, b) for a, b in record_spans(blob) if blob[a] == OP_CHUNK]


def test_layouts_read_back_to_the_same_frames_and_say_whether_damage_is_detectable(logs, anymal):
    reference, _ = read_log(logs["zstd-crc"], anymal, CONFIG)
    assert sum(map(len, reference)) >= 25
    for name, path in logs.items():
        episodes, rep = read_log(path, anymal, CONFIG)
        assert same_frames(episodes, reference), name
        assert not rep.damaged and rep.checked == name.endswith("-crc"), (name, rep.integrity)
        text = format_file_report(rep)
        assert ("damage to the messages cannot be detected" in text) == (not rep.checked), text
        assert ("cannot be detected" in format_inspection(inspect_mcap(path))) == (not rep.checked)
    assert len(chunk_spans(logs["zstd-crc"])) >= 4 and not chunk_spans(logs["unchunked"])


def test_fuzz_no_crash_and_no_silent_change_where_the_log_has_crcs(logs, anymal, tmp_path, caplog):
    caplog.set_level(logging.ERROR)  # every mutant warns about its damage
    t = time.perf_counter()
    tally = fuzz(logs, anymal, MUTANTS, seed=0, work=tmp_path, config=CONFIG)
    assert tally.total() == MUTANTS
    assert tally.total("crash") == 0, tally.examples
    for name in ("zstd-crc", "lz4-crc"):
        assert tally.counts[name]["silent"] == 0, tally.examples
    assert tally.unflagged_silent == 0, tally.examples  # without CRCs the report says damage is undetectable
    for row in tally.counts.values():  # each layout met damage that was caught, and damage that changed nothing
        assert row["reported"] + row["error"] > 0 and row["identical"] > 0, tally.counts
    assert tally.slowest_s < 5 and time.perf_counter() - t < 120


@pytest.mark.parametrize("layout", ["zstd-crc", "lz4-crc"])
def test_a_chunk_that_fails_its_crc_is_reported_and_dropped_unless_kept(logs, anymal, tmp_path, layout):
    src = logs[layout]
    a, b = chunk_spans(src)[1]
    blob = bytearray(src.read_bytes())
    blob[(a + b) // 2] ^= 0x10
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(blob))
    full = McapLog(src)
    n_full = sum(1 for _ in full.messages())
    dropped = McapLog(bad)
    n_dropped = sum(1 for _ in dropped.messages())
    assert [off for off, _ in dropped.corrupt_chunks] == [a] and n_dropped < n_full
    assert dropped.truncation is None
    _, rep = read_log(bad, anymal, CONFIG)
    assert rep.damaged and rep.corrupt_chunks[0].startswith(f"damaged chunk at byte {a}")
    assert f"damaged chunk at byte {a}" in format_file_report(rep)


def test_keep_damaged_keeps_the_messages_and_says_so_in_the_lineage(anymal, tmp_path):
    src = write_demo_log(tmp_path / "plain.mcap", anymal, DemoLogConfig(duration_s=0.6, habits="real"))
    # Uncompressed chunks with CRCs: a changed byte still parses, so only the CRC can tell.
    with open(tmp_path / "uncompressed-crc.mcap", "wb") as f:
        w = Writer(f, chunk_size=8 * 1024, compression=CompressionType.NONE, enable_crcs=True)
        w.start(profile="ros2", library="test")
        mlog = McapLog(src)
        ids: dict[int, int] = {}
        for ch, m in mlog.messages():
            if ch.id not in ids:
                s = mlog.schema_of(ch)
                ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding,
                                                w.register_schema(s.name, s.encoding, s.data))
            w.add_message(ids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    path = tmp_path / "uncompressed-crc.mcap"
    _, b = chunk_spans(path)[2]
    blob = bytearray(path.read_bytes())
    blob[b - 3] ^= 0x01  # the last bytes of the chunk's last message: its payload
    path.write_bytes(bytes(blob))
    catalog = Catalog(tmp_path / "catalog")
    _, (dropped,) = ingest_logs([path], anymal, domain="sim", name="dropped", catalog=catalog, config=CONFIG)
    ref, (kept,) = ingest_logs([path], anymal, domain="sim", name="kept", catalog=catalog,
                               config=IngestConfig(min_frames=5, keep_damaged=True))
    assert "dropped" in dropped.corrupt_chunks[0] and "fails its CRC" in dropped.corrupt_chunks[0]
    assert "kept (--keep-damaged)" in kept.corrupt_chunks[0]
    assert sum(kept.messages.values()) > sum(dropped.messages.values())
    lineage = catalog.lineage(ref)
    assert lineage["parameters"]["keep_damaged"] is True
    assert "kept (--keep-damaged)" in lineage["sources"][0]["report"]["corrupt_chunks"][0]


def test_a_deleted_chunk_is_reported_from_the_summary(logs, anymal, tmp_path):
    src = logs["zstd-crc"]
    a, b = chunk_spans(src)[1]
    blob = src.read_bytes()
    path = tmp_path / "deleted.mcap"
    path.write_bytes(blob[:a] + blob[b:])  # every remaining chunk passes its CRC
    episodes, rep = read_log(path, anymal, CONFIG)
    # The summary after it has moved, so the footer's pointer and CRC no longer fit: that is the report.
    assert rep.damaged and any("summary section unusable" in d for d in rep.damage), rep.damage
    assert sum(map(len, episodes)) < 30 or rep.dropped_frames
    # Deleting a chunk of a file whose summary stays in place: the chunk index misses it.
    summary_at = struct.unpack_from("<Q", blob, len(blob) - 8 - 20)[0]
    moved = blob[:a] + blob[b:summary_at] + b"\0" * (b - a) + blob[summary_at:]  # same offsets after the gap...
    path.write_bytes(moved)
    _, rep = read_log(path, anymal, CONFIG)
    assert any("chunk index" in d or "opcode 0" in d for d in rep.damage), rep.damage


def test_a_record_length_past_the_file_reads_on_at_the_next_chunk(logs, anymal, tmp_path):
    src = logs["zstd-crc"]
    spans = chunk_spans(src)
    a, _ = spans[1]
    blob = bytearray(src.read_bytes())
    blob[a + 1:a + 9] = struct.pack("<Q", 2**62)  # the chunk's length field: far past the end of the file
    path = tmp_path / "long.mcap"
    path.write_bytes(bytes(blob))
    mlog = McapLog(path)
    n = sum(1 for _ in mlog.messages())
    assert n > 0 and any("claims 4,611,686,018,427,387,904 bytes" in d for d in mlog.damage), mlog.damage
    assert any("reading on at the next chunk" in d for d in mlog.damage)
    # Without a footer the same field reads as a recording cut short: everything before it is kept.
    cut = tmp_path / "long-cut.mcap"
    cut.write_bytes(bytes(blob[:spans[-1][1]]))
    mlog = McapLog(cut)
    assert sum(1 for _ in mlog.messages()) > 0 and mlog.truncation is not None


def test_magic_then_gigabytes_of_zeros_fails_fast_with_our_error(tmp_path, anymal, capsys):
    path = tmp_path / "zeros.mcap"
    with open(path, "wb") as f:
        f.write(MAGIC)
        f.truncate(2 << 30)  # 2 GiB, sparse
    t = time.perf_counter()
    with pytest.raises(IngestError, match=r"zeros.mcap: damaged MCAP file, nothing in it can be read.*opcode 0"):
        inspect_mcap(path)
    with pytest.raises(IngestError, match=r"zeros.mcap: damaged MCAP file"):
        read_log(path, anymal)
    assert data.main(["inspect", str(path)]) in (1, 2)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0] and "zeros.mcap" in err[0]
    assert time.perf_counter() - t < 5


@pytest.mark.parametrize("damage", ["truncate", "garbage", "zeros"])
def test_damaged_parquet_or_info_in_a_lerobot_source_is_an_ingest_error(tmp_path, damage):
    catalog = Catalog(tmp_path / "catalog")
    ref = make_dataset(catalog, "src", [40])
    src = tmp_path / "src"
    shutil.copytree(catalog.path(ref), src)
    for p in src.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    parquet = next((src / "data").rglob("*.parquet"))
    info = src / "meta" / "info.json"
    blob = parquet.read_bytes()
    if damage == "truncate":
        parquet.write_bytes(blob[: len(blob) // 2])
        where = parquet.name
    elif damage == "garbage":
        info.write_bytes(b"\xff\xfe{not json")
        where = "info.json"
    else:
        parquet.write_bytes(blob[:4] + b"\0" * (len(blob) - 8) + blob[-4:])
        where = parquet.name
    with pytest.raises(IngestError, match=where):
        ingest_lerobot(src, catalog.profile(ref), name="again", catalog=catalog, domain="sim")


def test_nonfinite_frames_are_flagged_by_validate_and_list_and_refused_or_dropped_by_ingest(tmp_path, anymal):
    catalog = Catalog(tmp_path / "catalog")
    profile = anymal
    ep = make_episode(profile, 60)
    ep.data["observation.state"][[10, 11, 12], 4] = np.nan
    ep.data["action"][30, 0] = np.inf
    ref = catalog.create("poisoned", profile, [ep], {"kind": "ingest", "sources": [], "parameters": {}, "seed": None})
    problems = catalog.validate(ref)
    assert any("observation.state: NaN or inf in 3 frames (first: frame 10" in p for p in problems), problems
    assert any(p.startswith("action: NaN or inf in 1 frames") for p in problems), problems
    assert any("NaN or inf statistics" in p for p in catalog.problems(ref))  # so `list` and `mix` see it too
    with pytest.raises(IngestError, match=r"'observation.state' in 3 frames \(first: episode 0 frame 10 at 0.200 s"):
        ingest_lerobot(catalog.path(ref), profile, name="again", catalog=catalog)
    again, rep = ingest_lerobot(catalog.path(ref), profile, name="again", catalog=catalog, drop_nonfinite=True,
                                min_frames=12)
    assert rep.nonfinite == {"observation.state": 3, "action": 1}
    # 60 frames, 4 dropped: runs of 10 (0-9), 17 (13-29) and 29 (31-59); the 10 is under min_frames.
    assert rep.frames == 46 and rep.episodes == 2 and rep.dropped_short_episodes == 1
    assert catalog.validate(again) == []
    assert catalog.lineage(again)["parameters"]["drop_nonfinite"] is True


def test_cli_ingest_of_a_damaged_log_reports_it(env, capsys, anymal):
    src = write_demo_log(env / "demo.mcap", anymal, DemoLogConfig(duration_s=1.0, habits="real"))
    path = write_layout(src, env / "plain.mcap", "none-nocrc")
    blob = path.read_bytes()
    cut = env / "cut.mcap"
    cut.write_bytes(blob[: len(blob) * 2 // 3])
    code = data.main(["ingest", "mcap", str(cut), "--profile", "anymal_d", "--domain", "sim", "--name", "cut",
                      "--min-frames", "5", "--keep-damaged", "--drop-nonfinite"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "truncated recording" in out and "damage to the messages cannot be detected" in out
    lineage = json.loads(next((env / "catalog" / "cut").rglob("lineage.json")).read_text())
    assert lineage["parameters"]["keep_damaged"] is True and lineage["parameters"]["drop_nonfinite"] is True
    assert lineage["sources"][0]["report"]["truncation"].startswith("truncated recording")
