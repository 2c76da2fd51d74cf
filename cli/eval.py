"""``rwmu-eval``: evaluate policies on the MuJoCo robots (sim and real dynamics), and world models on datasets."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.common import add_catalog_arg, run_main
from rwmu_rl.behaviour.tasks import TASKS

EPILOG = """examples:
  rwmu-eval policy --task anymal-velocity --domain real --policy rwmu_rl/behaviour/checkpoints/anymal_expert.pt
  rwmu-eval policy --task reach-franka --domain real --policy runs/behaviour/franka_reach/policy_00800.pt
  rwmu-eval world-model --checkpoint runs/wm/best.pt --dataset anymal-real@v1 --noise-std 0.0 0.1
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-eval", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    pol = sub.add_parser("policy", help="score a policy: normalized return, failure rate, tracking error",
                         description="Run one episode per env with the policy's mean action. Normalized return = "
                                     "return / the return of perfect tracking at zero penalty over a full episode. "
                                     "reach-franka also reports the final position and orientation errors.")
    pol.add_argument("--task", choices=list(TASKS),
                     help="robot and task; must match the policy's own (default: the policy's, from its checkpoint)")
    pol.add_argument("--domain", default="sim", choices=["sim", "real"], help="sim: nominal MuJoCo; real: the gap")
    pol.add_argument("--policy", required=True, type=Path, help="policy checkpoint (.pt, weights only)")
    pol.add_argument("--episodes", type=int, default=64)
    pol.add_argument("--seed", type=int, default=1)
    pol.add_argument("--out", type=Path, help="JSON file for the score (default: next to the policy)")
    wm = sub.add_parser("world-model", help="autoregressive error and uncertainty of a world model on a dataset",
                        description="Roll the model out for --horizon steps from --history logged frames on held-out "
                                    "episodes (the checkpoint's validation episodes on its own dataset, else all), "
                                    "feeding back its own predictions. Writes report.json (relative L1 error, "
                                    "epistemic and aleatoric uncertainty per step and feature group, their "
                                    "correlation, contact and termination accuracy, per noise level) and figure.png.")
    wm.add_argument("--checkpoint", required=True, type=Path, help="world-model checkpoint (best.pt or last.pt)")
    wm.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version in the catalog")
    wm.add_argument("--horizon", type=int, default=200, help="predicted steps (default: %(default)s)")
    wm.add_argument("--history", type=int, default=32, help="M, logged history frames (default: %(default)s)")
    wm.add_argument("--episodes", type=int, metavar="K", help="at most K held-out episodes (default: all)")
    wm.add_argument("--starts-per-episode", type=int, default=8, help="rollout starts per episode (default: %(default)s)")
    wm.add_argument("--noise-std", type=float, nargs="+", default=[0.0], metavar="STD",
                    help="Gaussian noise on the history states, normalized units; 0.0 always runs (default: 0.0)")
    wm.add_argument("--seed", type=int, default=0, help="seed of the input noise (default: %(default)s)")
    wm.add_argument("--out", type=Path, help="report folder (default: next to the checkpoint, eval-NAME-vN/)")
    add_catalog_arg(wm)
    return p


def cmd_policy(args) -> None:
    from rwmu_rl.behaviour.evaluate import evaluate_policy, save_score

    score = evaluate_policy(args.policy, args.domain, args.episodes, args.seed, task=args.task)
    print(score.describe())
    out = args.out or args.policy.with_name(f"{args.policy.stem}.{args.domain}.score.json")
    save_score(score, out, str(args.policy))
    print(f"saved {out}")


def cmd_world_model(args) -> None:
    from rwmu_data.catalog import Catalog
    from rwmu_data.dataset import read_frames
    from rwmu_models.checkpoint import load_world_model
    from rwmu_models.evaluate import EvalConfig, evaluate_world_model, held_out_episodes, save_report

    model, ckpt = load_world_model(args.checkpoint)
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    episodes = held_out_episodes(ckpt["lineage"], str(ref), catalog.lineage(ref)["content_hash"])
    config = EvalConfig(history=args.history, horizon=args.horizon, episodes=episodes, max_episodes=args.episodes,
                        starts_per_episode=args.starts_per_episode, noise_std=tuple(args.noise_std), seed=args.seed)
    report = evaluate_world_model(model, read_frames(catalog.path(ref)), catalog.profile(ref), config)
    report.update(checkpoint=str(args.checkpoint), dataset=str(ref))
    which = "the checkpoint's validation episodes" if episodes is not None else "all episodes (not its training data)"
    print(f"{ref}, {which}: {len(report['episodes'])} episode(s), {report['num_starts']} starts, "
          f"{args.history} history + {args.horizon} predicted steps")
    print(format_table(report))
    json_path, png_path = save_report(report, args.out or args.checkpoint.parent / f"eval-{ref.name}-v{ref.version}")
    print(f"saved {json_path}\nsaved {png_path}")


def format_table(report: dict) -> str:
    """Relative L1 at a few steps and the epistemic-error correlation, per group and noise level."""
    steps = sorted({s for s in (1, 50, report["steps"][-1]) if s <= report["steps"][-1]})
    head = f"{'noise':>5}  {'group':<26}" + "".join(f"{f'rel L1 @{s}':>12}" for s in steps) + "   pearson  spearman"
    lines = [head]

    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3f}"

    for res in report["results"]:
        for group, curve in res["rel_l1"].items():
            corr = res["correlation"][group]
            lines.append(f"{res['noise_std']:>5g}  {group:<26}" + "".join(f"{fmt(curve[s - 1]):>12}" for s in steps)
                         + f"{fmt(corr['pearson']):>10}{fmt(corr['spearman']):>10}")
        extra = [f"{name} accuracy {res[key]['overall']:.3f}" for key, name in
                 (("contact_accuracy", "contact"), ("termination_accuracy", "termination")) if res[key]]
        if extra:
            lines.append(f"{'':>5}  " + ", ".join(extra))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_main(lambda: {"policy": cmd_policy, "world-model": cmd_world_model}[args.command](args))


if __name__ == "__main__":
    sys.exit(main())
