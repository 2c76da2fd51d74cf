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
import pyarrow as pa
import pyarrow.parquet as pq

from rwmu_data.catalog import Catalog, DatasetRef
from rwmu_data.dataset import DONE_KEY, MIN_EPISODE_FRAMES, Episode, column_values, read_episode_meta
from rwmu_data.errors import IngestError
from rwmu_data.profile import Profile
from rwmu_data.resample import runs

_READ_ERRORS = (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError, MemoryError, pa.ArrowException)
"""What pyarrow, json and numpy raise on a damaged file (UnicodeDecodeError and JSON errors are ValueErrors)."""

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
    nonfinite: dict[str, int] = field(default_factory=dict)
    """Per feature: frames holding NaN or inf, dropped (``drop_nonfinite``)."""


def ingest_lerobot(path: str | Path, profile: Profile, *, name: str, catalog: Catalog, domain: str | None = None,
                   tier: str | None = None, rename: dict[str, str] | None = None, done: str = "failure",
                   min_frames: int = MIN_EPISODE_FRAMES,
                   drop_nonfinite: bool = False) -> tuple[DatasetRef, LeRobotReport]:
    """Write the LeRobot dataset at ``path`` as a new version ``name@vN`` of ``catalog``.

    Args:
        path: the dataset's root folder (``meta/info.json``, ``data/``).
        profile: the robot profile its features must follow.
        domain: ``sim`` or ``real`` for episodes whose metadata does not say; required when any lacks it.
        tier: behaviour tier for episodes whose metadata does not say (else "unknown").
        rename: source feature key -> profile feature key.
        done: see :data:`DONE_MODES`.
        min_frames: shorter episodes are dropped (as ``ingest mcap`` does).
        drop_nonfinite: drop frames holding NaN or inf, splitting their episodes (the lineage says so); by
            default such a dataset is refused.

    Raises:
        IngestError: not a LeRobot v3 dataset, a damaged or unreadable file, a missing or misfit feature, another
            fps, NaN or inf in a feature, a failure marked before an episode's last frame, or no domain for an
            episode.
    """
    root = Path(path)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise IngestError(f"{root}: no meta/info.json; give the root folder of a LeRobot dataset")
    try:
        info = json.loads(info_path.read_text())
    except _READ_ERRORS as e:
        raise IngestError(f"{info_path}: unreadable ({_one_line(e)}); restore the dataset's meta/info.json") from None
    if not isinstance(info, dict) or not isinstance(info.get("features", {}), dict):
        raise IngestError(f"{info_path}: not a LeRobot info file (a JSON object with a `features` object); restore it")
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
        if spec is not None and not isinstance(spec, dict):
            raise IngestError(f"{info_path}: feature {src!r} is {spec!r}, not an object with dtype and shape")
        if spec is None:
            raise IngestError(f"{info_path}: no feature {src!r} for profile {profile.name}'s {key!r} ({f.dim} values: "
                              f"{', '.join(f.names[:4])}{', ...' if f.dim > 4 else ''}); map one with "
                              f"--rename SOURCE={key}")
        shape = tuple(spec.get("shape", ())) if isinstance(spec.get("shape", ()), list) else None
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
    table = _read_table(root, files, wanted)
    try:
        order = np.argsort(table.column("index").to_numpy(), kind="stable")
        episode = table.column("episode_index").to_numpy().astype(np.int64)[order]
        arrays = {}
        for key, src in columns.items():
            col = table.column(src).combine_chunks()
            with np.errstate(over="ignore", invalid="ignore"):  # float32 overflow becomes inf, refused below
                arrays[key] = column_values(col).reshape(-1, profile.features[key].dim).astype(np.float32)[order]
        dones = np.zeros(len(order), dtype=bool)
        if has_done and done == "failure":
            dones = column_values(table.column(DONE_KEY).combine_chunks()).astype(bool)[order]
    except _READ_ERRORS as e:
        raise IngestError(f"{root / 'data'}: frames do not fit info.json's features ({_one_line(e)}); restore the "
                          "dataset or fix meta/info.json") from None
    finite = _finite_frames(root, arrays, columns, episode, profile.fps, drop_nonfinite, report)
    try:
        metas = {int(m["episode_index"]): m for m in read_episode_meta(root)}
    except _READ_ERRORS as e:
        raise IngestError(f"{root}: episode metadata unreadable ({_one_line(e)}); restore rwmu/episodes.jsonl or "
                          "meta/episodes/") from None
    bad = [i for i, m in metas.items() if m.get("domain") not in (None, "", "sim", "real")]
    if bad:
        raise IngestError(f"{root}: episode {bad[0]} has domain {metas[bad[0]]['domain']!r}; it must be 'sim' or "
                          "'real'. Fix the episode metadata")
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
            for lo, hi in runs(finite[a:b]):  # the whole episode, unless frames with NaN or inf were dropped
                lo, hi = a + lo, a + hi
                if hi - lo < min_frames:
                    report.dropped_short_episodes += 1
                    continue
                src = metas.get(index, {})
                meta = {"domain": src.get("domain") or domain,
                        "source": {"lerobot": str(root), "episode_index": index}}
                used.add("columns" if src.get("domain") else "arguments")
                if src.get("tier") or tier:
                    meta["tier"] = src.get("tier") or tier
                if isinstance(src.get("source"), (str, dict)):
                    meta["source"]["file"] = (src["source"] if isinstance(src["source"], str)
                                              else src["source"].get("file"))
                failed = bool(dones[hi - 1]) and hi == b
                meta["outcome"] = "failure" if failed else "end" if hi == b else "cut"
                report.episodes += 1
                report.frames += hi - lo
                report.failures += int(failed)
                part = np.zeros(hi - lo, dtype=bool)
                part[-1] = failed
                yield Episode(data={**{k: v[lo:hi] for k, v in arrays.items()}, DONE_KEY: part}, meta=meta)

    lineage = {"kind": "ingest", "sources": [{"lerobot": str(root.resolve()), "codebase_version": version,
                                              "sha256": digest}],
               "parameters": {"format": "lerobot", "domain": domain, "tier": tier, "rename": rename, "done": done,
                              "min_frames": min_frames, "drop_nonfinite": drop_nonfinite,
                              "dropped_nonfinite": report.nonfinite}, "seed": None}
    ref = catalog.create(name, profile, episodes(), lineage)
    report.metadata_from = " and ".join(sorted(used))
    return ref, report


def _one_line(e: BaseException) -> str:
    text = " ".join(f"{type(e).__name__}: {e}".split())
    return text[:160]


def _read_table(root: Path, files: list[Path], columns: list[str]) -> pa.Table:
    """The columns of every data file; a damaged file is named."""
    try:
        return pq.ParquetDataset(files).read(columns=columns)
    except _READ_ERRORS as e:
        for f in files:  # which one
            try:
                pq.read_table(f, columns=columns)
            except _READ_ERRORS as e_file:
                raise IngestError(f"{f}: unreadable parquet file ({_one_line(e_file)}); restore it from the "
                                  "dataset's source") from None
        raise IngestError(f"{root / 'data'}: the parquet files do not read together ({_one_line(e)}); they must "
                          "share one schema") from None


def _finite_frames(root: Path, arrays: dict[str, np.ndarray], columns: dict[str, str], episode: np.ndarray,
                   fps: int, drop: bool, report: LeRobotReport) -> np.ndarray:
    """Frames without NaN or inf. Without ``drop``, any other frame is an error naming where they are."""
    finite = np.ones(len(episode), dtype=bool)
    found = []
    for key, values in arrays.items():
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            first = np.flatnonzero(bad)[:3]
            ep = episode[first]
            starts = np.searchsorted(episode, ep)  # frames are sorted by index, so episodes are contiguous
            where = ", ".join(f"episode {int(e)} frame {int(i - s)} at {(i - s) / fps:.3f} s"
                              for e, i, s in zip(ep, first, starts, strict=True))
            found.append(f"{columns[key]!r} in {int(bad.sum()):,} frames (first: {where})")
            report.nonfinite[key] = int(bad.sum())
            finite &= ~bad
    if found and not drop:
        raise IngestError(f"{root}: NaN or inf (or values past float32's range) in {'; '.join(found)}. Nothing was "
                          "written. Clean the source, or pass --drop-nonfinite to drop those frames")
    return finite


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
