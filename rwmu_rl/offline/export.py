"""A dataset version as flat offline-RL transitions for learners of other libraries (d3rlpy, CORL, ...).

``rwmu-data export transitions NAME@vN --out FILE.npz|FILE.parquet``. Columns, one row per in-episode pair of
consecutive frames (:func:`~rwmu_rl.offline.transitions.dataset_transitions`, the rewards our own learners see):

- ``observations`` / ``next_observations`` (T, obs_dim): the policy observation of the task's env
- ``actions`` (T, J): raw policy units, joint targets = default pose + action_scale * action (ANYmal D: 0.5 rad per
  unit; logged actions span about -5..5, ~1% beyond the +-2 our SAC and CQL squash to)
- ``rewards`` (T,): the task's reward of the step, every term scaled by dt (ANYmal D: 0.02 s; a walking expert
  earns ~0.02 per step, perfect tracking 0.03)
- ``terminals`` (T,): the next frame is a failure; ``timeouts`` (T,): the episode ends here without one
- ``episode_index`` (T,): the dataset episode of the pair

The units, the task, its reward weights and the dataset's content hash go into the metadata (``meta`` in npz,
the schema metadata in parquet) so a user never guesses them.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from rwmu_data.catalog import Catalog
from rwmu_data.errors import RwmuError
from rwmu_data.files import atomic_write
from rwmu_rl.offline.transitions import dataset_transitions
from rwmu_rl.tasks.registry import TASKS, task_of_profile
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig


def scoring_task(dataset: str, robot: str) -> tuple[str, VelocityTaskConfig]:
    """The registry's velocity task for a dataset's robot profile, whose rewards score its steps.

    Raises:
        RwmuError: the robot has no velocity task (the arm's reach has no offline rewards yet).
    """
    velocity = {info.profile for info in TASKS.values() if info.kind == "velocity"}
    if robot not in velocity:
        raise RwmuError(f"{dataset}: rewards are scored by a velocity task; profile {robot!r} has none "
                        f"(supported: {', '.join(sorted(velocity))})")
    name = task_of_profile(robot)
    return name, TASKS[name].resolve("task_config")()


def transitions_table(catalog: Catalog, dataset: str) -> tuple[dict[str, np.ndarray], dict]:
    """The columns of the module docstring and their metadata, for one dataset version.

    Raises:
        RwmuError: the dataset's robot has no velocity task to score its rewards with.
    """
    ref = catalog.resolve(dataset)
    profile = catalog.profile(ref)
    task_name, task = scoring_task(str(ref), profile.name)
    scale = TASKS[task_name].action_scale
    frames = catalog.frames(ref)
    tr = dataset_transitions(frames, profile, task, action_scale=scale)
    bounds = frames.episode_bounds()
    episode = np.repeat(np.arange(len(bounds)), np.maximum(bounds[:, 1] - bounds[:, 0] - 1, 0))
    cols = {"observations": tr["obs"].numpy(), "actions": tr["action"].numpy(), "rewards": tr["reward"].numpy(),
            "next_observations": tr["next_obs"].numpy(), "terminals": tr["terminated"].numpy(),
            "timeouts": tr["truncated"].numpy(), "episode_index": episode.astype(np.int64)}
    lin = catalog.lineage(ref)
    meta = {"dataset": str(ref), "content_hash": lin["content_hash"], "task": task_name,
            "transitions": len(episode), "episodes": len(bounds),
            "action_units": f"raw policy units: joint targets = default pose + {scale} * action (rad)",
            "action_scale": scale, "default_joint_pos": list(task.default_joint_pos),
            "reward_units": f"task reward per step, every term scaled by dt = {task.dt_s} s"
                            if task.scale_rewards_by_dt else "task reward per step",
            "reward_weights": asdict(task.weights), "dt_s": task.dt_s}
    return cols, meta


def export_transitions(catalog: Catalog, dataset: str, out: Path) -> dict:
    """Write the transitions of ``dataset`` to ``out`` (``.npz`` or ``.parquet``, atomically); returns the metadata.

    Raises:
        RwmuError: another suffix, an existing file, or a dataset without a velocity task.
    """
    out = Path(out)
    if out.suffix not in (".npz", ".parquet"):
        raise RwmuError(f"{out}: write .npz (numpy) or .parquet (pyarrow, pandas, datasets); got {out.suffix!r}")
    if out.exists():
        raise RwmuError(f"{out} exists; choose a new --out (exports never overwrite)")
    cols, meta = transitions_table(catalog, dataset)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".npz":
        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, **cols, meta=np.array(json.dumps(meta)))
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        def column(v: np.ndarray):
            if v.ndim == 1:
                return pa.array(v)
            return pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), v.shape[1])

        table = pa.table({k: column(v) for k, v in cols.items()}).replace_schema_metadata({"rwmu": json.dumps(meta)})

        def write(tmp):
            pq.write_table(table, tmp)
    atomic_write(out, write)
    return meta
