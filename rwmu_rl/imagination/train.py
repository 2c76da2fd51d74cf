"""MOPO-PPO: PPO (rsl_rl) on the imagination environment (rwm-u.tex, "Policy Learning with MOPO-PPO").

The same runner and policy format as the behaviour policies (:mod:`rwmu_rl.behaviour.ppo`), so
``rwmu-eval policy`` scores an imagination policy on the MuJoCo ``sim`` and ``real`` worlds unchanged.
``penalty_lambda = 0`` is MBPO-PPO with RWM-U; an RWM (B = 1) checkpoint has no epistemic signal and
gives MBPO-PPO whatever lambda says. A run's folder::

    OUT/
    ├── config.json          imagination config, PPO config, lineage (world model, dataset version)
    ├── curve.jsonl          one line per PPO iteration: imagined return, reward, penalty, epistemic (and the
    │                        behaviour-cloning distance before and after the phase and its seconds, with
    │                        ``behaviour_clone``)
    ├── policy_00000.pt      the initial policy, then one every save interval (``save_policy`` format)
    ├── policy.pt            the latest policy (same file as the last policy_XXXXX.pt)
    ├── runner_last.pt       rsl_rl's optimizers and model state (the cloning phase's Adam too): what
    │                        ``resume`` continues from
    └── tb/                  rsl_rl's TensorBoard scalars (losses, KL, each reward term, penalty)
"""

from __future__ import annotations

import logging
from dataclasses import asdict
from pathlib import Path

import torch

from rwmu_data.files import write_json
from rwmu_rl.behaviour.policy import PPOConfig
from rwmu_rl.behaviour.runner import run_ppo
from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv, ImaginationError, ImaginationStats
from rwmu_rl.tasks.curriculum import penalty_ramp
from rwmu_rl.tasks.registry import task_of_profile

log = logging.getLogger(__name__)

IMAGINATION_STEPS_PER_ENV = 100
"""Rollout length per PPO iteration in imagination (rwm-u.tex, MOPO-PPO: 100)."""


def imagination_ppo(**overrides) -> PPOConfig:
    """The paper's MOPO-PPO settings: :class:`PPOConfig`'s defaults with 100 steps per env per iteration."""
    return PPOConfig(**{"num_steps_per_env": IMAGINATION_STEPS_PER_ENV, **overrides})


def clone_settings(policy: str | Path | None, epochs: int, lr: float = 1e-3) -> dict:
    """:class:`PPOConfig` fields that make PPO clone ``policy`` for ``epochs`` passes after every update
    (:class:`~rwmu_rl.algorithms.clone_ppo.ClonePPO`); ``epochs`` 0: none, plain PPO."""
    if not epochs:
        return {}
    return {"behaviour_clone": str(policy), "behaviour_clone_epochs": epochs, "behaviour_clone_lr": lr}


def algorithm_name(env: ImaginationEnv) -> str:
    """MOPO-PPO with an ensemble and a penalty, else MBPO-PPO."""
    return "MOPO-PPO" if env.ensemble_size > 1 and env.cfg.penalty_lambda > 0 else "MBPO-PPO"


def train_in_imagination(config: ImaginationConfig, ppo: PPOConfig | None, iterations: int, out: str | Path, *,
                         save_interval: int = 50, resume: bool = False, env: ImaginationEnv | None = None,
                         init_policy: str | Path | None = None, task_penalty_start: float = 1.0,
                         task_penalty_ramp: int = 0, recipe: str | None = None) -> list[dict]:
    """Train a policy with PPO in imagination and write policies, a curve and TensorBoard scalars to ``out``.

    Args:
        config: imagination settings (world model, dataset, lambda, envs, horizon).
        ppo: PPO settings; None: :func:`imagination_ppo` (the paper's, 100 steps per iteration).
        iterations: PPO iterations in total (a resumed run continues up to this count).
        out: run folder (created).
        save_interval: a policy checkpoint every this many iterations.
        resume: continue from ``out/runner_last.pt``.
        env: an already built environment for ``config`` (tests); None: built here.
        init_policy: a policy checkpoint of the same network (e.g. ``rwmu-train policy --algo bc``) to start the
            actor from instead of a random one: a departure from the paper (which starts PPO from scratch), recorded
            in the policy's metadata so that its scores are reported as their own row.
        task_penalty_start: the task's negative-weight reward terms are scaled by this at iteration 0 and ramp
            linearly to 1 over ``task_penalty_ramp`` iterations (:mod:`rwmu_rl.tasks.curriculum`, as ``rwmu-train
            behaviour``'s curriculum; updated at every save interval). 1.0 / 0: none, as the paper. The uncertainty
            penalty is not scaled.
        recipe: the named recipe of the settings (``rwmu-train policy --recipe``), recorded in the metadata.

    Returns:
        The training curve, one record per iteration (see the module docstring).

    Raises:
        ImaginationError: bad budgets, nothing to resume, or a run already in ``out``.
    """

    ppo = ppo or imagination_ppo()
    for name, value, low in (("iterations", iterations, 0), ("save_interval", save_interval, 1),
                             ("task_penalty_ramp", task_penalty_ramp, 0)):
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ImaginationError(f"`{name}` must be an integer >= {low}, got {value!r}")
    if not 0.0 <= task_penalty_start <= 1.0:
        raise ImaginationError(f"`task_penalty_start` must be in [0, 1], got {task_penalty_start!r}")
    if task_penalty_start != 1.0 and task_penalty_ramp == 0:
        raise ImaginationError(f"`task_penalty_start` {task_penalty_start:g} needs a ramp: give `task_penalty_ramp` "
                               "iterations (e.g. 400, the quadruped's behaviour recipe)")
    out = Path(out)
    last = out / "runner_last.pt"
    if resume and not last.is_file():
        raise ImaginationError(f"resume: no {last} to continue from; drop --resume to start a new run there")
    if not resume and last.exists():
        raise ImaginationError(f"{out} already holds a run (runner_last.pt); pass --resume to continue it or "
                               "choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    env = env or ImaginationEnv(config)
    env.stats = ImaginationStats(env.device, bucket_steps=ppo.num_steps_per_env)
    lineage = {"world_model": str(Path(config.world_model).resolve()) if config.world_model else None,
               "world_model_dataset": env.model_lineage.get("dataset"),
               "world_model_content_hash": env.model_lineage.get("content_hash"),
               "dataset": env.dataset_ref, "ensemble_size": env.ensemble_size,
               "ensemble_with": [str(Path(p).resolve()) for p in config.ensemble_with],
               "init_policy": str(init_policy) if init_policy is not None else None}
    meta_base = {"task": task_of_profile(env.profile.name),
                 "obs_dim": env.num_obs, "num_actions": env.num_actions, "action_scale": config.action_scale,
                 "default_pose": env.default_pose.tolist(), "ppo": asdict(ppo), "algorithm": algorithm_name(env),
                 "imagination": config.to_dict(), "lineage": lineage,
                 "task_penalty": {"start": task_penalty_start, "ramp_iterations": task_penalty_ramp},
                 "recipe": recipe}
    write_json(out / "config.json", {k: v for k, v in meta_base.items() if k not in ("default_pose",)}
               | {"iterations": iterations, "save_interval": save_interval})

    def warm_start(runner, resuming: bool) -> None:
        if init_policy is not None and not resuming:
            _warm_start(runner.alg.actor, Path(init_policy), env, ppo)

    def spread_time_outs() -> None:
        if not config.restart_every:
            # Spread the first time-outs over the horizon (Isaac Lab's init_at_random_ep_len, drawn once here:
            # rsl_rl would redraw it at every learn() call), so that resets do not all fall on one step.
            env.episode_length_buf[:] = torch.randint(env.max_episode_length, (env.num_envs,), generator=env._gen,
                                                      device=env.device)

    def before_chunk(iteration: int) -> None:
        env.scorer.tracking.penalty_scale = penalty_ramp(task_penalty_start, task_penalty_ramp, iteration)

    def records(runner, first: int, last: int, wall_s: float) -> list[dict]:
        """One line per iteration, from the imagination's own statistics."""
        done, env.stats.completed = env.stats.completed, []
        scale = env.scorer.tracking.penalty_scale
        cloned = list(getattr(runner.alg, "clone_log", ()))  # ClonePPO's (mse before, after, seconds) per update
        if cloned:
            runner.alg.clone_log.clear()
        return [{"iteration": first + i + 1, "env_steps": (first + i + 1) * ppo.num_steps_per_env * env.num_envs,
                 "imagined_return": st["mean_return"], "mean_length": st["mean_length"], "episodes": st["episodes"],
                 "step_reward": st["mean_step_reward"], "penalty": st["mean_step_penalty"],
                 "epistemic": st["mean_epistemic"], "task_penalty_scale": scale, "wall_s": round(wall_s, 2)}
                | ({"clone_mse_before": cloned[i][0], "clone_mse_after": cloned[i][1], "clone_s": round(cloned[i][2], 3)}
                   if i < len(cloned) else {})
                for i, st in enumerate(done)]

    return run_ppo(env, ppo, out, iterations=iterations, save_interval=save_interval, resume=resume,
                   meta_base=meta_base, records=records, on_runner=warm_start, on_fresh_start=spread_time_outs,
                   before_chunk=before_chunk, keep_latest=True,
                   final_metrics=lambda rec: {"final/imagined_return": rec["imagined_return"],
                                              "final/step_reward": rec["step_reward"], "final/penalty": rec["penalty"]})


def _warm_start(actor: torch.nn.Module, path: Path, env: ImaginationEnv, ppo: PPOConfig) -> None:
    """Load a policy checkpoint's actor weights (observation normalizer included) into the PPO actor."""
    from rwmu_rl.behaviour.policy import read_policy_file

    blob, meta = read_policy_file(path, str(env.device))
    if (meta.get("obs_dim"), meta.get("num_actions")) != (env.num_obs, env.num_actions) or \
            tuple(meta.get("ppo", {}).get("hidden_dims", ())) != tuple(ppo.hidden_dims):
        raise ImaginationError(f"--init-policy {path}: a {meta.get('obs_dim')} -> {meta.get('num_actions')} actor "
                               f"with hidden {meta.get('ppo', {}).get('hidden_dims')}; this run needs {env.num_obs} -> "
                               f"{env.num_actions} with hidden {list(ppo.hidden_dims)}")
    try:
        actor.load_state_dict(blob["actor"])
    except RuntimeError as e:
        raise ImaginationError(f"--init-policy {path}: its weights do not fit the PPO actor ({str(e)[:160]})") \
            from None
    log.info("actor initialised from %s (%s)", path, meta.get("algorithm"))


__all__ = ["IMAGINATION_STEPS_PER_ENV", "algorithm_name", "clone_settings", "imagination_ppo", "train_in_imagination"]
