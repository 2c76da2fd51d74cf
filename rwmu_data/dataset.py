"""LeRobot v3 datasets: writing episodes through lerobot's own API, reading columns back fast.

A dataset version on disk::

    v1/
    ├── meta/                 lerobot: info.json, stats.json, tasks.parquet, episodes/
    ├── data/chunk-000/       lerobot: file-000.parquet (frames)
    └── rwmu/
        ├── episodes.jsonl    one line per episode: domain, tier, source, sync report
        └── lineage.json      sources, profile, tool version, parameters, seed, content hash

lerobot and Hugging Face ``datasets`` read ``meta/`` and ``data/`` unchanged; ``rwmu/`` is ours. Each episode's
domain, tier, source log and outcome are also string columns of lerobot's own episode table
(``meta/episodes/*.parquet``: ``rwmu_domain``, ``rwmu_tier``, ``rwmu_source``, ``rwmu_outcome``), so that LeRobot
users can filter by them (``LeRobotDataset(...).meta.episodes``) and ``merge_datasets`` keeps them; lerobot's
``delete_episodes`` and ``split_dataset`` rebuild that table without them (``rwmu-data ingest lerobot`` then asks
for ``--domain``).
"""

from __future__ import annotations

import itertools
import json
import logging
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from rwmu_data.errors import CatalogError
from rwmu_data.files import atomic_write
from rwmu_data.profile import Profile

log = logging.getLogger(__name__)

DONE_KEY = "next.done"
REWARD_KEY = "next.reward"
"""Optional (T, 1) float32: the task's reward of the step from frame t to t + 1 (``rwmu-data reward``); 0 on the
last frame of an episode, which has no next frame."""
MIN_EPISODE_FRAMES = 50
"""The shortest episode worth keeping, for ingest, collect and mix alike: one M=32 + N=8 training window and
some slack. Shorter ones train nothing and are dropped (ingest, collect) or never cut (mix)."""
EPISODES_FILE = "rwmu/episodes.jsonl"
EPISODE_COLUMNS = ("domain", "tier", "source", "outcome")
"""Per-episode metadata also written as ``rwmu_<field>`` string columns of lerobot's episode table."""
LEROBOT_DEFAULT_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


@dataclass
class Episode:
    """One episode's frames. ``data``: feature key -> (T, D) float32, and ``next.done`` (T,) bool."""

    data: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.data[DONE_KEY])


def lerobot_features(profile: Profile, reward: bool = False) -> dict:
    """The ``features`` dict for ``LeRobotDataset.create``, with every dimension named."""
    feats = {key: {"dtype": "float32", "shape": (f.dim,), "names": f.names} for key, f in profile.features.items()}
    feats[DONE_KEY] = {"dtype": "bool", "shape": (1,), "names": None}
    if reward:
        feats[REWARD_KEY] = {"dtype": "float32", "shape": (1,), "names": None}
    return feats


def write_lerobot(root: Path, profile: Profile, episodes, repo_id: str, fast: bool = True) -> int:
    """Write episodes as a new LeRobot dataset at ``root`` (which must not exist). Returns frames written.

    Uses ``save_episode(episode_data=...)``, lerobot's documented pre-built-episode path: one
    call per episode with whole arrays instead of one ``add_frame`` per frame (which, without
    images, spends most of its time in per-frame validation).

    ``fast``: skip lerobot's per-row image-embedding pass (``embed_images``, a row-by-row
    ``datasets.map``), which is an identity for state-only features and took 5x the rest of the
    write (bench/bench_data.py). A test checks that both paths write identical parquet.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    with _no_image_embedding(fast), _quiet_datasets():
        return _write(root, profile, episodes, repo_id, LeRobotDataset)


def _write(root: Path, profile: Profile, episodes, repo_id: str, LeRobotDataset) -> int:
    episodes = iter(episodes)
    first = next(episodes, None)
    reward = first is not None and REWARD_KEY in first.data  # the first episode decides; all must agree
    ds = LeRobotDataset.create(repo_id=repo_id, fps=profile.fps, features=lerobot_features(profile, reward),
                               root=root, robot_type=profile.robot_type, use_videos=False,
                               video_backend="pyav")  # no videos; skips lerobot's noisy torchcodec probe
    keys = list(profile.features) + ([REWARD_KEY] if reward else [])
    metas = []
    frames = 0
    try:
        for i, ep in enumerate(itertools.chain([first] if first is not None else [], episodes)):
            if (REWARD_KEY in ep.data) != reward:
                raise CatalogError(f"episode {i} {'lacks' if reward else 'has'} {REWARD_KEY!r} and episode 0 "
                                   f"{'has' if reward else 'lacks'} it: a dataset has rewards on every episode or on "
                                   "none (give every source `rwmu-data reward`, or none)")
            n = len(ep)
            buf = {"size": n, "task": [profile.task] * n, "episode_index": i,
                   "frame_index": np.arange(n, dtype=np.int64),
                   "timestamp": (np.arange(n, dtype=np.float64) / profile.fps).astype(np.float32),
                   "index": None, "task_index": None}
            for k in keys:
                buf[k] = np.ascontiguousarray(ep.data[k], dtype=np.float32).reshape(n, -1)
            buf[DONE_KEY] = np.asarray(ep.data[DONE_KEY], dtype=bool)
            ds.save_episode(episode_data=buf)
            metas.append({"episode_index": i, "length": n, **ep.meta})
            frames += n
    finally:
        ds.finalize()
    _sort_stats(root)
    _tag_episode_table(root, metas)
    (root / "rwmu").mkdir(exist_ok=True)
    (root / EPISODES_FILE).write_text("".join(json.dumps(m, sort_keys=True) + "\n" for m in metas))
    return frames


def _sort_stats(root: Path) -> None:
    """Rewrite ``meta/stats.json`` with its keys sorted: lerobot's ``aggregate_stats`` orders the features by a set,
    so the same frames gave a different file (and content hash) under each ``PYTHONHASHSEED``."""
    path = Path(root) / "meta" / "stats.json"
    if path.is_file():
        path.write_text(json.dumps(json.loads(path.read_text()), indent=4, sort_keys=True))


def episode_column_value(meta: dict, name: str) -> str:
    """An episode's ``rwmu_<name>`` value: its source log's file name, else the field as a string ("" if unset)."""
    value = meta.get(name)
    if name == "source" and isinstance(value, dict):
        value = value.get("file")
    return "" if value is None else str(value)


def _tag_episode_table(root: Path, metas: list[dict]) -> None:
    """Add :data:`EPISODE_COLUMNS` to every file of lerobot's episode table (one schema across files)."""
    by_index = {m["episode_index"]: m for m in metas}
    for path in sorted((root / "meta" / "episodes").rglob("*.parquet")):
        table = pq.read_table(path)
        index = table.column("episode_index").to_pylist()
        for name in EPISODE_COLUMNS:
            values = [episode_column_value(by_index.get(i, {}), name) for i in index]
            table = table.append_column(pa.field(f"rwmu_{name}", pa.string()), pa.array(values, pa.string()))
        atomic_write(path, lambda tmp, table=table: pq.write_table(table, tmp))


@dataclass
class Frames:
    """All frames of a dataset as contiguous arrays, plus per-episode metadata.

    ``columns``: feature key -> (N, D) float32, ``next.done`` (N,) bool, ``episode_index`` (N,) int64,
    ``frame_index`` (N,) int64, in dataset order.
    """

    columns: dict[str, np.ndarray]
    episodes: list[dict]
    _bounds: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.columns["episode_index"])

    def episode_bounds(self) -> np.ndarray:
        """Start and end (exclusive) row of each episode. Shape: (num_episodes, 2)."""
        if self._bounds is None:
            ep = self.columns["episode_index"]
            starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]]) if len(ep) else np.zeros(0, dtype=np.int64)
            self._bounds = np.stack([starts, np.r_[starts[1:], len(ep)].astype(np.int64)], axis=1)
        return self._bounds

    def episode(self, i: int) -> Episode:
        lo, hi = self.episode_bounds()[i]
        data = {k: v[lo:hi] for k, v in self.columns.items() if k not in ("episode_index", "frame_index")}
        return Episode(data=data, meta={k: v for k, v in self.episodes[i].items()
                                        if k not in ("episode_index", "length")})


def read_frames(root: Path, keys: list[str] | None = None) -> Frames:
    """Read a dataset's frame columns with pyarrow (no per-item Python), sorted by global index."""
    root = Path(root)
    info = json.loads((root / "meta" / "info.json").read_text())
    feats = [k for k, f in info["features"].items() if f["dtype"] == "float32" and k not in LEROBOT_DEFAULT_KEYS]
    if keys is not None:
        feats = [k for k in feats if k in keys]
    files = sorted((root / "data").rglob("*.parquet"))
    cols = feats + [DONE_KEY, "episode_index", "frame_index", "index"]
    table = pq.ParquetDataset(files).read(columns=cols) if files else None
    out: dict[str, np.ndarray] = {}
    if table is None or table.num_rows == 0:
        for k in feats:
            out[k] = np.zeros((0, info["features"][k]["shape"][0]), dtype=np.float32)
        out[DONE_KEY] = np.zeros(0, dtype=bool)
        out["episode_index"] = out["frame_index"] = np.zeros(0, dtype=np.int64)
        return Frames(columns=out, episodes=read_episode_meta(root))
    order = np.argsort(table.column("index").to_numpy(), kind="stable")
    for k in feats:
        col = table.column(k).combine_chunks()
        dim = info["features"][k]["shape"][0]
        out[k] = column_values(col).reshape(-1, dim).astype(np.float32, copy=False)[order]
    out[DONE_KEY] = table.column(DONE_KEY).to_numpy(zero_copy_only=False).astype(bool)[order]
    out["episode_index"] = table.column("episode_index").to_numpy().astype(np.int64)[order]
    out["frame_index"] = table.column("frame_index").to_numpy().astype(np.int64)[order]
    return Frames(columns=out, episodes=read_episode_meta(root))


def column_values(col) -> np.ndarray:
    """A parquet column's values, flat: lerobot stores a (D,) feature as a list per row, a (1,) one as a scalar."""
    if pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type) or pa.types.is_large_list(col.type):
        col = col.flatten()
    return col.to_numpy(zero_copy_only=False)


@contextmanager
def _no_image_embedding(enabled: bool):
    """Replace lerobot's ``embed_images`` with an identity while writing a dataset without images."""
    if not enabled:
        yield
        return
    from lerobot.datasets import dataset_writer

    original = dataset_writer.embed_images
    dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = original


@contextmanager
def _quiet_datasets():
    import datasets

    was = datasets.is_progress_bar_enabled()
    datasets.disable_progress_bars()
    try:
        yield
    finally:
        if was:
            datasets.enable_progress_bars()


def read_episode_meta(root: Path) -> list[dict]:
    """Per-episode metadata: rwmu's sidecar, else what lerobot's episode table carries (index, length and any
    ``rwmu_*`` columns, e.g. after a lerobot tool rewrote the dataset without ``rwmu/``)."""
    path = Path(root) / EPISODES_FILE
    if path.exists():
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    files = sorted((Path(root) / "meta" / "episodes").rglob("*.parquet"))
    if not files:
        return []
    tables = [pq.read_table(f) for f in files]
    out = []
    for table in tables:
        cols = {c: table.column(c).to_pylist() for c in table.column_names
                if c in ("episode_index", "length") or c.startswith("rwmu_")}
        for row in range(table.num_rows):
            meta = {"episode_index": int(cols["episode_index"][row]), "length": int(cols["length"][row])}
            for name in EPISODE_COLUMNS:
                value = cols.get(f"rwmu_{name}", [None] * table.num_rows)[row]
                if value:
                    meta[name] = value
            out.append(meta)
    return sorted(out, key=lambda m: m["episode_index"])
