"""``next.reward`` for a dataset version: the task's reward of every logged step, for offline-RL users.

A new version (never an edit of the old one) whose frames are the parent's plus ``next.reward`` (T, 1): at frame t
the reward of the step from t to t + 1 (:func:`~rwmu_rl.offline.transitions.dataset_transitions`, the rewards our
own learners and ``export transitions`` see), 0 on an episode's last frame, which has no next frame. The task, its
reward weights and dt go into the lineage, so a reader never guesses how the numbers were made.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from rwmu_data.catalog import Catalog, DatasetRef
from rwmu_data.dataset import REWARD_KEY
from rwmu_data.errors import RwmuError
from rwmu_rl.offline.export import scoring_task
from rwmu_rl.offline.transitions import dataset_transitions
from rwmu_rl.tasks.registry import TASKS


def frame_rewards(catalog: Catalog, dataset: str) -> tuple[np.ndarray, dict]:
    """Per-frame rewards (N,) of ``dataset`` in row order, and the task settings that made them.

    Raises:
        RwmuError: the dataset's robot has no velocity task to score it with.
    """
    ref = catalog.resolve(dataset)
    profile = catalog.profile(ref)
    name, task = scoring_task(str(ref), profile.name)
    info = TASKS[name]
    frames = catalog.frames(ref)
    reward = dataset_transitions(frames, profile, task, action_scale=info.action_scale)["reward"].numpy()
    per_frame = np.zeros(len(frames), dtype=np.float32)
    bounds = frames.episode_bounds()
    pair_rows = np.concatenate([np.arange(lo, hi - 1) for lo, hi in bounds] or [np.zeros(0, np.int64)])
    per_frame[pair_rows.astype(np.int64)] = reward
    settings = {"task": name, "reward_weights": asdict(task.weights), "dt_s": task.dt_s,
                "scale_rewards_by_dt": task.scale_rewards_by_dt, "action_scale": info.action_scale,
                "definition": f"{REWARD_KEY} at frame t: the task's reward of the step t -> t + 1; 0 on an "
                              "episode's last frame"}
    return per_frame, settings


def add_rewards(catalog: Catalog, dataset: str, name: str | None = None) -> tuple[DatasetRef, dict]:
    """Write ``dataset``'s frames plus ``next.reward`` as a new version of ``name`` (default: the same name).

    Raises:
        RwmuError: the dataset already has rewards, or its robot has no velocity task.
    """
    ref = catalog.resolve(dataset)
    frames = catalog.frames(ref)
    if REWARD_KEY in frames.columns:
        raise RwmuError(f"{ref} already has {REWARD_KEY!r} (lineage: {catalog.lineage(ref).get('kind')}); "
                        "use it as it is")
    rewards, settings = frame_rewards(catalog, str(ref))
    bounds = frames.episode_bounds()

    def episodes():
        for i, (lo, hi) in enumerate(bounds):
            ep = frames.episode(i)
            ep.data[REWARD_KEY] = rewards[lo:hi, None]
            yield ep

    lineage = {"kind": "reward",
               "parents": [{"dataset": str(ref), "content_hash": catalog.lineage(ref)["content_hash"]}],
               "parameters": settings, "seed": None}
    return catalog.create(name or ref.name, catalog.profile(ref), episodes(), lineage), settings


__all__ = ["add_rewards", "frame_rewards"]
