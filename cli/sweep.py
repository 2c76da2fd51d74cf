"""``rwmu-train sweep``: the lambda sweep (rwm-u.tex Figure 4), one MOPO-PPO run per lambda, scored on MuJoCo."""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.common import add_catalog_arg, count, finite_float, seed
from cli.imagination_args import (
    add_budget_args,
    add_departure_args,
    add_imagination_args,
    add_penalty_args,
    add_ppo_args,
    add_recipe_arg,
    mark_recipe_defaults,
    recipe_config,
)
from rwmu_data.catalog import DOMAINS
from rwmu_rl.policy_training import PolicyTrainConfig


def lambdas(text: str) -> list[float]:
    """argparse type: comma-separated penalty weights, each a finite number >= 0."""
    values = [finite_float(v) for v in text.split(",") if v.strip()]
    negative = [v for v in values if v < 0]
    if negative:
        raise argparse.ArgumentTypeError(f"every lambda must be >= 0, got {negative[0]:g}")
    return values


def add_sweep_parser(sub) -> None:
    """Add ``sweep`` to ``rwmu-train``'s subparsers (``add_subparsers()``'s result): ``rwmu-train policy``'s
    imagination, penalty and PPO settings, applied to every lambda."""
    sw = sub.add_parser("sweep", help="the lambda sweep (rwm-u.tex Figure 4): MOPO-PPO per lambda, scored on MuJoCo",
                        description="Train one MOPO-PPO policy per --lambda value on the same world model and "
                                    "dataset, record imagined task reward and epistemic uncertainty per iteration, "
                                    "score each final policy on the true dynamics (--domain), and write sweep.json "
                                    "and sweep.png to --out. Rerunning the same command resumes unfinished runs. "
                                    "Every other option is `rwmu-train policy`'s, for every lambda.")
    sw.add_argument("--lambda", dest="lambdas", required=True, metavar="L1,L2,...", type=lambdas,
                    help="penalty weights, e.g. 0,0.2,0.5,1,2,5")
    add_recipe_arg(sw, note=" (its lambda, if it has one, gives way to --lambda)")
    sw.add_argument("--world-model", type=Path, required=True, metavar="CKPT", help="RWM-U checkpoint")
    sw.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version of the start histories")
    sw.add_argument("--seed", type=seed, default=PolicyTrainConfig.seed, help="seed (default: %(default)s)")
    sw.add_argument("--device", default=PolicyTrainConfig.device, help="cpu, cuda or cuda:N (default: %(default)s)")
    sw.add_argument("--out", type=Path, default=Path("runs/sweep"), help="sweep folder (default: %(default)s)")
    add_catalog_arg(sw)
    score = sw.add_argument_group("scoring", "each lambda's final policy on MuJoCo")
    score.add_argument("--domain", choices=DOMAINS, default="real",
                       help="true dynamics to score on (default: %(default)s)")
    score.add_argument("--episodes", type=count, default=32, help="scoring episodes per lambda (default: %(default)s)")
    score.add_argument("--eval-steps", type=count, help="steps per scoring episode (default: the task's: 1000 for the "
                                                        "legged robots, 600 for the arm)")
    add_budget_args(sw, sac=False)
    add_imagination_args(sw)
    add_penalty_args(sw, lambda_option=False)
    add_ppo_args(sw)
    add_departure_args(sw)
    mark_recipe_defaults(sw)


def sweep_config(args) -> PolicyTrainConfig:
    """The settings every lambda shares, as ``rwmu-train policy``'s config (its lambda unused), validated."""
    return recipe_config(args, exclude=("out",), algo="mopo-ppo")


def cmd_sweep(args) -> int:
    import logging

    from rwmu_data.catalog import Catalog
    from rwmu_rl.imagination import ImaginationConfig, imagination_ppo
    from rwmu_rl.imagination.sweep import lambda_sweep

    logging.getLogger("rwmu_rl").setLevel(logging.INFO)
    c = sweep_config(args)  # every user error in the settings shows here, before any model loads
    budget = c.budget
    catalog = Catalog(c.catalog)
    ref = catalog.resolve(c.dataset)
    from rwmu_rl.imagination.train import clone_settings

    steps_per_env = budget.steps_per_env if c.steps_per_env is None else c.steps_per_env  # 0 is refused
    ppo = imagination_ppo(num_steps_per_env=steps_per_env, init_std=c.init_std, obs_normalization=c.obs_normalization,
                          **clone_settings(c.behaviour_policy, c.behaviour_clone_epochs, c.behaviour_clone_lr))
    config = ImaginationConfig(world_model=str(c.world_model), dataset=str(ref), catalog=str(catalog.root),
                               num_envs=budget.num_envs if c.num_envs is None else c.num_envs,
                               history=c.history, history_pool=c.history_pool, max_episode_length=c.horizon,
                               restart_every=steps_per_env if c.restart_every is None else c.restart_every,
                               obs_noise=c.obs_noise, obs_noise_form=c.obs_noise_form, uncertainty=c.uncertainty,
                               seed=c.seed, domain=c.imagine_domain, gravity=c.gravity, warmup=c.warmup,
                               exits=c.exits, push_interval=c.push_interval, push_speed=c.push_speed,
                               penalty_reference=c.penalty_reference, penalty_form=c.penalty_form,
                               head_mode=c.head_mode, fall_rule=c.fall_rule, feedback=c.feedback,
                               penalty_model=str(c.penalty_model) if c.penalty_model else None,
                               ensemble_with=tuple(str(p) for p in c.ensemble_with),
                               behaviour_policy=str(c.behaviour_policy) if c.behaviour_policy else None,
                               behaviour_weight=c.behaviour_weight, behaviour_form=c.behaviour_form, device=c.device)
    iterations = c.iterations if c.iterations is not None else budget.iterations
    print(f"lambda sweep {', '.join(f'{v:g}' for v in args.lambdas)} on {c.world_model} / {ref} (recipe "
          f"{c.recipe}): {config.num_envs} envs x {ppo.num_steps_per_env} steps x {iterations} iterations each, "
          f"scored on {args.domain} ({args.episodes} episodes) -> {args.out}")
    report = lambda_sweep(args.lambdas, config, ppo, iterations, args.out, domain=args.domain,
                          episodes=args.episodes, eval_steps=args.eval_steps, save_interval=c.save_interval,
                          init_policy=c.init_policy, task_penalty_start=c.task_penalty_start,
                          task_penalty_ramp=c.task_penalty_ramp)
    print(f"uncertainty {report['uncertainty']}; normalized return on {args.domain}:")
    for run in report["runs"]:
        last = run["curve"][-1] if run["curve"] else {}
        sc = run["score"]
        how = (f"failures {100 * sc['failure_rate']:.0f}%" if "failure_rate" in sc else  # the arm cannot fall
               f"final position error {1000 * sc['final_position_error_m']:.1f} mm")
        print(f"  lambda {run['lambda']:<5g} {sc['normalized_return_mean']:.3f} +- {sc['normalized_return_std']:.3f} "
              f"({how}); last iteration: task reward "
              f"{last.get('task_reward', float('nan')):.4g}, epistemic {last.get('epistemic', float('nan')):.4g}")
    print(f"wrote {args.out / 'sweep.json'} and {args.out / 'sweep.png'}")
    return 0
