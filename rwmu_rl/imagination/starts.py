"""The dataset histories imagined episodes start from."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rwmu_data.dataset import DONE_KEY, Frames
from rwmu_models.model import ACTION_KEY, PRIVILEGED_KEY, STATE_KEY
from rwmu_rl.errors import ImaginationError


@dataclass
class StartHistories:
    """Every valid M-frame start history of a dataset, as tensors on the env's device.

    ``starts`` are rows s with [s, s + M) inside one episode and no ``next.done`` in it; with ``episode_start``
    only each episode's first row, so that imagined episodes begin M steps after a robot's reset, as true ones do.
    """

    state: torch.Tensor
    """(num_frames, state_dim) raw states."""
    action: torch.Tensor
    """(num_frames, action_dim) joint targets (rad) applied at each frame."""
    privileged: torch.Tensor | None
    """(num_frames, privileged_dim) contacts (0/1), or None."""
    starts: torch.Tensor
    """(num_histories,) int64 first row of each valid history."""

    @classmethod
    def from_frames(cls, frames: Frames, history: int, device: torch.device | str,
                    episode_start: bool = False) -> StartHistories:
        cols = frames.columns
        for key in (STATE_KEY, ACTION_KEY):
            if key not in cols:
                raise ImaginationError(f"the dataset has no {key!r} feature (it has {sorted(cols)}); imagination "
                                       f"starts from its {STATE_KEY!r} and {ACTION_KEY!r} histories")
        bounds = frames.episode_bounds()
        done = np.asarray(cols[DONE_KEY], dtype=bool)
        rows = np.arange(len(done), dtype=np.int64)
        episode_end = np.repeat(bounds[:, 1], bounds[:, 1] - bounds[:, 0])
        cum = np.concatenate([[0], np.cumsum(done, dtype=np.int64)])
        fits = rows + history <= episode_end
        last = np.minimum(rows + history, len(done))
        valid = fits & (cum[last] - cum[rows] == 0)  # no failure anywhere in [s, s + M)
        if episode_start:
            valid &= rows == np.repeat(bounds[:, 0], bounds[:, 1] - bounds[:, 0])
        starts = rows[valid]
        if len(starts) == 0:
            longest = int((bounds[:, 1] - bounds[:, 0]).max(initial=0))
            raise ImaginationError(f"no history of {history} frames without a failure fits in the dataset's "
                                   f"{len(bounds)} episode(s) (longest {longest} frames); lower `history` or use "
                                   f"longer episodes")

        def tensor(key):
            return torch.from_numpy(np.ascontiguousarray(cols[key], dtype=np.float32)).to(device)

        return cls(state=tensor(STATE_KEY), action=tensor(ACTION_KEY),
                   privileged=tensor(PRIVILEGED_KEY) if PRIVILEGED_KEY in cols else None,
                   starts=torch.from_numpy(starts).to(device))


__all__ = ["StartHistories"]
