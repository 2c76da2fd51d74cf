"""Data collection: behaviour policies drive the batched robot, and each env's run is logged like a robot's.

One MCAP file per env holds consecutive episodes between ``/episode`` markers (``start``, then ``end``
on a time-out or ``failure`` on a termination), with a 1 s pause between episodes as a robot's reset
takes; the logging is :class:`~rwmu_rl.collect.recorder.EpisodeRecorder`'s. The physics runs at 400 Hz for the real-like log (every sensor sample is a real physics state)
and at 200 Hz for sim. Each frame of a log is the state at a control tick; the action answering it is
published a few ms later, as on a robot. The arm's collection (``task="reach-franka"``) is
:mod:`rwmu_rl.collect.reach`; :func:`collect` runs either. Config, report and budget: :mod:`rwmu_rl.collect.config`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from rwmu_data.profile import load_profile
from rwmu_rl.behaviour.ppo import load_policy
from rwmu_rl.collect.config import ActionNoise, CollectConfig, CollectError, CollectReport, StepBudget, act
from rwmu_rl.collect.recorder import EpisodeRecorder
from rwmu_rl.tasks.registry import TASKS

log = logging.getLogger(__name__)


def collect(config: CollectConfig, out: Path, progress: Callable[[int, int], None] | None = None) -> CollectReport:
    """Run the behaviour policies and write one MCAP log per env under ``out``; ``progress(done, total)`` is called
    every 5% of the budget. The same config writes the same logs: the policies sample their actions from torch's
    global generator (rsl_rl takes none), so it is seeded with ``config.seed`` inside a forked RNG state, which
    leaves the caller's untouched."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        if config.task == "reach-franka":
            from rwmu_rl.collect.reach import collect_reach

            return collect_reach(config, out, progress)
        return _collect_velocity(config, out, progress)


def _collect_velocity(config: CollectConfig, out: Path, progress: Callable[[int, int], None] | None) -> CollectReport:
    """:func:`collect` for the legged robots."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    info = TASKS[config.task]
    world = info.resolve("world")(config.domain, num_envs=config.num_envs, randomize=config.randomize,
                                  seed=config.seed, record_substeps=True)
    world.task = world.task.with_failure_rule(config.failure_rule)
    env = info.resolve("env")(world)
    domain = env.robot.config.domain
    policies = [load_policy(p) for p in config.policies]
    for p, path in zip(policies, config.policies):
        if p.meta.get("obs_dim") != info.obs_dim or p.meta.get("action_scale") != env.cfg.action_scale:
            raise CollectError(f"{path}: policy for obs {p.meta.get('obs_dim')} / action scale "
                               f"{p.meta.get('action_scale')}, task {config.task} needs {info.obs_dim} / "
                               f"{env.cfg.action_scale}")
    rng = np.random.default_rng(config.seed)
    which = torch.from_numpy(rng.integers(len(policies), size=config.num_envs))
    profile = load_profile(info.profile)
    nj = info.num_actions
    files = [out / f"{config.domain}_{config.tier}_{i:03d}.mcap" for i in range(config.num_envs)]
    t_start = time.perf_counter()
    recorder = EpisodeRecorder(env, profile=profile, habits=config.log_habits, files=files,
                               env_ids=range(config.num_envs), t0_ns=config.t0_ns, rng=rng, noise_std=domain.noise_std,
                               metadata=("rwmu.collect", config.log_metadata()), trace=config.trace)
    budget = StepBudget(config, progress)
    perturb = ActionNoise(config, nj)

    def next_episode(i: int) -> None:
        """Env ``i`` was reset: draw its next episode's policy and perturbation."""
        which[i] = int(rng.integers(len(policies)))
        perturb.reset(i)

    while not budget.met:
        obs = env.get_observations()["policy"]
        actions = torch.zeros(config.num_envs, nj)
        for k, pol in enumerate(policies):
            m = which == k
            if m.any():
                actions[m] = act(pol, obs[m], config.deterministic)
        actions = perturb(actions)
        recorder.before_step(actions)
        _, reward, dones, _ = env.step(actions)
        recorder.after_step(dones, reward, on_reset=next_episode)
        budget.step(dones)
    recorder.close()
    rep = CollectReport(files=files, transitions=0, episodes=recorder.episodes, failures=recorder.failures,
                        messages=recorder.messages, seconds=0.0, trace=recorder.trace or [[] for _ in files])
    rep.transitions, rep.seconds = budget.counted, time.perf_counter() - t_start
    return rep


__all__ = ["CollectConfig", "CollectError", "CollectReport", "collect"]
