"""The dataset catalog: immutable ``name@vN`` versions of LeRobot datasets, each with its lineage.

On disk::

    $RWMU_CATALOG (default ~/.cache/rwmu/catalog)
    └── anymal-real/
        ├── v1/                 a LeRobot dataset (see rwmu_data.dataset), files read-only
        ├── v2/
        └── .v3.tmp-<random>/   a version being written; renamed to v3 when complete

A version is never overwritten: it is written to a temporary folder and renamed into place only
when complete, so a crash leaves no half dataset, and an existing ``vN`` is never touched.
"""

from __future__ import annotations

import datetime as dt
import errno
import hashlib
import json
import logging
import os
import re
import shutil
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from rwmu_data.dataset import DONE_KEY, Episode, read_frames, write_lerobot
from rwmu_data.errors import CatalogError
from rwmu_data.profile import Profile, parse_profile

log = logging.getLogger(__name__)

CATALOG_ENV = "RWMU_CATALOG"
LINEAGE_FILE = "rwmu/lineage.json"
# Always used with fullmatch: `$` also matches before a trailing newline, and "name\n" would become a folder that
# no command can address.
_NAME = re.compile(r"[a-z0-9][a-z0-9._-]{0,63}")
_REF = re.compile(r"(?P<name>[^@]+?)(?:@v(?P<version>\d+))?")
TIERS = ("random", "medium", "expert", "mixed", "perturbed", "history")
"""Behaviour tiers an episode may carry (``tier``); ``history``: the rollouts of a PPO training run (``rwmu-train
behaviour --log-history``); None or absent: unknown."""
DOMAINS = ("sim", "real")
"""Domains an episode may carry (``domain``)."""


def default_catalog() -> Path:
    env = os.environ.get(CATALOG_ENV)
    if env:
        return Path(env).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache) / "rwmu" / "catalog"


@dataclass(frozen=True)
class DatasetRef:
    """``name@vN``; ``version`` None means the latest."""

    name: str
    version: int | None = None

    @classmethod
    def parse(cls, text: str) -> DatasetRef:
        m = _REF.fullmatch(text.strip())
        if not m:
            raise CatalogError(f"dataset reference {_shown(text)} must look like 'name' or 'name@v3'")
        name = m["name"]
        if not _NAME.fullmatch(name):
            raise CatalogError(f"dataset name {_shown(name)} must be lower-case letters, digits, '.', '_' or '-' "
                               "(at most 64, starting with a letter or digit)")
        return cls(name, int(m["version"]) if m["version"] else None)

    def __str__(self) -> str:
        return self.name if self.version is None else f"{self.name}@v{self.version}"


def tool_versions() -> dict[str, str]:
    out = {}
    for pkg in ("rwmu", "lerobot", "datasets", "mcap", "mcap-ros2-support", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def content_hash(root: Path) -> str:
    """sha256 over every file of a version (path and bytes), except the lineage file that records it."""
    h = hashlib.sha256()
    for path in sorted(p for p in Path(root).rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if rel == LINEAGE_FILE:
            continue
        h.update(rel.encode() + b"\0")
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        h.update(b"\0")
    return h.hexdigest()


class Catalog:
    """A folder of versioned datasets."""

    def __init__(self, root: str | Path | None = None):
        self.root = Path(root).expanduser() if root is not None else default_catalog()
        if self.root.exists() and not self.root.is_dir():
            raise CatalogError(f"catalog {self.root} is a file, not a folder; pass --catalog DIR (or set "
                               f"${CATALOG_ENV}) to a folder")

    def names(self) -> list[str]:
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir()  # a folder no writer could name is not a dataset
                      if p.is_dir() and _NAME.fullmatch(p.name) and self.versions(p.name))

    def versions(self, name: str) -> list[int]:
        folder = self.root / name
        if not folder.is_dir():
            return []
        return sorted(int(p.name[1:]) for p in folder.iterdir()
                      if p.is_dir() and re.fullmatch(r"v\d+", p.name) and (p / LINEAGE_FILE).exists())

    def resolve(self, ref: str | DatasetRef) -> DatasetRef:
        """The concrete ``name@vN`` (latest if no version is given).

        Raises:
            CatalogError: unknown name or version; the message lists what exists.
        """
        ref = DatasetRef.parse(ref) if isinstance(ref, str) else ref
        versions = self.versions(ref.name)
        if not versions:
            raise CatalogError(f"no dataset {ref.name!r} in catalog {self.root}; it has {self.names() or 'none'}. "
                               f"Create one with `rwmu-data ingest mcap ...` or pass --catalog")
        if ref.version is None:
            return DatasetRef(ref.name, versions[-1])
        if ref.version not in versions:
            raise CatalogError(f"{ref} does not exist in {self.root}; versions of {ref.name!r}: "
                               f"{', '.join(f'v{v}' for v in versions)}")
        return ref

    def path(self, ref: str | DatasetRef) -> Path:
        ref = self.resolve(ref)
        return self.root / ref.name / f"v{ref.version}"

    def lineage(self, ref: str | DatasetRef) -> dict:
        path = self.path(ref) / LINEAGE_FILE
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise CatalogError(f"{path} is unreadable ({type(e).__name__}); {self.resolve(ref)} is damaged: "
                               f"`rwmu-data validate {self.resolve(ref)}` says more") from None

    def problems(self, ref: str | DatasetRef) -> list[str]:
        """Cheap checks, no hashing: the metadata parses and every data file is whole (its parquet footer).

        What `list` marks, and what `mix`, training and evaluation refuse a source for; `validate` goes deeper.
        """
        ref = self.resolve(ref)
        root = self.path(ref)
        out = []
        for rel, needs in ((LINEAGE_FILE, ("profile", "frames", "episodes", "content_hash")),
                           ("meta/info.json", ("total_frames", "total_episodes", "features")),
                           ("meta/stats.json", ()), ("rwmu/episodes.jsonl", None)):
            path = root / rel
            if not path.is_file():
                out.append(f"{rel} is missing")
                continue
            if needs is None:
                continue
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                out.append(f"{rel} does not parse ({type(e).__name__}: {str(e)[:80]})")
                continue
            lacking = [k for k in needs if not isinstance(data, dict) or k not in data]
            if lacking:
                out.append(f"{rel} lacks {', '.join(lacking)}")
            if rel == "meta/stats.json" and isinstance(data, dict):
                out += _nonfinite_stats(data)
        parquets = sorted((root / "data").rglob("*.parquet"))
        if not parquets:
            out.append("data/ holds no parquet file")
        for path in parquets:
            with open(path, "rb") as f:
                size = f.seek(0, os.SEEK_END)
                f.seek(max(size - 4, 0))
                if size < 12 or f.read(4) != b"PAR1":
                    out.append(f"{path.relative_to(root)} is truncated ({size} bytes, no parquet footer)")
        return out

    def checked_path(self, ref: str | DatasetRef) -> Path:
        """:meth:`path` of a version that passes :meth:`problems`.

        Raises:
            CatalogError: the version is damaged; the message names the first problem.
        """
        ref = self.resolve(ref)
        found = self.problems(ref)
        if found:
            raise CatalogError(f"{ref} is damaged: {found[0]}" + (f" (and {len(found) - 1} more)" if len(found) > 1
                                                                     else "") + f"; run `rwmu-data validate {ref}`, "
                               "restore the version or use another")
        return self.path(ref)

    def frames(self, ref: str | DatasetRef, keys: list[str] | None = None):
        """The columns of a healthy version (:func:`rwmu_data.dataset.read_frames`)."""
        return read_frames(self.checked_path(ref), keys=keys)

    def profile(self, ref: str | DatasetRef) -> Profile:
        """The exact profile a version was written with (saved in its lineage)."""
        lin = self.lineage(ref)
        return parse_profile(lin["profile"]["toml"], f"lineage of {self.resolve(ref)}")

    def create(self, name: str, profile: Profile, episodes: Iterable[Episode], lineage: dict) -> DatasetRef:
        """Write a new version of ``name`` and return its reference.

        ``episodes`` may be a generator (e.g. one log file at a time). ``lineage`` holds the
        caller's sources/parents, parameters and seed; the catalog adds the rest.
        """
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            raise CatalogError(f"dataset name {_shown(name)} must be lower-case letters, digits, '.', '_' or '-' "
                               "(at most 64, starting with a letter or digit; no '@': the version is added for you)")
        folder = self.root / name
        folder.mkdir(parents=True, exist_ok=True)
        _remove_orphans(folder)
        version = (self.versions(name) or [0])[-1] + 1
        tmp = folder / f".v{version}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        summary = _Summary()
        try:
            frames = write_lerobot(tmp, profile, summary.watch(episodes), repo_id=f"rwmu/{name}")
            if frames == 0:
                raise CatalogError(f"nothing to write for {name!r}: no episode survived "
                                   "(see the report above for dropped frames and episodes)")
            full = {
                "name": name, "version": version, "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                "tool": tool_versions(), "profile": {"name": profile.name, "toml": profile.raw},
                **lineage,
                "frames": frames, "episodes": summary.episodes,
                "frames_by_domain": summary.by("domain"), "frames_by_tier": summary.by("tier"),
                "content_hash": content_hash(tmp),
            }
            (tmp / LINEAGE_FILE).write_text(json.dumps(full, indent=2, sort_keys=True, default=_json_default))
            while True:  # rename is atomic; a writer that lost the race for vN takes the next number
                final = folder / f"v{version}"
                if not final.exists():
                    try:
                        os.rename(tmp, final)
                        break
                    except OSError as e:
                        if e.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                            raise
                version += 1
                full["version"] = version
                (tmp / LINEAGE_FILE).write_text(json.dumps(full, indent=2, sort_keys=True, default=_json_default))
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            if not any(folder.iterdir()):  # a failed first version leaves no empty dataset folder
                folder.rmdir()
            raise
        _make_read_only(final)
        return DatasetRef(name, version)

    def info(self, ref: str | DatasetRef) -> dict:
        """Features, episode and frame counts per domain and tier, lineage and stats of a version."""
        ref = self.resolve(ref)
        root = self.checked_path(ref)
        info = json.loads((root / "meta" / "info.json").read_text())
        stats = json.loads((root / "meta" / "stats.json").read_text())
        lin = self.lineage(ref)
        feats = {k: {"shape": f["shape"], "names": f.get("names")} for k, f in info["features"].items()
                 if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")}
        return {"ref": str(ref), "path": str(root), "fps": info["fps"], "robot_type": info.get("robot_type"),
                "episodes": info["total_episodes"], "frames": info["total_frames"], "features": feats,
                "frames_by_domain": lin.get("frames_by_domain", {}), "frames_by_tier": lin.get("frames_by_tier", {}),
                "lineage": lin, "stats": {k: v for k, v in stats.items() if k in feats}}

    def validate(self, ref: str | DatasetRef) -> list[str]:
        """Re-hash a version and check its frames and stats. Returns the problems found (empty: valid)."""
        ref = self.resolve(ref)
        root = self.path(ref)
        problems = self.problems(ref)
        if any(_NONFINITE_STATS not in p for p in problems):
            return problems
        try:  # NaN in the stats: the frames say where
            return self._validate_deep(ref, root) or problems
        except Exception as e:  # noqa: BLE001 - whatever a damaged file raises is the finding
            return [f"cannot read the version ({type(e).__name__}: {str(e)[:160]})"]

    def _validate_deep(self, ref: DatasetRef, root: Path) -> list[str]:
        problems = []
        lin = self.lineage(ref)
        if (lin.get("name"), lin.get("version")) != (ref.name, ref.version):  # a copied or linked version folder
            problems.append(f"the lineage is that of {lin.get('name')}@v{lin.get('version')}, but the folder is {ref} "
                            f"({root}{' -> ' + str(root.resolve()) if root.is_symlink() else ''}): a copy or link of "
                            "another version; remove it and write the version again (ingest, mix)")
        actual = content_hash(root)
        if actual != lin.get("content_hash"):
            problems.append(f"content hash {actual[:12]} differs from lineage {str(lin.get('content_hash'))[:12]}: "
                            "files were changed after writing")
        info = json.loads((root / "meta" / "info.json").read_text())
        frames = read_frames(root)
        n = len(frames)
        if n != info["total_frames"] or n != lin.get("frames"):
            problems.append(f"{n} frames on disk, info.json says {info['total_frames']}, lineage {lin.get('frames')}")
        bounds = frames.episode_bounds() if n else np.zeros((0, 2), dtype=int)
        if len(bounds) != info["total_episodes"] or len(frames.episodes) != len(bounds):
            problems.append(f"{len(bounds)} episodes in data, info.json says {info['total_episodes']}, "
                            f"rwmu/episodes.jsonl lists {len(frames.episodes)}")
        fi = frames.columns["frame_index"]
        for i, (lo, hi) in enumerate(bounds):
            if not np.array_equal(fi[lo:hi], np.arange(hi - lo)):
                problems.append(f"episode {i}: frame_index is not 0..{hi - lo - 1}")
            if i < len(frames.episodes) and frames.episodes[i].get("length") != hi - lo:
                problems.append(f"episode {i}: {hi - lo} frames, rwmu/episodes.jsonl says {frames.episodes[i]['length']}")
            if frames.columns[DONE_KEY][lo:hi - 1].any():
                problems.append(f"episode {i}: next.done is set before its last frame")
        stats = json.loads((root / "meta" / "stats.json").read_text())
        for key, col in frames.columns.items():
            if col.dtype != np.float32:
                continue
            bad = ~np.isfinite(col.reshape(len(col), -1)).all(axis=1)
            if bad.any():
                first = int(np.argmax(bad))
                ep = int(np.searchsorted(bounds[:, 1], first, side="right")) if len(bounds) else 0
                problems.append(f"{key}: NaN or inf in {int(bad.sum()):,} frames (first: frame {first}, in episode "
                                f"{ep}); a model trained on them is poisoned: re-ingest with --drop-nonfinite")
                continue  # its stats are NaN too; nothing more to compare
            s = stats.get(key)
            if s is None:
                problems.append(f"{key}: missing from meta/stats.json")
                continue
            for stat, value in (("mean", col.mean(axis=0, dtype=np.float64)), ("min", col.min(axis=0)),
                                ("max", col.max(axis=0)), ("std", col.std(axis=0, dtype=np.float64))):
                ref_v = np.asarray(s[stat], dtype=np.float64)
                # lerobot accumulates in float32: a nearly constant dimension (gravity z) can get std 0.
                if not np.allclose(value, ref_v, rtol=1e-3, atol=1e-3 if stat == "std" else 1e-4):
                    worst = int(np.argmax(np.abs(value - ref_v)))
                    problems.append(f"{key}: stats {stat}[{worst}] is {ref_v[worst]:.6g} in meta/stats.json, "
                                    f"data gives {value[worst]:.6g}")
        return problems

    def find(self, profile: str | None = None, domain: str | None = None) -> list[DatasetRef]:
        """Latest versions whose profile (and, if given, single domain) match."""
        out = []
        for name in self.names():
            ref = self.resolve(name)
            if self.problems(ref):  # a damaged version is never picked for the user
                continue
            lin = self.lineage(ref)
            if profile and lin["profile"]["name"] != profile:
                continue
            if domain and set(lin.get("frames_by_domain", {})) != {domain}:
                continue
            out.append(ref)
        return out


_NONFINITE_STATS = "NaN or inf statistics"


def _nonfinite_stats(stats: dict) -> list[str]:
    """Features whose meta/stats.json min, max or mean is NaN or inf: their frames hold such values (cheap to see)."""
    out = []
    for key, s in stats.items():
        if not isinstance(s, dict):
            continue
        try:
            values = [np.asarray(s[k], dtype=np.float64) for k in ("min", "max", "mean") if k in s]
        except (TypeError, ValueError):
            continue
        if any(not np.isfinite(v).all() for v in values):
            out.append(f"meta/stats.json: {key} has {_NONFINITE_STATS}, so its frames hold NaN or inf")
    return out


class _Summary:
    """Counts episodes and frames per domain and tier as episodes stream past."""

    def __init__(self):
        self.episodes = 0
        self.frames: dict[tuple[str, str], int] = {}

    def watch(self, episodes: Iterable[Episode]):
        for ep in episodes:
            _check_labels(ep.meta, self.episodes)
            self.episodes += 1
            for field in ("domain", "tier"):
                key = (field, str(ep.meta.get(field) or "unknown"))
                self.frames[key] = self.frames.get(key, 0) + len(ep)
            yield ep

    def by(self, field: str) -> dict[str, int]:
        return {v: n for (f, v), n in sorted(self.frames.items()) if f == field}


def _check_labels(meta: dict, index: int) -> None:
    """An episode's domain and tier, from the user or from a log's own metadata record, are names from a fixed list:
    they go into file metadata, listings and `mix --tier` labels (a log once carried tier '../../etc/passwd')."""
    for field, allowed in (("domain", DOMAINS), ("tier", TIERS)):
        value = meta.get(field)
        if value is not None and value not in allowed:
            source = meta.get("source") if isinstance(meta.get("source"), dict) else {}
            where = meta.get("file_report") or source.get("file") or f"episode {index}"
            raise CatalogError(f"{_shown(where)}: episode {field} {_shown(value)} (from its metadata) is not one of "
                               f"{', '.join(allowed)}; give --{field} explicitly or fix the log's metadata record")


def _shown(value: object, limit: int = 80) -> str:
    """``repr(value)`` for a message, cut past ``limit`` characters (a 5,000-character name stays readable)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(str(value)):,} characters)"


def _remove_orphans(folder: Path) -> None:
    """Delete ``.vN.tmp-PID-*`` folders whose writer process is gone (killed with -9, or a crashed machine)."""
    for tmp in folder.glob(".v*.tmp-*"):
        m = re.fullmatch(r"\.v\d+\.tmp-(\d+)-[0-9a-f]+", tmp.name)
        if m is None:  # an older rwmu's temporary (no pid): nobody can still be writing it after a day
            alive = dt.datetime.now().timestamp() - tmp.stat().st_mtime < 86400
        else:
            try:
                os.kill(int(m[1]), 0)
                alive = True
            except ProcessLookupError:
                alive = False
            except PermissionError:  # another user's live process
                alive = True
        if not alive:
            log.warning("removing %s, left by a writer that is gone", tmp)
            shutil.rmtree(tmp, ignore_errors=True)


def _make_read_only(root: Path) -> None:
    for p in root.rglob("*"):
        if p.is_file():
            p.chmod(0o444)


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"cannot write {type(o).__name__} to lineage")
