"""A PPO training history as robot logs: :class:`HistoryLogger`, a ``VecEnv`` wrapper around the training env.

The authors' world model trains on the rollouts of a PPO run from scratch, under randomisation, on clean states
(``../shared/REFERENCE.md``, "The authors' offline recipe", Data). ``rwmu-train behaviour --log-history DIR`` wraps
its training env in a :class:`HistoryLogger`: rsl_rl steps the wrapper, and the first ``num_envs`` envs of every
``every``-th iteration are logged by :class:`~rwmu_rl.collect.recorder.EpisodeRecorder`, exactly as ``rwmu-data
collect`` logs its envs (topics, per-substep sensor streams, episode markers) with a simulator's habits
(``LogHabits.clean()``) and without the domain's sensor noise: the states the physics reached. ``rwmu-data ingest
mcap DIR/*.mcap --profile PROFILE --domain sim`` reads them; their episodes get the tier ``history``. ::

    DIR/
    ├── sim_history_it00000_env000.mcap   env 0 from iteration 0 to the end of its save interval's chunk
    ├── sim_history_it00000_env001.mcap
    ├── sim_history_it00025_env000.mcap   the next chunk (rwmu-train behaviour --save-interval 25)
    └── ...

A file holds one block of consecutive logged iterations of one env: with ``every`` 1 a whole chunk of
``save_interval`` iterations (24 steps each by default, so 600 frames), with ``every`` > 1 one iteration (24
frames, under ingest's 50-frame minimum: raise ``--steps-per-env`` or ``--min-frames``). An episode still running
at a block's end ends there as a time-out (``end``) and the next block starts it again (``start``), so it never
ends in a ``next.done`` it did not reach. Rollouts of iteration ``k`` are acted by the policy after ``k`` updates:
``policy_0000k.pt`` where ``k`` is a save point. Each file's ``rwmu.history`` metadata record names its task,
tier, iterations, training seed, randomisation and env id. A file is written under a temporary name and renamed
when its block is complete, at the end of its chunk, before the chunk's checkpoint: a resumed run redoes the
blocks its checkpoint does not hold and replaces their files.
"""

from __future__ import annotations

import logging
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rwmu_data.dataset import MIN_EPISODE_FRAMES
from rwmu_data.files import remove_stale_temporaries
from rwmu_data.profile import load_profile
from rwmu_rl.collect.config import NS
from rwmu_rl.collect.habits import LogHabits
from rwmu_rl.collect.recorder import EpisodeRecorder
from rwmu_rl.errors import CollectError
from rwmu_rl.tasks.registry import TASKS

log = logging.getLogger(__name__)

HISTORY_TIER = "history"
"""The tier of a training history's episodes: the paper's "Mixed" data."""
HISTORY_RECORD = "rwmu.history"
"""The name of a history log's metadata record (ingest reads its ``tier``)."""


@dataclass(kw_only=True)
class HistoryConfig:
    """Which rollouts of a PPO run to log, and where."""

    out: str
    """Folder of the history's MCAP files (created)."""
    num_envs: int = 8
    """Log the first this many training envs."""
    every: int = 1
    """Log every this many-th PPO iteration: 0, N, 2N, ..."""
    t0_ns: int = 1_700_000_000 * NS
    """Log time of the first frame; each env's log time then runs on through the run (resets pause 1 s)."""

    def __post_init__(self) -> None:
        for name in ("num_envs", "every"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise CollectError(f"history `{name}` must be an integer >= 1, got {value!r}")
        self.out = str(self.out)

    def files(self, iteration: int, env_ids: list[int]) -> list[Path]:
        """The files of the block starting at ``iteration``, one per env id."""
        return [Path(self.out) / f"sim_history_it{iteration:05d}_env{i:03d}.mcap" for i in env_ids]


class HistoryLogger:
    """rsl_rl's ``VecEnv`` around a training env, logging its first envs' rollouts as robot logs.

    Everything but :meth:`step` is the wrapped env's (attributes are read from it, ``episode_length_buf`` written
    to it); :meth:`step` steps it unchanged and logs around it, so a run with the logger trains as one without it
    (the log draws no torch random numbers). The caller names each chunk of ``learn`` with :meth:`begin_chunk` and
    :meth:`end_chunk`, since rsl_rl tells an env nothing of its iterations.

    Args:
        env: a :class:`~rwmu_rl.envs.velocity_env.VelocityEnv` whose robot records substeps.
        config: which envs and iterations, and where.
        task: the env's task (``TASKS`` name), for the profile and the metadata.
        seed: the training seed, recorded.
        randomize: the training's domain randomisation, recorded.
        steps_per_iteration: rsl_rl's ``num_steps_per_env``.

    Raises:
        CollectError: the task is not a legged velocity task, the env does not record substeps, or it has fewer
            envs than ``config.num_envs``.
    """

    def __init__(self, env, config: HistoryConfig, *, task: str, seed: int, randomize: object,
                 steps_per_iteration: int):
        if TASKS[task].kind != "velocity":
            raise CollectError(f"--log-history logs the legged velocity tasks "
                               f"({', '.join(n for n, s in TASKS.items() if s.kind == 'velocity')}), not {task!r}")
        if not getattr(env.robot.config, "record_substeps", False):
            raise CollectError("the history's env must record substeps: build it with record_substeps=True")
        if config.num_envs > env.num_envs:
            raise CollectError(f"--log-envs {config.num_envs} exceeds the training's {env.num_envs} envs; log at "
                               f"most {env.num_envs}")
        if config.every > 1 and steps_per_iteration < MIN_EPISODE_FRAMES:
            log.warning("--log-every %d logs %d frames per env per logged iteration, under ingest's %d-frame minimum "
                        "episode: raise --steps-per-env, or ingest with a lower --min-frames", config.every,
                        steps_per_iteration, MIN_EPISODE_FRAMES)
        self.env, self.config = env, config
        self.task, self.steps_per_iteration = task, steps_per_iteration
        self.profile = load_profile(TASKS[task].profile)
        self.env_ids = list(range(config.num_envs))
        self._meta = {"task": task, "tier": HISTORY_TIER, "domain": "sim", "seed": str(seed),
                      "randomize": str(randomize), "training_envs": str(env.num_envs),
                      "steps_per_iteration": str(steps_per_iteration),
                      "failure_rule": str(getattr(env.task, "failure_rule", ""))}
        self._rng = np.random.default_rng(seed)  # the clean habits draw nothing; kept for any other habits
        self._t_ns = [config.t0_ns] * len(self.env_ids)
        self._chunk = (0, None)  # (first iteration, last iteration or None: open-ended)
        self._steps = 0  # steps since the chunk began
        self._rec: EpisodeRecorder | None = None
        self._block: tuple[int, int | None] = (0, None)
        self._temps: list[Path] = []
        self.written: list[Path] = []
        """The files completed so far."""
        Path(config.out).mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(config.out)

    def __getattr__(self, name: str):
        if name == "env":  # not set yet (a copy being built): no recursion
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:  # rsl_rl's init_at_random_ep_len sets it
        self.env.episode_length_buf = value

    @property
    def iteration(self) -> int:
        """The PPO iteration the next step belongs to."""
        return self._chunk[0] + self._steps // self.steps_per_iteration

    def get_observations(self):
        return self.env.get_observations()

    def begin_chunk(self, first: int, last: int | None = None) -> None:
        """rsl_rl's ``learn`` is about to run iterations ``first`` to ``last`` (None: open-ended)."""
        self.end_chunk()
        self._chunk, self._steps = (first, last), 0

    def end_chunk(self) -> None:
        """The chunk's iterations are done: complete the block being logged."""
        if self._rec is not None:
            self._finish()

    def step(self, actions: torch.Tensor):
        """``env.step(actions)``, logged when the step's iteration is one to log. Shape: (num_envs, num_actions)."""
        it = self.iteration
        last = self._block[1]
        if self._rec is not None and last is not None and it > last:
            self._finish()
        if self._rec is None and it % self.config.every == 0:
            self._open(it, self._chunk[1] if self.config.every == 1 else it)
        if self._rec is not None:
            self._rec.before_step(actions)
        out = self.env.step(actions)
        if self._rec is not None:
            self._rec.after_step(out[2])
        self._steps += 1
        return out

    def close(self) -> None:
        """Drop the block being logged, if any (a run stopped inside a chunk redoes it when resumed)."""
        if self._rec is not None:
            self._rec.close()
            for tmp in self._temps:
                tmp.unlink(missing_ok=True)
            self._rec, self._temps = None, []

    def _open(self, first: int, last: int | None) -> None:
        self._block = (first, last)
        final = self.config.files(first, self.env_ids)
        self._temps = [f.with_name(f".{f.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}") for f in final]
        meta = self._meta | {"iteration": str(first), "last_iteration": "" if last is None else str(last)}
        self._rec = EpisodeRecorder(self.env, profile=self.profile, habits=LogHabits.clean(), files=self._temps,
                                    env_ids=self.env_ids, t0_ns=self._t_ns, rng=self._rng, noise_std={},
                                    metadata=(HISTORY_RECORD, meta))

    def _finish(self) -> None:
        rec, first = self._rec, self._block[0]
        rec.close()
        self._t_ns = rec.t_ns
        for tmp, final in zip(self._temps, self.config.files(first, self.env_ids)):
            os.replace(tmp, final)
            self.written.append(final)
        log.info("history: iterations %d-%d of envs 0-%d in %s (%d episodes)", first, self.iteration - 1,
                 len(self.env_ids) - 1, self.config.out, rec.episodes)
        self._rec, self._temps = None, []


__all__ = ["HISTORY_RECORD", "HISTORY_TIER", "HistoryConfig", "HistoryLogger"]
