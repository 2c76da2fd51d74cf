"""Bring an existing LeRobot v3 dataset into the catalog: one edited with lerobot's tools, or a user's own.

The dataset's frames are read with pyarrow and checked against a robot profile: every profile feature must be
there (under its own key or one ``rename`` maps to it) with the profile's width, at the profile's fps. Episode
domain, tier and source come from rwmu's columns in lerobot's episode table when the dataset has them
(:data:`rwmu_data.dataset.EPISODE_COLUMNS`, e.g. after ``merge_datasets``), else from the arguments; the new
version's lineage records the source folder and a digest of its files.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from rwmu_data.catalog import Catalog, DatasetRef
from rwmu_data.dataset import DONE_KEY, MIN_EPISODE_FRAMES, Episode, column_values, read_episode_meta
from rwmu_data.errors import IngestError
from rwmu_data.profile import Profile

DONE_MODES = ("failure", "ignore")
"""How a source's ``next.done`` is read: rwmu's failure marker (on the frame a failure is observed, the last of
its episode), or ignored (lerobot's own datasets often set it on every episode's last frame)."""


@dataclass
class LeRobotReport:
    """What an ingest of a LeRobot dataset kept and dropped."""

    episodes: int = 0
    frames: int = 0
    failures: int = 0
    dropped_short_episodes: int = 0
    ignored_features: list[str] = field(default_factory=list)
    metadata_from: str = ""
    """``columns`` (the dataset's rwmu_* episode columns), ``arguments``, or both."""


def ingest_lerobot(path: str | Path, profile: Profile, *, name: str, catalog: Catalog, domain: str | None = None,
                   tier: str | None = None, rename: dict[str, str] | None = None, done: str = "failure",
                   min_frames: int = MIN_EPISODE_FRAMES) -> tuple[DatasetRef, LeRobotReport]:
    """Write the LeRobot dataset at ``path`` as a new version ``name@vN`` of ``catalog``.

    Args:
        path: the dataset's root folder (``meta/info.json``, ``data/``).
        profile: the robot profile its features must follow.
        domain: ``sim`` or ``real`` for episodes whose metadata does not say; required when any lacks it.
        tier: behaviour tier for episodes whose metadata does not say (else "unknown").
        rename: source feature key -> profile feature key.
        done: see :data:`DONE_MODES`.
        min_frames: shorter episodes are dropped (as ``ingest mcap`` does).

    Raises:
        IngestError: not a LeRobot v3 dataset, a missing or misfit feature, another fps, a failure marked before
            an episode's last frame, or no domain for an episode.
    """
    root = Path(path)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise IngestError(f"{root}: no meta/info.json; give the root folder of a LeRobot dataset")
    info = json.loads(info_path.read_text())
    version = str(info.get("codebase_version", "?"))
    if not version.startswith("v3"):
        raise IngestError(f"{info_path}: LeRobot format {version}; rwmu reads v3.x (convert it with lerobot's "
                          "`convert_dataset_v21_to_v30` first)")
    if info.get("fps") != profile.fps:
        raise IngestError(f"{info_path}: fps {info.get('fps')}, profile {profile.name} is {profile.fps} Hz; "
                          "resample the source or use a profile of its rate")
    if domain not in (None, "sim", "real"):
        raise IngestError(f"`domain` must be 'sim' or 'real', got {domain!r}")
    if done not in DONE_MODES:
        raise IngestError(f"`done` must be one of {', '.join(DONE_MODES)}, got {done!r}")
    feats = info.get("features", {})
    rename = dict(rename or {})
    for src, dst in rename.items():
        if src not in feats:
            raise IngestError(f"{info_path}: --rename {src}={dst}: no feature {src!r}; it has {sorted(feats)}")
        if dst not in profile.features:
            raise IngestError(f"--rename {src}={dst}: profile {profile.name} has no feature {dst!r}; its features "
                              f"are {sorted(profile.features)}")
    source_of = {dst: src for src, dst in rename.items()}
    columns = {}
    for key, f in profile.features.items():
        src = source_of.get(key, key)
        spec = feats.get(src)
        if spec is None:
            raise IngestError(f"{info_path}: no feature {src!r} for profile {profile.name}'s {key!r} ({f.dim} values: "
                              f"{', '.join(f.names[:4])}{', ...' if f.dim > 4 else ''}); map one with "
                              f"--rename SOURCE={key}")
        shape = tuple(spec.get("shape", ()))
        if spec.get("dtype") not in ("float32", "float64") or shape != (f.dim,):
            raise IngestError(f"{info_path}: feature {src!r} is {spec.get('dtype')} {shape}, profile "
                              f"{profile.name}'s {key!r} needs float32 or float64 ({f.dim},)")
        columns[key] = src
    has_done = DONE_KEY in feats
    report = LeRobotReport(ignored_features=sorted(k for k in feats if k not in columns.values()
                                                   and k not in (DONE_KEY, "timestamp", "frame_index",
                                                                 "episode_index", "index", "task_index")))
    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        raise IngestError(f"{root}: no data/*.parquet files")
    wanted = sorted(set(columns.values())) + ["episode_index", "index"] + ([DONE_KEY] if has_done else [])
    table = pq.ParquetDataset(files).read(columns=wanted)
    order = np.argsort(table.column("index").to_numpy(), kind="stable")
    episode = table.column("episode_index").to_numpy().astype(np.int64)[order]
    arrays = {}
    for key, src in columns.items():
        col = table.column(src).combine_chunks()
        arrays[key] = column_values(col).reshape(-1, profile.features[key].dim).astype(np.float32)[order]
        if not np.isfinite(arrays[key]).all():
            raise IngestError(f"{root}: feature {src!r} holds NaN or infinite values; clean the source first")
    dones = np.zeros(len(order), dtype=bool)
    if has_done and done == "failure":
        dones = column_values(table.column(DONE_KEY).combine_chunks()).astype(bool)[order]
    metas = {m["episode_index"]: m for m in read_episode_meta(root)}
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    bounds = np.stack([starts, np.r_[starts[1:], len(episode)]], axis=1)
    used = set()
    missing_domain = [int(episode[a]) for a, _ in bounds if not metas.get(int(episode[a]), {}).get("domain")]
    if missing_domain and domain is None:
        raise IngestError(f"{root}: {len(missing_domain)} episode(s) (first: {missing_domain[0]}) carry no domain "
                          "(no rwmu_domain column, e.g. after lerobot's delete_episodes or split_dataset); pass "
                          "--domain sim or --domain real")
    digest = _digest(root)

    def episodes():
        for a, b in bounds:
            index = int(episode[a])
            d = dones[a:b]
            if d[:-1].any():
                raise IngestError(f"{root}: episode {index} has {DONE_KEY} on frame {int(np.argmax(d))} of {b - a}; "
                                  "rwmu reads it as a failure, which ends an episode. Pass --done ignore if it "
                                  "means something else")
            if b - a < min_frames:
                report.dropped_short_episodes += 1
                continue
            src = metas.get(index, {})
            meta = {"domain": src.get("domain") or domain, "source": {"lerobot": str(root), "episode_index": index}}
            used.add("columns" if src.get("domain") else "arguments")
            if src.get("tier") or tier:
                meta["tier"] = src.get("tier") or tier
            if src.get("source"):
                meta["source"]["file"] = src["source"] if isinstance(src["source"], str) else src["source"].get("file")
            meta["outcome"] = "failure" if d[-1] else "end"
            report.episodes += 1
            report.frames += b - a
            report.failures += int(d[-1])
            yield Episode(data={**{k: v[a:b] for k, v in arrays.items()}, DONE_KEY: d.copy()}, meta=meta)

    lineage = {"kind": "ingest", "sources": [{"lerobot": str(root.resolve()), "codebase_version": version,
                                              "sha256": digest}],
               "parameters": {"format": "lerobot", "domain": domain, "tier": tier, "rename": rename, "done": done,
                              "min_frames": min_frames}, "seed": None}
    ref = catalog.create(name, profile, episodes(), lineage)
    report.metadata_from = " and ".join(sorted(used))
    return ref, report


def _digest(root: Path) -> str:
    """sha256 over the dataset's meta/ and data/ files (path and bytes): which source a version came from."""
    h = hashlib.sha256()
    for p in sorted(q for sub in ("meta", "data") for q in (root / sub).rglob("*") if q.is_file()):
        h.update(str(p.relative_to(root)).encode())
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


__all__ = ["DONE_MODES", "LeRobotReport", "ingest_lerobot"]
