"""MCAP log -> frames on the profile's grid -> episodes.

One file is read once, front to back. Each profile stream is collected, sorted and de-duplicated
on its timeline, cut into segments (``/episode`` markers and time gaps), resampled onto an exact
``1/fps`` grid per segment, and every maximal run of frames where all streams are fresh becomes an
episode. Nothing is filled in: a frame a stream cannot serve is dropped, and counted.
"""

from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from rwmu_data.dataset import MIN_EPISODE_FRAMES, Episode
from rwmu_data.errors import IngestError
from rwmu_data.mcap_io import ChannelDecoders, McapLog
from rwmu_data.profile import Profile
from rwmu_data.resample import any_within, frame_grid, latest, next_after, runs, sort_dedup
from rwmu_data.streams import field_values, make_buffers

log = logging.getLogger(__name__)

MARKER_TOPIC = "/episode"
LOG_RECORDS = ("rwmu.collect", "rwmu.history")
"""Metadata records whose ``tier`` labels a log's episodes when no tier is given: ``rwmu-data collect``'s, and a
training history's (``rwmu-train behaviour --log-history``)."""


@dataclass(kw_only=True)
class IngestConfig:
    """How logs become episodes."""

    timeline: Literal["header", "log"] = "header"
    """Header stamps where a message has a header (log_time otherwise), or log_time everywhere."""
    gap_s: float = 0.5
    """A silence longer than this on every stream starts a new episode."""
    min_frames: int = MIN_EPISODE_FRAMES
    """Episodes shorter than this are dropped (and counted)."""
    marker_topic: str = MARKER_TOPIC
    keep_damaged: bool = False
    """Keep the messages of chunks that fail their CRC (the file report and the lineage say so); default: drop them."""
    drop_nonfinite: bool = False
    """Drop frames holding NaN or inf (the report counts them); default: refuse the file, nothing is written."""

    def __post_init__(self):
        if self.timeline not in ("header", "log"):
            raise IngestError(f"`timeline` must be 'header' or 'log', got {self.timeline!r}")
        if not (math.isfinite(self.gap_s) and self.gap_s > 0):
            raise IngestError(f"`gap_s` (--gap-s) must be a finite number of seconds > 0, got {self.gap_s}")
        if self.min_frames < 1:
            raise IngestError(f"`min_frames` must be >= 1, got {self.min_frames}")


@dataclass
class FileReport:
    """What happened to one log file."""

    file: str
    sha256: str
    messages: dict[str, int] = field(default_factory=dict)
    skipped_channels: dict[str, str] = field(default_factory=dict)
    rejected: dict[str, dict[str, int]] = field(default_factory=dict)
    sorting: dict[str, dict[str, int]] = field(default_factory=dict)
    timeline: dict[str, str] = field(default_factory=dict)
    clock_offset_ms: dict[str, float] = field(default_factory=dict)
    """Median log_time - header stamp per header-stamped stream."""
    truncation: str | None = None
    corrupt_chunks: list[str] = field(default_factory=list)
    """"damaged chunk at byte N: reason; its fate" for each chunk that failed its CRC or would not decompress."""
    damage: list[str] = field(default_factory=list)
    """Every other sign of damage: unreadable records, a data section that disagrees with the file's summary."""
    integrity: str = ""
    """How far the file vouches for its bytes (chunk CRCs, or none: damage to its messages cannot be detected)."""
    checked: bool = False
    """Whether the file carries CRCs over all its messages, so that damage to them is detected."""
    nonfinite: dict[str, dict] = field(default_factory=dict)
    """Per feature: frames holding NaN or inf (``frames``) and the first of their times (``first_t_ns``)."""
    segments: int = 0
    episodes: int = 0
    frames: int = 0
    dropped_short_episodes: int = 0
    dropped_frames: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    """The log's named key-value records (MCAP Metadata); ``rwmu.collect``: how ``rwmu-data collect`` made it."""

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    @property
    def damaged(self) -> bool:
        """Whether the file showed any damage: truncated, a damaged chunk, an unreadable or missing record."""
        return bool(self.truncation or self.corrupt_chunks or self.damage)


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_log(path: str | Path, profile: Profile, config: IngestConfig | None = None) -> tuple[list[Episode], FileReport]:
    """Turn one MCAP file into episodes of the profile's features.

    Raises:
        IngestError: not an MCAP file or damaged beyond reading, a profile topic is absent or unusable, or frames
            would hold non-finite values (without ``drop_nonfinite``); the message names the file and the fix.
    """
    config = config or IngestConfig()
    path = Path(path)
    mlog = McapLog(path, keep_damaged=config.keep_damaged)
    report = FileReport(file=path.name, sha256="")
    buffers = make_buffers(profile)
    by_topic = {s.topic: buffers[name] for name, s in profile.streams.items()}
    wanted = set(by_topic) | {config.marker_topic}
    decoders = ChannelDecoders()
    routes: dict[int, tuple] = {}
    markers: list[tuple[int, str]] = []
    counts: dict[str, int] = {}
    decode_errors: dict[str, int] = {}

    for channel, message in mlog.messages(topics=wanted):
        route = routes.get(channel.id)
        if route is None:
            decoder = decoders.get(channel, mlog.schema_of(channel))
            if decoder is None:
                report.skipped_channels[channel.topic] = decoders.errors[channel.id]
                log.warning("%s: skipping channel %s: %s", path, channel.topic, decoders.errors[channel.id])
            route = routes[channel.id] = (decoder, by_topic.get(channel.topic), channel.topic)
        decoder, buffer, topic = route
        if decoder is None:
            continue
        counts[topic] = counts.get(topic, 0) + 1
        try:
            msg = decoder(message.data)
        except Exception as e:  # noqa: BLE001 - a corrupt message must not stop the file
            key = f"{topic}: {type(e).__name__}"
            if key not in decode_errors:
                log.warning("%s: cannot decode a message on %s: %s", path, topic, e)
            decode_errors[key] = decode_errors.get(key, 0) + 1
            continue
        if buffer is None:
            data = msg.get("data") if isinstance(msg, dict) else getattr(msg, "data", None)
            if data is None:  # not a std_msgs/String: count it, never crash on it
                key = f"{topic}: marker without a `data` field"
                decode_errors[key] = decode_errors.get(key, 0) + 1
                continue
            markers.append((message.log_time, str(data).strip().lower()))
        else:
            buffer.add(msg, message.log_time, config.timeline)

    report.sha256 = sha256_file(path)  # after reading: a file damaged from its start fails before hashing it all
    report.messages = counts
    report.metadata = mlog.metadata
    if mlog.truncation is not None:
        report.truncation = mlog.truncation.describe()
    report.corrupt_chunks = [f"damaged chunk at byte {off} ({why})" for off, why in mlog.corrupt_chunks]
    report.damage = list(mlog.damage)
    report.integrity, report.checked = mlog.integrity, mlog.checked
    if decode_errors:
        report.rejected["decode"] = decode_errors

    missing = [f"{s.topic} ({s.kind}, stream {s.name})" for s in profile.streams.values()
               if not buffers[s.name].rows]
    if missing:
        present = sorted({c.topic for c in mlog.channels.values()})
        why = [f"{by_topic[t].stream.topic}: {r}" for t, r in report.skipped_channels.items() if t in by_topic]
        why += [f"{b.stream.topic}: every message rejected ({next(iter(b.rejected))})"
                for b in buffers.values() if b.rejected and not b.rows]
        raise IngestError(f"{path}: profile {profile.name!r} needs {len(missing)} topic(s) the file does not provide: "
                          f"{', '.join(missing)}; the file has {present or 'no channels'}"
                          + (f"; {'; '.join(why)}" if why else "")
                          + ". Fix: record those topics, or map them with a profile topic override.")

    streams = {}
    for name, buf in buffers.items():
        stamps, raw = buf.arrays()
        stamps, raw, srt = sort_dedup(stamps, raw)
        streams[name] = (stamps, raw)
        report.sorting[name] = {"out_of_order": srt.out_of_order, "duplicates": srt.duplicates}
        report.timeline[name] = "+".join(sorted(buf.timeline_used))
        if buf.log_minus_stamp:
            report.clock_offset_ms[name] = round(float(np.median(buf.log_minus_stamp)) / 1e6, 3)
        if buf.rejected:
            report.rejected[name] = dict(buf.rejected)

    _warn_clock_offset(path, report)
    episodes: list[Episode] = []
    for a, b, outcome in _segments(streams, markers, round(config.gap_s * 1e9)):
        report.segments += 1
        episodes += _segment_episodes(profile, streams, a, b, outcome, config, report)
    if report.nonfinite and not config.drop_nonfinite:
        t_first = min(int(s[0]) for s, _ in streams.values())
        per = "; ".join(f"{key} in {v['frames']:,} frames (first at "
                        + ", ".join(f"{(t - t_first) / 1e9:.3f} s" for t in v["first_t_ns"])
                        + f" into the log, t = {v['first_t_ns'][0]} ns)" for key, v in report.nonfinite.items())
        raise IngestError(f"{path}: frames would hold non-finite values (NaN, inf, or past float32's range): {per}. "
                          "Nothing was written. Fix the log, or pass --drop-nonfinite to drop those frames")
    report.episodes = len(episodes)
    report.frames = sum(len(e) for e in episodes)
    for ep in episodes:
        ep.meta["source"] = {"file": path.name, "sha256": report.sha256}
    return episodes, report


def _warn_clock_offset(path: Path, report: FileReport, limit_ms: float = 10.0) -> None:
    """Header-stamped and log-timed streams share one grid only if the two clocks agree."""
    if "log" not in report.timeline.values():
        return
    far = {k: v for k, v in report.clock_offset_ms.items() if abs(v) > limit_ms}
    if far:
        log.warning("%s: header stamps differ from log_time by %s ms (median) while %s use log_time; "
                    "the robot and recorder clocks disagree, so frames may pair with the wrong action. "
                    "Sync the clocks, or ingest with --timeline log", path,
                    ", ".join(f"{k} {v:+.1f}" for k, v in far.items()),
                    ", ".join(k for k, t in report.timeline.items() if t == "log"))


def _segments(streams: dict, markers: list[tuple[int, str]], gap_ns: int) -> list[tuple[int, int, str]]:
    """Time spans ``[a, b]`` with an outcome ("end", "failure" or "unknown")."""
    t_min = min(int(s[0]) for s, _ in streams.values())
    t_max = max(int(s[-1]) for s, _ in streams.values())
    spans: list[tuple[int, int, str]] = []
    if markers:
        open_at: int | None = None
        for t, text in sorted(markers):
            if text.startswith("start"):
                if open_at is not None:
                    spans.append((open_at, t, "unknown"))
                open_at = t
            elif text.startswith(("end", "fail", "stop", "timeout")):
                start = open_at if open_at is not None else (spans[-1][1] if spans else t_min)
                spans.append((start, t, "failure" if text.startswith("fail") else "end"))
                open_at = None
        if open_at is not None:
            spans.append((open_at, t_max, "unknown"))
    else:
        spans = [(t_min, t_max, "unknown")]

    # Split each span at silences on all streams at once.
    all_t = np.unique(np.concatenate([s for s, _ in streams.values()]))
    out = []
    for a, b, outcome in spans:
        t = all_t[(all_t >= a) & (all_t <= b)]
        if not len(t):
            continue
        cuts = np.flatnonzero(np.diff(t) > gap_ns)
        starts = [a] + [int(t[i + 1]) for i in cuts]
        ends = [int(t[i]) for i in cuts] + [b]
        for j, (s, e) in enumerate(zip(starts, ends)):
            out.append((s, e, outcome if j == len(starts) - 1 else "unknown"))
    return out


def _segment_episodes(profile: Profile, streams: dict, a: int, b: int, outcome: str, config: IngestConfig,
                      report: FileReport) -> list[Episode]:
    period = profile.period_ns
    sel = {}
    for name, (stamps, raw) in streams.items():
        m = (stamps >= a) & (stamps <= b)
        if not m.any():
            report.dropped_frames[f"no {name} samples in segment"] = (
                report.dropped_frames.get(f"no {name} samples in segment", 0) + 1)
            return []
        sel[name] = (stamps[m], raw[m])
    # The grid starts once every as-of stream has spoken. With an action stream ("next"), its phase
    # follows the control loop: frames sit `anchor_lead` before the actions that answer them.
    t0 = max(int(s[0]) for name, (s, _) in sel.items() if profile.streams[name].method != "next")
    anchors = [s for name, (s, _) in sel.items() if profile.streams[name].method == "next"]
    if anchors:
        lead = profile.anchor_lead_ns
        after = anchors[0][anchors[0] - lead >= t0]
        if not len(after):
            return []
        t0 = int(after[0]) - lead
    t_end = min(int(s[-1]) for s, _ in sel.values())
    if anchors or outcome == "failure":
        # Up to the last action frame: as-of streams serve it from their last sample within its max age (the
        # command of the last control tick sits a ms before that frame). The validity mask drops staler ones.
        t_end = min(b, min(int(s[-1]) + (0 if profile.streams[name].method == "next" else
                                         profile.streams[name].max_age_ns) for name, (s, _) in sel.items()))
    grid = frame_grid(t0, t_end, period)
    if not len(grid):
        return []
    # A failed episode ends on the frame where the failure is observed: the state the last action led to.
    # No action answers it (a robot stops or keeps logging sensors), so the grid gets one frame after the
    # last action frame, served by the sensor streams up to the failure marker, its action held.
    terminal = outcome == "failure" and bool(anchors) and int(grid[-1]) + period <= b
    if terminal:
        grid = np.append(grid, grid[-1] + period)

    valid = np.ones(len(grid), dtype=bool)
    rows: dict[str, np.ndarray] = {}
    ages: dict[str, np.ndarray] = {}
    for name, (stamps, raw) in sel.items():
        st = profile.streams[name]
        if st.method == "latest":
            rows[name], ok, age = latest(stamps, raw, grid, st.max_age_ns)
        elif st.method == "next":
            rows[name], ok, age = next_after(stamps, raw, grid, st.max_age_ns)
            if terminal:  # the terminal frame holds the last commanded action (DESIGN: next.done)
                rows[name][-1], ok[-1], age[-1] = rows[name][-2], ok[-2], age[-2]
        else:  # "any": contact flags; forces (the second half of the row) as latest
            k = len(st.names)
            flags, ok, age = any_within(stamps, raw[:, :k], grid, period, st.max_age_ns)
            forces, _, _ = latest(stamps, raw[:, k:], grid, st.max_age_ns)
            rows[name] = np.concatenate([flags, forces], axis=1)
        bad = ~ok & valid
        if bad.any():
            key = f"{name} stale (> {st.max_age_s * 1e3:g} ms)"
            report.dropped_frames[key] = report.dropped_frames.get(key, 0) + int(bad.sum())
        valid &= ok
        ages[name] = age

    with np.errstate(over="ignore", invalid="ignore"):  # float32 overflow becomes inf, refused just below
        features = {key: np.concatenate([field_values(profile.streams[s.stream], profile.joints, rows[s.stream], s)
                                         for s in feat.segments], axis=1).astype(np.float32)
                    for key, feat in profile.features.items()}
    valid &= _finite_frames(features, valid, grid, config, report)

    episodes = []
    spans = runs(valid)
    for i, (lo, hi) in enumerate(spans):
        if hi - lo < config.min_frames:
            report.dropped_short_episodes += 1
            key = f"episode shorter than {config.min_frames} frames"
            report.dropped_frames[key] = report.dropped_frames.get(key, 0) + (hi - lo)
            continue
        done = np.zeros(hi - lo, dtype=bool)
        # A failure is this episode's if the episode reaches the end of the segment, its observed terminal frame
        # included; without that frame (the sensors could not serve it) the episode is only cut.
        failed = outcome == "failure" and i == len(spans) - 1 and hi == len(grid)
        if outcome == "failure" and i == len(spans) - 1 and not failed:
            key = "failure frame not observed (episode kept as cut)"
            report.dropped_frames[key] = report.dropped_frames.get(key, 0) + 1
        done[-1] = failed
        staleness = {name: _percentiles(ages[name][lo:hi]) for name in sel}
        episodes.append(Episode(
            data={**{k: v[lo:hi] for k, v in features.items()}, "next.done": done},
            meta={"t0_ns": int(grid[lo]), "outcome": "failure" if failed else
                  ("end" if outcome == "end" and hi == len(grid) else "cut"),
                  "sync": {"grid_frames": len(grid), "match_rate": round(float(valid.mean()), 4),
                           "staleness_ms": staleness}}))
    return episodes


def _finite_frames(features: dict[str, np.ndarray], valid: np.ndarray, grid: np.ndarray, config: IngestConfig,
                   report: FileReport) -> np.ndarray:
    """Frames whose every value is finite; the others are counted per feature in ``report.nonfinite``."""
    finite = np.ones(len(grid), dtype=bool)
    for key, v in features.items():
        bad = valid & ~np.isfinite(v).all(axis=1)
        if not bad.any():
            continue
        entry = report.nonfinite.setdefault(key, {"frames": 0, "first_t_ns": []})
        entry["frames"] += int(bad.sum())
        entry["first_t_ns"] = (entry["first_t_ns"] + grid[bad][:3].tolist())[:3]
        finite &= ~bad
    if config.drop_nonfinite and not finite.all():
        key = "non-finite values (--drop-nonfinite)"
        report.dropped_frames[key] = report.dropped_frames.get(key, 0) + int((~finite).sum())
    return finite


def _percentiles(age_ns: np.ndarray) -> dict[str, float]:
    ms = np.abs(age_ns.astype(np.float64)) / 1e6
    p50, p95 = np.percentile(ms, [50, 95])
    return {"p50": round(float(p50), 3), "p95": round(float(p95), 3), "max": round(float(ms.max()), 3)}


def ingest_logs(files: list[str | Path], profile: Profile, *, domain: str, name: str, catalog,
                config: IngestConfig | None = None, tier: str | None = None,
                on_file=None, workers: int = 1, ray_address: str | None = None) -> tuple[object, list[FileReport]]:
    """Ingest log files into a new catalog version ``name@vN``; one file in memory at a time (per worker).

    Args:
        domain: "sim" or "real", recorded per episode.
        tier: the behaviour tier (random/medium/expert/mixed, perturbed or history) if known; None: the tier a log
            records in its ``rwmu.collect`` (``rwmu-data collect``) or ``rwmu.history`` (``rwmu-train behaviour
            --log-history``) metadata, if any.
        on_file: called with each FileReport as soon as its file is read (for progress output).
        workers: decode this many files at once in worker processes. Episodes are still written in the order the
            files are given, so the version's content hash is the serial ingest's.
        ray_address: decode each file as a task on a Ray cluster instead (``rwmu[ray]``; see
            ``rwmu_data.ingest_ray``): "local" starts one here with ``workers`` CPUs, "auto" joins the running one,
            "ray://HOST:PORT" a remote one. The merge and the one catalog commit stay here, in file order.

    Returns:
        (the new DatasetRef, one FileReport per file).

    Raises:
        IngestError: a file is unreadable or lacks the profile's topics (nothing is written).
    """
    config = config or IngestConfig()
    if domain not in ("sim", "real"):
        raise IngestError(f"`domain` must be 'sim' or 'real', got {domain!r}")
    if not files:
        raise IngestError("no log files given")
    if workers < 1:
        raise IngestError(f"`workers` (--workers) must be >= 1, got {workers}")
    paths = [Path(f) for f in files]
    for p in paths:  # fail before writing anything
        if not p.is_file():
            raise IngestError(f"{p}: no such file")
    seen: dict[Path, Path] = {}
    for p in paths:
        if p.resolve() in seen:
            raise IngestError(f"{p} is given twice (also as {seen[p.resolve()]}): each log would become duplicate "
                              "episodes; name each file once")
        seen[p.resolve()] = p
    reports: list[FileReport] = []

    def episodes():
        hashes: dict[str, str] = {}
        if ray_address is not None:
            from rwmu_data.ingest_ray import read_logs_on_ray
            decoded = read_logs_on_ray(paths, profile, config, address=ray_address, workers=workers)
        else:
            decoded = _read_logs(paths, profile, config, workers)
        for p, (eps, rep) in zip(paths, decoded):
            if rep.sha256 in hashes:
                raise IngestError(f"{p} has the same content as {hashes[rep.sha256]} (sha256 {rep.sha256[:12]}): "
                                  "a copy of one log would become duplicate episodes; drop one of them")
            hashes[rep.sha256] = str(p)
            reports.append(rep)
            if on_file is not None:
                on_file(rep)
            label = tier or next((rep.metadata[r]["tier"] for r in LOG_RECORDS if "tier" in rep.metadata.get(r, {})),
                                 None)
            for ep in eps:
                ep.meta["domain"] = domain
                if label:
                    ep.meta["tier"] = label
                ep.meta["file_report"] = rep.file
                yield ep

    lineage = {"kind": "ingest", "sources": [], "parameters": {**config.__dict__, "domain": domain, "tier": tier},
               "seed": None}
    ref = catalog.create(name, profile, _with_sources(episodes(), lineage, reports), lineage)
    return ref, reports


def _read_logs(paths: list[Path], profile: Profile, config: IngestConfig, workers: int, read=None):
    """``read_log`` of each path, in order; with workers > 1, decoded ahead in a process pool.

    At most ``2 * workers`` files are in flight, so memory stays bounded by a few files' frames however many
    files a fleet has. Spawned (not forked) workers: the parent may hold torch's threads. ``read``: the per-file
    function (tests pass one that kills its worker).
    """
    read = read or read_log
    if workers == 1 or len(paths) == 1:
        for p in paths:
            yield read(p, profile, config)
        return
    import multiprocessing
    from collections import deque
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(min(workers, len(paths)), mp_context=multiprocessing.get_context("spawn"))
    try:
        pending: deque = deque()  # (path, future), in file order
        todo = iter(paths)
        for p in todo:
            pending.append((p, pool.submit(read, p, profile, config)))
            if len(pending) >= 2 * workers:
                break
        while pending:
            p, future = pending.popleft()
            try:
                result = future.result()  # a worker's IngestError is raised here, in file order
            except BrokenProcessPool:  # every file in flight fails with it: name them all
                raise IngestError(f"a worker process died (killed, or out of memory) while {len(pending) + 1} "
                                  f"file(s) were being decoded, from {p}; nothing was written; rerun, with fewer "
                                  "--workers if memory is short") from None
            nxt = next(todo, None)
            if nxt is not None:
                pending.append((nxt, pool.submit(read, nxt, profile, config)))
            yield result
    finally:  # an error, or the consumer stopping: drop the files not started
        pool.shutdown(wait=True, cancel_futures=True)


def _with_sources(episodes, lineage: dict, reports: list[FileReport]):
    """Pass episodes through; once all are read, fill the lineage's sources from the file reports."""
    yield from episodes
    lineage["sources"] = [{"file": r.file, "sha256": r.sha256, "episodes": r.episodes, "frames": r.frames,
                           "report": r.to_dict()} for r in reports]
