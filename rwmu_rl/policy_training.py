"""``rwmu-train policy`` as a library call: one typed config (:mod:`rwmu_rl.policy_config`), one function for every
offline learner.

:func:`train_policy` decides what the command used to decide in the CLI: the learner's budget from its preset, the
default lambda (1 for the penalised learners, 0 otherwise), the imagination env, and the checkpoint metadata
(every policy file names its task, action scale and default pose, whichever learner wrote it)::

    from rwmu_rl.policy_training import PolicyTrainConfig, train_policy

    train_policy(PolicyTrainConfig(algo="mopo-ppo", world_model="runs/wm/best.pt", dataset="anymal-mix@v1"))
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from rwmu_data.counts import fmt_count
from rwmu_rl.errors import ImaginationError
from rwmu_rl.policy_config import SETTING_KEYS, PolicyTrainConfig, default_lambda
from rwmu_rl.policy_presets import learner

if TYPE_CHECKING:
    from rwmu_data.catalog import Catalog, DatasetRef
    from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv

NAMES = {"mopo-ppo": "MOPO-PPO", "mbpo-ppo": "MBPO-PPO", "mopo": "MOPO (SAC)", "mbpo": "MBPO (SAC)"}
"""Imagination learners' names in messages and checkpoints."""


def train_policy(config: PolicyTrainConfig, say: Callable[[str], None] = print) -> Path:
    """Train ``config.algo`` offline and return its ``policy.pt``; ``say`` gets the progress messages.

    Raises:
        ImaginationError (an ``RwmuError``): no CUDA for ``device="cuda"``, no world model for an imagination
            learner, a lambda for an unpenalised learner, or an RWM (B = 1) for a penalised one.
    """
    import torch

    from rwmu_data.catalog import Catalog

    if torch.device(config.device).type == "cuda" and not torch.cuda.is_available():
        raise ImaginationError(f"--device {config.device}: CUDA is not available here; use --device cpu")
    catalog = Catalog(config.catalog)
    ref = catalog.resolve(config.dataset)
    if learner(config.algo) in ("cql", "bc", "iql"):
        return _train_on_dataset(config, catalog, ref, say)
    return _train_in_imagination(config, catalog, ref, say)


def imagination_config(config: PolicyTrainConfig, dataset: str, catalog: str) -> ImaginationConfig:
    """The imagination env's config of an imagination learner's run (``dataset`` a resolved version): the budget's
    envs, the horizon (SAC: its rollout length) and restarts (PPO: every iteration unless given), lambda resolved,
    and a penalty reference or model only where lambda > 0."""
    from rwmu_rl.imagination.env import ImaginationConfig

    lam, kind = config.resolved_lambda(), learner(config.algo)
    num_envs, steps_per_env, _ = config.resolved_budget()
    im, pen, beh = config.imagination, config.penalty, config.behaviour
    restart = 0 if kind == "sac" else (steps_per_env if im.starts.restart_every is None else im.starts.restart_every)
    return ImaginationConfig(
        world_model=str(config.world_model), dataset=dataset, catalog=catalog, num_envs=num_envs,
        history=im.starts.history, max_episode_length=config.sac.rollout_length if kind == "sac" else im.exits.horizon,
        restart_every=restart, penalty_lambda=lam, uncertainty=pen.uncertainty, obs_noise=im.noise.obs,
        domain=im.domain, gravity=im.gravity, warmup=im.starts.warmup, exits=im.exits.rule,
        push_interval=im.pushes.interval, push_speed=im.pushes.speed, obs_noise_form=im.noise.form,
        penalty_reference=pen.reference if lam > 0 else "none", penalty_form=pen.form, history_pool=im.starts.pool,
        only_positive_rewards=pen.only_positive,
        head_mode=im.heads.mode, fall_rule=im.heads.fall_rule, feedback=im.heads.feedback,
        penalty_model=str(pen.model) if pen.model and lam > 0 else None,
        ensemble_with=tuple(str(p) for p in im.heads.ensemble_with),
        behaviour_policy=str(beh.policy) if beh.policy else None, behaviour_weight=beh.weight,
        behaviour_form=beh.form, seed=config.seed, device=config.device)


def _train_in_imagination(config: PolicyTrainConfig, catalog: Catalog, ref: DatasetRef, say) -> Path:
    """mopo-ppo / mbpo-ppo (PPO) and mopo / mbpo (SAC on branched rollouts) on the world model."""
    from rwmu_rl.imagination.env import ImaginationEnv

    if config.world_model is None:
        raise ImaginationError(f"--algo {config.algo} trains in imagination: give --world-model CKPT (only cql, bc "
                               "and iql train without one)")
    lam, kind = config.resolved_lambda(), learner(config.algo)
    if not config.penalised and lam != 0:
        raise ImaginationError(f"--algo {config.algo} has no uncertainty penalty; drop --lambda {lam:g} or use "
                               f"--algo {config.algo.replace('mbpo', 'mopo')}")
    num_envs, steps_per_env, iterations = config.resolved_budget()
    beh = config.behaviour
    imagination = imagination_config(config, str(ref), str(catalog.root))
    horizon = imagination.max_episode_length
    env = ImaginationEnv(imagination)
    if config.penalised and env.ensemble_size < 2:
        raise ImaginationError(f"--algo {config.algo} penalises the ensemble's disagreement, but {config.world_model} "
                               f"is an RWM (B = 1); train RWM-U (--ensemble 5) or use --algo "
                               f"{config.algo.replace('mopo', 'mbpo')}")
    name = NAMES[config.algo]
    out = Path(config.out or Path("runs") / "policy" / f"{ref.name}-v{ref.version}-{config.algo}-lambda{lam:g}")
    shape = (f"{num_envs} branches of {horizon} steps, {iterations} x {steps_per_env} batched steps"
             if kind == "sac" else f"{num_envs} envs x {steps_per_env} steps, {iterations} iterations")
    say(f"{'resuming' if config.resume else 'training'} {name} in imagination ({config.budget.preset} preset, recipe "
        f"{config.recipe}): world model "
        f"{config.world_model} (B = {env.ensemble_size}), histories of {imagination.history} frames from {ref}, "
        f"lambda {lam:g} on {env.uncertainty} uncertainty ("
        + (f"penalty x{imagination.penalty_scale:g} per unit" if env.u_data is None else
           f"{'above' if imagination.penalty_form == 'excess' else 'relative to'} the level {env.u_data:.4g} of "
           f"{imagination.penalty_reference}, x{lam * env.r_max / env.u_data:.4g} per unit") + "), "
        f"{shape} on {config.device}")
    if imagination.ensemble_with:
        say(f"  deep ensemble (departure): heads of {', '.join(imagination.ensemble_with)} join the dynamics model's")
    if imagination.penalty_model:
        say(f"  uncertainty priced by {imagination.penalty_model}'s heads (departure)")
    if imagination.only_positive_rewards:
        say("  each step's total reward clipped at 0, as legged_gym's only_positive_rewards (departure)")
    if imagination.behaviour_policy:
        from rwmu_rl.imagination.config import BEHAVIOUR_KERNEL_WIDTH_SQ

        measure = ("mean squared action distance" if imagination.behaviour_form == "penalty" else
                   f"exp(-mean squared action distance / {BEHAVIOUR_KERNEL_WIDTH_SQ:g}), a bonus,")
        say(f"  behaviour term (departure): {imagination.behaviour_weight:g} x r_max {env.r_max:.4g} x {measure} "
            f"from {imagination.behaviour_policy}")
    say(f"  policies -> {out} (policy.pt, curve.jsonl, config.json, run.json" + (", tb/)" if kind == "ppo" else ")"))
    _write_run(out, config)
    ppo_settings = config.ppo
    if beh.clone_epochs:
        say(f"  behaviour cloning (departure): {beh.clone_epochs} pass(es) over each rollout toward "
            f"{beh.policy}'s mean action after every PPO update (Adam, lr {beh.clone_lr:g})")
    if ppo_settings.task_penalty_ramp:
        say(f"  task penalties x{ppo_settings.task_penalty_start:g} at iteration 0, ramped to 1 over "
            f"{ppo_settings.task_penalty_ramp} iterations (a curriculum: departure)")
    if kind == "sac":
        updates = config.sac.updates_per_step
        _train_sac(config, env, imagination, name, catalog, ref, steps_per_env * iterations,
                   config.preset_budget.updates_per_step if updates is None else updates, out, say)
    else:
        from rwmu_rl.imagination import imagination_ppo, train_in_imagination
        from rwmu_rl.imagination.train import clone_settings

        ppo = imagination_ppo(num_steps_per_env=steps_per_env, init_std=ppo_settings.init_std,
                              obs_normalization=ppo_settings.obs_normalization,
                              **clone_settings(beh.policy, beh.clone_epochs, beh.clone_lr))
        curve = train_in_imagination(imagination, ppo, iterations, out,
                                     save_interval=min(ppo_settings.save_interval, max(iterations, 1)),
                                     resume=config.resume, env=env, init_policy=ppo_settings.init_policy,
                                     task_penalty_start=ppo_settings.task_penalty_start,
                                     task_penalty_ramp=ppo_settings.task_penalty_ramp, recipe=config.recipe)
        if curve:
            c = curve[-1]
            ret = "n/a (no episode ended)" if c["imagined_return"] is None else f"{c['imagined_return']:.3f}"
            say(f"done: {c['iteration']} iterations in {c['wall_s']:.1f} s; last iteration: imagined return {ret}, "
                f"step reward {c['step_reward']:.4g}, penalty {c['penalty']:.4g}, epistemic {c['epistemic']:.4g}")
        else:
            say("done: nothing to train (--iterations already reached)")
    return _scored(out, say)


def _train_sac(config: PolicyTrainConfig, env: ImaginationEnv, imagination: ImaginationConfig, name: str,
               catalog: Catalog, ref: DatasetRef, steps: int, updates_per_step: int, out: Path, say) -> None:
    """MOPO / MBPO: SAC on branched rollouts plus ``real_ratio`` dataset transitions."""
    from rwmu_data.files import write_json
    from rwmu_rl.algorithms import SACConfig, train_branched_sac
    from rwmu_rl.offline import dataset_transitions
    from rwmu_rl.tasks.registry import task_of_profile

    if config.resume:
        print("note: SAC runs do not resume (they are short); starting a new run", file=sys.stderr)
    real, real_ratio = None, config.sac.real_ratio
    if real_ratio > 0:
        real = dataset_transitions(catalog.frames(ref), catalog.profile(ref), imagination.task,
                                   action_scale=imagination.action_scale)
    batch = 1024
    sac = SACConfig(action_scale=2.0, batch_size=batch, real_ratio=real_ratio,
                    updates_per_step=updates_per_step, learning_starts=min(batch, steps * env.num_envs),
                    seed=config.seed)
    meta = {"baseline": name.split()[0], "imagination": asdict(imagination), "rollout_length": env.max_episode_length,
            "task": task_of_profile(env.profile.name), "action_scale": imagination.action_scale,
            "default_pose": env.default_pose.tolist(),
            "lineage": {"world_model": str(Path(config.world_model).resolve()), "dataset": str(ref),
                        "ensemble_size": env.ensemble_size}}
    _, curve = train_branched_sac(env, real, sac, steps, out=out, meta=meta)
    write_json(out / "config.json", {"algorithm": name, **meta, "sac": asdict(sac), "steps": steps})
    last = curve[-1] if curve else {}
    say(f"done: {steps} batched steps x {env.num_envs} branches ({fmt_count(steps * env.num_envs)} model "
        f"transitions, {real_ratio:.0%} of each batch from {fmt_count(0 if real is None else len(real['obs']))} "
        f"real ones); last Q {last.get('q/mean', float('nan')):.4g}, alpha {last.get('alpha', float('nan')):.3g}")


def _train_on_dataset(config: PolicyTrainConfig, catalog: Catalog, ref: DatasetRef, say) -> Path:
    """cql, bc, iql: gradient steps on the dataset's transitions (scored by the task's rewards); no world model."""
    from rwmu_rl.offline import dataset_transitions
    from rwmu_rl.tasks.registry import TASKS, task_of_profile

    profile = catalog.profile(ref)
    task_name = task_of_profile(profile.name)
    info = TASKS[task_name]
    task = info.resolve("task_config")()
    scale = info.action_scale
    default_pose = list(task.default_joint_pos)
    transitions = dataset_transitions(catalog.frames(ref), profile, task, action_scale=scale)
    layout = {"task": task_name, "action_scale": scale, "default_pose": default_pose}
    lineage = {"dataset": str(ref), "content_hash": catalog.lineage(ref)["content_hash"]}
    off = config.offline
    steps = config.preset_budget.gradient_steps if off.gradient_steps is None else off.gradient_steps
    out = Path(config.out or Path("runs") / "policy" / f"{ref.name}-v{ref.version}-{config.algo}")
    n = transitions["obs"].shape[0]
    _write_run(out, config)
    say(f"training {config.algo.upper()} on {ref}: {fmt_count(n)} transitions, "
        f"{int(transitions['terminated'].sum())} terminal; {steps} gradient steps on {config.device}")
    t0 = time.perf_counter()
    if config.algo == "cql":
        from rwmu_rl.algorithms.cql import CQLConfig, train_cql
        from rwmu_rl.algorithms.sac import SACConfig

        cql = CQLConfig(sac=SACConfig(action_scale=2.0, batch_size=off.batch_size, seed=config.seed),
                        cql_alpha=off.cql_alpha)
        curve = train_cql(transitions, cql, steps, out=out, device=config.device,
                          meta={"dataset": str(ref), **layout, "lineage": lineage})
    else:
        from rwmu_rl.algorithms.bc import BCConfig, policy_meta, train_bc
        from rwmu_rl.algorithms.iql import IQLConfig, train_iql
        from rwmu_rl.behaviour.ppo import PPOConfig

        meta = policy_meta(task_name, transitions["obs"].shape[1], transitions["action"].shape[1], scale,
                           default_pose, PPOConfig(), config.algo.upper(), {"lineage": lineage})
        if config.algo == "bc":
            curve = train_bc(transitions, BCConfig(seed=config.seed), steps, meta=meta, out=out, device=config.device)
        else:
            curve = train_iql(transitions, IQLConfig(seed=config.seed, batch_size=off.batch_size), steps,
                              meta=meta, out=out, device=config.device)
    last = curve[-1] if curve else {}
    say(f"done in {time.perf_counter() - t0:.0f} s: " + ", ".join(f"{k} {v:.4g}" for k, v in last.items()
                                                                  if k != "step"))
    return _scored(out, say)


def _write_run(out: Path, config: PolicyTrainConfig) -> None:
    """``out/run.json``: every setting of this run, so that ``rwmu-train policy --config out/run.json`` repeats it."""
    from rwmu_data.files import write_json

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "run.json", config.to_dict())


def _scored(out: Path, say) -> Path:
    policy = out / "policy.pt"
    say(f"  policy {policy}  (score it: rwmu-eval policy --policy {policy} --domain real)")
    return policy


__all__ = ["NAMES", "SETTING_KEYS", "PolicyTrainConfig", "default_lambda", "imagination_config", "train_policy"]
