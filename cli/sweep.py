"""``rwmu-train sweep``: MOPO-PPO over a grid of settings (the lambda sweep of rwm-u.tex Figure 4, or any
``run.json`` key), one run per point, scored on MuJoCo (``rwmu_rl.sweep``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.common import add_catalog_arg, count, finite_float, seed
from cli.imagination_args import (
    add_budget_args,
    add_departure_args,
    add_help_args,
    add_imagination_args,
    add_penalty_args,
    add_ppo_args,
    add_recipe_arg,
    mark_recipe_defaults,
    recipe_config,
)
from rwmu_data.catalog import DOMAINS
from rwmu_rl.policy_config import DEFAULTS, PolicyTrainConfig


def lambdas(text: str) -> list[float]:
    """argparse type: comma-separated penalty weights, each a finite number >= 0."""
    values = [finite_float(v) for v in text.split(",") if v.strip()]
    negative = [v for v in values if v < 0]
    if negative:
        raise argparse.ArgumentTypeError(f"every lambda must be >= 0, got {negative[0]:g}")
    return values


def sweep_values(text: str) -> tuple[str, list]:
    """argparse type: ``KEY=V1,V2,...``; each value JSON (a bare word is a string), commas inside [] kept, as in
    ``push_interval=[48,96],[24,48]``."""
    import json

    key, sep, rest = text.partition("=")
    if not sep or not key.strip() or not rest.strip():
        raise argparse.ArgumentTypeError(f"write KEY=V1,V2,..., e.g. obs_noise=0.5,1; got {text!r}")
    parts, depth, cur = [], 0, ""
    for ch in rest:
        depth += {"[": 1, "]": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    values = []
    for part in (p.strip() for p in parts):
        if not part:
            raise argparse.ArgumentTypeError(f"{text!r}: an empty value")
        try:
            values.append(json.loads(part))
        except ValueError:
            values.append(part)
    return key.strip(), values


def add_sweep_parser(sub) -> None:
    """Add ``sweep`` to ``rwmu-train``'s subparsers (``add_subparsers()``'s result): ``rwmu-train policy``'s
    imagination, penalty and PPO settings, applied to every lambda."""
    sw = sub.add_parser("sweep", help="MOPO-PPO over a grid of settings, e.g. the lambda sweep (rwm-u.tex Figure 4), "
                                      "scored on MuJoCo",
                        description="Train one MOPO-PPO policy per point of a grid (--lambda, and any run.json "
                                    "setting with --sweep; several are crossed) on the same world model and "
                                    "dataset, record imagined task reward and epistemic uncertainty per iteration, "
                                    "score each final policy on the true dynamics (--domain), and write sweep.json "
                                    "and sweep.png to --out. Rerunning the same command resumes unfinished runs. "
                                    "Every other option is `rwmu-train policy`'s, for every point.", add_help=False)
    add_help_args(sw)
    sw.add_argument("--lambda", dest="lambdas", metavar="L1,L2,...", type=lambdas,
                    help="penalty weights, e.g. 0,0.2,0.5,1,2,5 (the same as --sweep penalty_lambda=...)")
    sw.add_argument("--sweep", dest="grid", action="append", default=[], type=sweep_values, metavar="KEY=V1,V2",
                    help="one setting by its run.json key or dotted name (--settings lists them) and its values, "
                         "e.g. --sweep imagination.noise.obs=0.5,1 --sweep push_interval=[48,96],[24,48]; repeatable, "
                         "crossed with --lambda and each other (default: none)")
    add_recipe_arg(sw, note=" (its lambda, if it has one, gives way to --lambda)")
    sw.add_argument("--world-model", type=Path, required=True, metavar="CKPT", help="RWM-U checkpoint")
    sw.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version of the start histories")
    sw.add_argument("--seed", type=seed, default=DEFAULTS["seed"], help="seed (default: %(default)s)")
    sw.add_argument("--device", default=DEFAULTS["device"], help="cpu, cuda or cuda:N (default: %(default)s)")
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


def sweep_grid(args) -> dict[str, list]:
    """--lambda and --sweep as one grid: setting -> values (typed as a run.json's), --lambda first."""
    from rwmu_rl.errors import ImaginationError

    grid = {"penalty_lambda": args.lambdas} if args.lambdas is not None else {}
    for key, values in args.grid:
        name = PolicyTrainConfig.field_name(key, f"--sweep {key}")  # a run.json key or its dotted name
        if name in grid:
            raise ImaginationError(f"--sweep {key}: given twice (or with --lambda); give its values once")
        grid[name] = [PolicyTrainConfig.field_values({name: v}, f"--sweep {key}")[name] for v in values]
    if not grid:
        raise ImaginationError("give the values to sweep: --lambda L1,L2,... and/or --sweep KEY=V1,V2,...")
    return grid


def point_config(args, point: dict) -> PolicyTrainConfig:
    """A point's run settings: ``rwmu-train policy``'s config of the options, the point's values on top, validated."""
    return recipe_config(args, exclude=("out",), algo="mopo-ppo", **point)


def cmd_sweep(args) -> int:
    import logging

    from rwmu_rl.sweep import grid_points, sweep

    logging.getLogger("rwmu_rl").setLevel(logging.INFO)
    from rwmu_data.catalog import Catalog

    grid = sweep_grid(args)
    first = point_config(args, grid_points(grid)[0])  # every user error in the settings shows here, before any model
    # one dataset version for every point, even if a newer one appears while the sweep runs
    args.dataset = str(Catalog(first.catalog).resolve(first.dataset))
    first = point_config(args, grid_points(grid)[0])
    num_envs, steps_per_env, iterations = first.resolved_budget()
    shape = " x ".join(f"{k} {', '.join(map(str, v))}" for k, v in grid.items())
    print(f"sweep over {shape} on {first.world_model} / {first.dataset} (recipe {first.recipe}): "
          f"{num_envs} envs x {steps_per_env} steps x {iterations} iterations each, scored on {args.domain} "
          f"({args.episodes} episodes) -> {args.out}")
    report = sweep(grid, lambda point: point_config(args, point), args.out, domain=args.domain,
                   episodes=args.episodes, eval_steps=args.eval_steps)
    print(f"uncertainty {report['uncertainty']}; normalized return on {args.domain}:")
    for run in report["runs"]:
        last = run["curve"][-1] if run["curve"] else {}
        sc = run["score"]
        how = (f"failures {100 * sc['failure_rate']:.0f}%" if "failure_rate" in sc else  # the arm cannot fall
               f"final position error {1000 * sc['final_position_error_m']:.1f} mm")
        print(f"  {run['name']:<12} {sc['normalized_return_mean']:.3f} +- {sc['normalized_return_std']:.3f} "
              f"({how}); last iteration: task reward "
              f"{last.get('task_reward', float('nan')):.4g}, epistemic {last.get('epistemic', float('nan')):.4g}")
    print(f"wrote {args.out / 'sweep.json'} and {args.out / 'sweep.png'}")
    return 0
