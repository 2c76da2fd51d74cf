"""Training windows for world models: history + forecast frames cut from whole dataset columns.

A window is the rows ``[s, s + history + forecast)`` of a dataset. It must lie inside one episode
and hold no ``next.done`` before its last row: a window never crosses an episode end or a failure,
but a failure at its very last (forecast) frame is kept so that the termination head sees it.

The valid starts are found once, vectorised (a cumulative sum over ``next.done``); a batch is then
one ``randint`` and one ``index_select`` per feature, with every column already a contiguous
tensor on the training device.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rwmu_data.dataset import DONE_KEY, Frames, read_frames
from rwmu_data.errors import RwmuError

INDEX_KEYS = ("episode_index", "frame_index", "index")


class WindowError(RwmuError):
    """A window config is invalid, names missing keys or episodes, or no training window fits the data."""


@dataclass(kw_only=True)
class WindowConfig:
    """How training windows are cut and drawn (RWM-U: history M = 32, forecast N = 8)."""

    history: int = 32
    """M: frames the model conditions on."""
    forecast: int = 8
    """N: frames the model predicts autoregressively after the history."""
    batch_size: int = 1024
    """Windows per batch when ``sample`` is called without a batch size."""
    seed: int = 0
    """Seed of the sampler's own generator: the same seed draws the same batches."""
    device: str = "cpu"
    """Torch device the columns are copied to once, and batches are returned on."""
    keys: tuple[str, ...] | None = None
    """Float feature keys to return; None: every float feature of the dataset."""
    failure_fraction: float = 0.0
    """Share of each batch drawn from the windows whose last frame is a failure (when any exist); the rest
    uniformly. Failures are one frame per failed episode: uniform draws show them too rarely to learn."""
    domains: tuple[str, ...] = ()
    """Domain names (e.g. ``("sim", "real")``): each batch then holds ``domain``, the index in this tuple of every
    window's episode ``domain`` (episode metadata), for a world model that reads it. (): no ``domain``."""

    def __post_init__(self):
        self.domains = tuple(self.domains)
        if not (isinstance(self.failure_fraction, (int, float)) and 0.0 <= self.failure_fraction < 1.0):
            raise WindowError(f"`failure_fraction` must be in [0, 1), got {self.failure_fraction!r}")
        for name in ("history", "forecast", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise WindowError(f"`{name}` must be an integer >= 1, got {value!r}")
        try:
            torch.device(self.device)
        except (RuntimeError, TypeError):
            raise WindowError(f"`device` must be a torch device such as 'cpu' or 'cuda:0', "
                             f"got {self.device!r}") from None
        if self.keys is not None:
            self.keys = tuple(self.keys)
            if not self.keys or len(set(self.keys)) != len(self.keys):
                raise WindowError(f"`keys` must be None or distinct feature keys, got {self.keys!r}")
            if set(self.keys) & {DONE_KEY, "start", *INDEX_KEYS}:
                raise WindowError(f"`keys` must name float features only ({DONE_KEY!r} and 'start' are always "
                                 f"returned), got {self.keys!r}")

    @property
    def length(self) -> int:
        """Frames per window, history + forecast."""
        return self.history + self.forecast


def valid_starts(bounds: np.ndarray, done: np.ndarray, length: int) -> np.ndarray:
    """Rows ``s`` where ``[s, s + length)`` lies in one episode with ``done`` False before its last row.

    Args:
        bounds: start and end (exclusive) row of each episode, as ``Frames.episode_bounds()``. Shape: (E, 2).
        done: ``next.done`` of every row. Shape: (num_frames,).
        length: frames per window.

    Returns:
        Valid start rows, ascending. Shape: (num_windows,), int64.
    """
    lengths = bounds[:, 1] - bounds[:, 0]
    episode_end = np.repeat(bounds[:, 1], lengths)  # (num_frames,) end row of each row's episode
    rows = np.arange(len(done), dtype=np.int64)
    fits = rows + length <= episode_end
    # dones in [s, s + length - 1): the window's rows before its last, from a cumulative count.
    cum = np.concatenate([[0], np.cumsum(done, dtype=np.int64)])
    last = np.minimum(rows + length - 1, len(done))
    return rows[fits & (cum[last] - cum[rows] == 0)]


def split_episodes(num_episodes: int, val_fraction: float, seed: int = 0) -> tuple[list[int], list[int]]:
    """Split episode indices ``0 .. num_episodes - 1`` at random into train and validation sets.

    Splitting by episode, not by window, keeps overlapping windows of one episode on one side.

    Args:
        num_episodes: episodes in the dataset.
        val_fraction: share of episodes held out, in [0, 1); at least one episode when above 0.
        seed: seed of the permutation.

    Returns:
        (train_ids, val_ids), each sorted.

    Raises:
        WindowError: the split would leave no training episode.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise WindowError(f"`val_fraction` must be in [0, 1), got {val_fraction!r}")
    num_val = max(1, round(num_episodes * val_fraction)) if val_fraction > 0 else 0
    if num_val >= num_episodes:
        raise WindowError(f"cannot hold out {num_val} of {num_episodes} episodes for validation and keep any "
                          f"for training; lower `val_fraction` ({val_fraction}) or add episodes")
    perm = np.random.default_rng(seed).permutation(num_episodes)
    return sorted(perm[num_val:].tolist()), sorted(perm[:num_val].tolist())


class WindowSampler:
    """Draws (batch, history + forecast, D) training windows uniformly from a dataset's valid windows.

    Every column is converted once to a contiguous tensor on ``config.device`` (float32 features,
    bool ``next.done``); a batch is one ``index_select`` per key with the rows
    ``start[:, None] + arange(history + forecast)``.

    Example::

        train_ids, val_ids = split_episodes(len(frames.episode_bounds()), 0.1)
        train = WindowSampler(frames, WindowConfig(device="cuda"), episodes=train_ids)
        val = train.subset(val_ids)  # shares the tensors
        batch = train.sample()       # batch["observation.state"]: (1024, 40, 45)
    """

    def __init__(self, frames: Frames, config: WindowConfig | None = None, episodes: Sequence[int] | None = None):
        """Build the sampler.

        Args:
            frames: the dataset's columns (``read_frames``).
            config: window lengths, batch size, seed, device and keys.
            episodes: ``episode_index`` values to draw from (e.g. a train split); None: all.

        Raises:
            WindowError: a key is missing, an episode is unknown, or no window fits.
        """
        self.config = config or WindowConfig()
        cfg, cols = self.config, frames.columns
        if len(frames) == 0:
            raise WindowError("the dataset has no frames, so no training window fits; check the dataset path")
        present = [k for k, v in cols.items() if k != DONE_KEY and k not in INDEX_KEYS and v.dtype.kind == "f"]
        keys = list(cfg.keys) if cfg.keys is not None else present
        missing = [k for k in keys if k not in present]
        if missing:
            raise WindowError(f"keys {missing} are not float features of the dataset; it has {present}")
        device = torch.device(cfg.device)
        self.data = {k: torch.from_numpy(np.ascontiguousarray(cols[k], dtype=np.float32)).to(device) for k in keys}
        """Feature key -> (num_frames, D) float32 on the device."""
        self.done = torch.from_numpy(np.ascontiguousarray(cols[DONE_KEY], dtype=bool)).to(device)
        """(num_frames,) bool on the device."""
        self._episode_index = np.asarray(cols["episode_index"], dtype=np.int64)
        self._bounds = frames.episode_bounds()
        self._all_starts = valid_starts(self._bounds, np.asarray(cols[DONE_KEY], dtype=bool), cfg.length)
        self.domain = torch.from_numpy(frame_domains(frames, cfg.domains)).to(device) if cfg.domains else None
        """(num_frames,) int64 index into ``config.domains`` of each frame's episode domain; None without domains."""
        self._offsets = torch.arange(cfg.length, device=device)
        self._select(episodes)

    @classmethod
    def from_dataset(cls, root: str | Path, config: WindowConfig | None = None,
                     episodes: Sequence[int] | None = None) -> WindowSampler:
        """Read a dataset's columns with ``read_frames(root)`` and build a sampler over them."""
        keys = list(config.keys) if config is not None and config.keys is not None else None
        return cls(read_frames(Path(root), keys=keys), config, episodes)

    def subset(self, episodes: Sequence[int] | None) -> WindowSampler:
        """A sampler over other episodes (e.g. the validation split), sharing this one's tensors."""
        other = copy.copy(self)
        other._select(episodes)
        return other

    @property
    def keys(self) -> list[str]:
        """Feature keys each batch holds, besides ``next.done`` and ``start``."""
        return list(self.data)

    @property
    def num_windows(self) -> int:
        """Valid windows in the selected episodes."""
        return len(self.starts)

    def sample(self, batch_size: int | None = None,
               generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Draw windows uniformly (with replacement) among the valid starts; ``failure_fraction`` of them among
        those ending on a failure.

        Args:
            batch_size: windows to draw; None: ``config.batch_size``.
            generator: torch generator on the config's device; None: the sampler's own, seeded by
                ``config.seed``.

        Returns:
            Feature key -> (batch, history + forecast, D) float32; ``next.done`` (batch, history + forecast)
            bool; ``start`` (batch,) int64 row of each window's first frame; with ``config.domains``, ``domain``
            (batch,) int64.
        """
        b = self.config.batch_size if batch_size is None else batch_size
        gen = self._generator if generator is None else generator
        k = round(b * self.config.failure_fraction) if len(self.failure_starts) else 0
        pick = torch.randint(len(self.starts), (b - k,), generator=gen, device=self.starts.device)
        start = self.starts[pick]
        if k:
            fail = torch.randint(len(self.failure_starts), (k,), generator=gen, device=self.starts.device)
            start = torch.cat([start, self.failure_starts[fail]])
        rows = (start[:, None] + self._offsets).reshape(-1)
        out = {k: v.index_select(0, rows).view(b, self.config.length, -1) for k, v in self.data.items()}
        out[DONE_KEY] = self.done.index_select(0, rows).view(b, self.config.length)
        out["start"] = start
        if self.domain is not None:
            out["domain"] = self.domain.index_select(0, start)
        return out

    def _select(self, episodes: Sequence[int] | None) -> None:
        cfg = self.config
        starts = self._all_starts
        present = self._episode_index[self._bounds[:, 0]]
        if episodes is not None:
            wanted = np.asarray(list(episodes), dtype=np.int64)
            unknown = np.setdiff1d(wanted, present)
            if len(unknown):
                raise WindowError(f"episodes {unknown.tolist()} are not in the dataset, whose episode_index runs "
                                  f"{present.min() if len(present) else '-'}..{present.max() if len(present) else '-'}")
            starts = starts[np.isin(self._episode_index[starts], wanted)]
            chosen = np.isin(present, wanted)
        else:
            wanted, chosen = present, np.ones(len(present), dtype=bool)
        if len(starts) == 0:
            lengths = (self._bounds[chosen, 1] - self._bounds[chosen, 0]).tolist()
            shown = ", ".join(map(str, lengths[:10])) + (", ..." if len(lengths) > 10 else "")
            raise WindowError(
                f"no window of {cfg.length} frames (history {cfg.history} + forecast {cfg.forecast}) fits in "
                f"{len(lengths)} episode(s) of lengths [{shown}] (longest {max(lengths, default=0)}), counting "
                f"that a window may hold `{DONE_KEY}` only at its last frame; lower `history`/`forecast` or use "
                f"episodes longer than {cfg.length - 1} frames")
        self.episodes = wanted.tolist()
        """``episode_index`` values the windows are drawn from."""
        self.starts = torch.from_numpy(starts).to(self._offsets.device)
        """Valid window start rows. Shape: (num_windows,), int64."""
        ends_in_failure = self.done[self.starts + cfg.length - 1]
        self.failure_starts = self.starts[ends_in_failure]
        """Starts of the windows whose last frame is a failure. Shape: (num_failure_windows,), int64."""
        self._generator = torch.Generator(device=self._offsets.device).manual_seed(cfg.seed)


def frame_domains(frames: Frames, domains: tuple[str, ...]) -> np.ndarray:
    """Each frame's episode ``domain`` as an index into ``domains``, (num_frames,) int64; a clear error for an
    episode without one."""
    bounds = frames.episode_bounds()
    if len(frames.episodes) != len(bounds):
        raise WindowError(f"the dataset lists {len(frames.episodes)} episodes in its metadata but its frames hold "
                          f"{len(bounds)}; re-ingest it, or train without --domain-input")
    per_episode = np.empty(len(bounds), dtype=np.int64)
    for i, meta in enumerate(frames.episodes):
        name = meta.get("domain")
        if name not in domains:
            raise WindowError(f"episode {meta.get('episode_index', i)} has domain {name!r}, not one of {domains}; "
                              "a domain-conditioned world model needs each episode's `domain` in the dataset's "
                              "rwmu/episodes.jsonl (ingest records it), or train without --domain-input")
        per_episode[i] = domains.index(name)
    return np.repeat(per_episode, bounds[:, 1] - bounds[:, 0])
