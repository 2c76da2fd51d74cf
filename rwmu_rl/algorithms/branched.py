"""MOPO and MBPO with SAC: short model rollouts branched from dataset states, mixed with real transitions.

The paper's SAC baselines (rwm-u.tex: MBPO = RWM + SAC, MOPO = RWM-U + SAC) follow MBPO/MOPO (Janner et
al. 2019; Yu et al. 2020): the model is trusted only for a few steps. Here the imagination environment's
horizon is the rollout length k (1-5), so every env restarts from a fresh M-frame dataset history after k
steps, and the horizon is a time-out (bootstrapped), not a failure. Each SAC batch draws ``real_ratio`` of
its transitions from the dataset itself (scored by the same task rewards, no penalty) and the rest from
the model rollouts (penalised by lambda * u for MOPO). Staggered start times keep the branches' resets
spread over the k steps, so every batched step adds a mix of fresh and older branches.
"""

from __future__ import annotations

from pathlib import Path

import torch

from rwmu_rl.algorithms.sac import SAC, SACConfig, train_sac


def train_branched_sac(env, real: dict[str, torch.Tensor] | None, config: SACConfig, steps: int,
                       out: str | Path | None = None, meta: dict | None = None) -> tuple[SAC, list[dict]]:
    """Train SAC on branched rollouts of ``env`` (an ``ImaginationEnv`` whose horizon is the rollout length).

    Args:
        env: the imagination env; ``env.max_episode_length`` is the branch length k.
        real: dataset transitions (:func:`rwmu_rl.offline.dataset_transitions`) for ``config.real_ratio``
            of every batch; None or an empty ratio: model rollouts only.
        config: SAC settings (``real_ratio``, ``updates_per_step``, ...).
        steps: batched env steps; each adds ``env.num_envs`` model transitions.
        out: run folder for ``policy.pt`` and ``curve.jsonl`` (see :func:`train_sac`).
        meta: written into the policy checkpoint (algorithm, world model, dataset, config).

    Returns:
        The agent and its training curve.
    """
    obs = env.get_observations()["policy"]
    sac = SAC(obs.shape[1], env.num_actions, config, env.device)
    if real is not None and config.real_ratio > 0:
        sac.add_real(real)
    k = env.max_episode_length
    env.episode_length_buf[:] = torch.randint(k, (env.num_envs,), generator=env._gen, device=env.device)
    curve = train_sac(env, config, steps, out=out, sac=sac, meta=meta)
    return sac, curve


__all__ = ["train_branched_sac"]
