"""What ``rwmu-data`` prints for an ingested file, a profile, the catalog listing and a version's info.

Text only: each function turns what the library returns into the lines the user reads; ``cli.data`` prints them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rwmu_data.catalog import DatasetRef
from rwmu_data.counts import fmt_count

if TYPE_CHECKING:
    from rwmu_data.ingest import FileReport
    from rwmu_data.profile import Profile


def format_file_report(rep: FileReport) -> str:
    """One line per ingested log, then one indented line per reason frames or channels were dropped."""
    msgs = sum(rep.messages.values())
    dropped = sum(rep.dropped_frames.values())
    line = (f"  {rep.file}: {msgs:,} messages -> {rep.episodes} episode(s), {rep.frames:,} frames"
            f"{f', {dropped:,} frames dropped' if dropped else ''}"
            f"{f', {rep.dropped_short_episodes} short episode(s) dropped' if rep.dropped_short_episodes else ''}")
    lines = [line]
    lines += [f"      dropped {n:,} frames: {reason}" for reason, n in rep.dropped_frames.items()]
    lines += [f"      skipped channel {topic}: {why}" for topic, why in rep.skipped_channels.items()]
    lines += [f"      rejected {n:,} messages ({why})" if stream == "decode" else
              f"      rejected {n:,} {stream} messages: {why}" for stream, reasons in rep.rejected.items()
              for why, n in reasons.items()]
    if rep.truncation:
        lines.append(f"      {rep.truncation}")
    lines += [f"      {chunk}" for chunk in rep.corrupt_chunks]
    lines += [f"      damage: {what}" for what in rep.damage]
    if rep.integrity and not rep.checked:
        lines.append(f"      integrity: {rep.integrity}")
    return "\n".join(lines)


def format_profile_table(profiles: dict[str, Profile]) -> str:
    """One line per profile: name, fps and the width of each feature."""
    return "\n".join(f"{name:14s} {p.fps} Hz  " + ", ".join(f"{k} {f.dim}" for k, f in p.features.items())
                     for name, p in profiles.items())


def format_profile(p: Profile) -> str:
    """A profile's streams and, per feature, which slice of it each stream field fills."""
    lines = [f"{p.name} ({p.path}), {p.fps} Hz, task: {p.task}", "streams:"]
    lines += [f"  {s.name:14s} {s.topic:20s} {s.kind:14s} {s.method:7s} max age {s.max_age_s * 1e3:g} ms"
              for s in p.streams.values()]
    for key, f in p.features.items():
        lines.append(f"{key} [{f.dim}]:")
        i = 0
        for seg in f.segments:
            lines.append(f"  {i}:{i + seg.dim}  {seg.stream}.{seg.field}: {', '.join(seg.names)}")
            i += seg.dim
    return "\n".join(lines)


def format_listing(root, rows: list[dict]) -> str:
    """The catalog's versions (rows of :func:`rwmu_data.catalog_listing.list_versions`), damaged ones marked."""
    if not rows:
        return f"no datasets in {root}"
    lines = [f"catalog {root}"]
    for row in rows:
        ref = DatasetRef.parse(row["dataset"])
        if row["problems"]:
            lines.append(f"  {ref.name}@v{ref.version:<3d} BROKEN: {row['problems'][0]} (rwmu-data validate {ref})")
            continue
        doms = ", ".join(f"{d} {fmt_count(n)}" for d, n in row["frames_by_domain"].items())
        lines.append(f"  {ref.name}@v{ref.version:<3d} {row['profile']:12s} {row['kind']:6s} {row['episodes']:6d} "
                     f"episodes {fmt_count(row['frames']):>7s} frames ({doms})  {row['created']}")
    return "\n".join(lines)


def format_info(info: dict) -> str:
    """:meth:`rwmu_data.catalog.Catalog.info` as text: counts, where the frames came from, features and stats."""
    lin = info["lineage"]
    made = (f"  profile {lin['profile']['name']}, {info['fps']} Hz, {info['episodes']} episodes, "
            f"{info['frames']:,} frames, made by {lin['kind']} with rwmu {lin['tool'].get('rwmu')}")
    lines = [f"{info['ref']}  ({info['path']})", made,
             "  frames by domain: " + ", ".join(f"{k} {v:,}" for k, v in info["frames_by_domain"].items()),
             "  frames by tier:   " + ", ".join(f"{k} {v:,}" for k, v in info["frames_by_tier"].items()),
             f"  content hash {lin['content_hash']}"]
    if lin["kind"] == "ingest":
        lines += [f"  source {s['file']}  sha256 {s['sha256'][:16]}...  {s['episodes']} episodes, {s['frames']:,} frames"
                  for s in lin["sources"]]
    else:
        lines += [f"  parent {par['dataset']}  content hash {par['content_hash'][:16]}..." for par in lin["parents"]]
        lines += [f"  budget {b['select']} {b['value']}: {b['frames']:,} frames from {', '.join(b['sources'])}"
                  for b in lin["parameters"]["budgets"]]
        lines += [f"  {t}" for t in lin["parameters"]["trimmed"]]
    lines.append("  features:")
    for key, f in info["features"].items():
        st = info["stats"].get(key, {})
        names = f["names"] or []
        lines.append(f"    {key} {f['shape']}: {', '.join(names[:4])}{', ...' if len(names) > 4 else ''}")
        if st:
            lines.append(f"      mean {_short(st.get('mean', []))}  std {_short(st.get('std', []))}")
    return "\n".join(lines)


def _short(values, n: int = 4) -> str:
    vals = values if isinstance(values, list) else [values]
    body = ", ".join(f"{v:.3g}" for v in vals[:n])
    return f"[{body}{', ...' if len(vals) > n else ''}]"
