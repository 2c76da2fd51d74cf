"""``rwmu-repro``: one command per paper experiment, each step one of our commands, recorded and resumable."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.common import add_catalog_arg, count, finite_float, finite_numbers, run_main
from rwmu_rl.policy_presets import ALGORITHMS
from rwmu_rl.repro.budgets import BUDGETS, TIERS
from rwmu_rl.tasks.registry import TASKS

EPILOG = """examples:
  rwmu-repro table1 --task reach-franka                       smoke budget: one tier, two learners, about a minute
  rwmu-repro table1 --task reach-franka --budget cpu          every tier and learner (results/reach-franka/table1/)
  rwmu-repro fig3 --task anymal-velocity --world-model runs/wm/best.pt --dataset anymal-mix@v1
  rwmu-repro fig4 --task anymal-velocity --budget cpu --lambda 0,0.5,1,2
  rwmu-repro table2 --task anymal-velocity --budget paper

Every step runs one rwmu-data / rwmu-train / rwmu-eval command; OUT/commands.json records each command line, exit
code and wall time, OUT/logs/NN-STEP.log its output. Rerunning the same command resumes: steps done before whose
outputs exist are skipped, and datasets the catalog holds already are reused, never written again.
"""


def _weights(text: str) -> list[float]:
    """argparse type: comma-separated finite numbers >= 0."""
    values = [finite_float(v) for v in text.split(",") if v.strip()]
    if not values or any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers >= 0, got {text!r}")
    return values


def _common(p: argparse.ArgumentParser, experiment: str, task: str = "anymal-velocity") -> None:
    p.add_argument("--task", choices=list(TASKS), default=task, help="robot and task (default: %(default)s)")
    p.add_argument("--budget", choices=list(BUDGETS), default="smoke",
                   help="named budget: smoke (the whole experiment in about a minute on 2 cores: it shows each step "
                        "works, not a result), cpu (the presets of this project's results, 2 cores), paper "
                        "(rwm-u.tex's presets) (default: %(default)s)")
    p.add_argument("--out", type=Path, help=f"experiment folder (default: runs/repro/TASK/{experiment}/ at smoke, "
                                            f"else results/TASK/{experiment}/)")
    add_catalog_arg(p)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-repro", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_catalog_arg(p, top=True)
    sub = p.add_subparsers(dest="command", required=True, metavar="EXPERIMENT")
    smoke = BUDGETS["smoke"]

    t1 = sub.add_parser("table1", help="offline learners per behaviour tier, scored on real (the paper's figure of "
                                       "normalized rewards per dataset type)",
                        description="Per tier: collect on real, train one RWM-U, train each learner (the world model "
                                    "for the *-ppo ones), score each policy on real at every evaluation seed. "
                                    "Writes table1.json (tier x learner: mean and s.e. over seeds, each seed) and "
                                    "table1.png (grouped bars per tier).")
    _common(t1, "table1")
    t1.add_argument("--tiers", nargs="+", choices=TIERS,
                    help=f"behaviour tiers (default: the budget's: {' '.join(smoke.tiers)} at smoke, all four else)")
    t1.add_argument("--learners", nargs="+", choices=list(ALGORITHMS), metavar="ALGO",
                    help=f"`rwmu-train policy --algo` values, of {', '.join(ALGORITHMS)} (default: the budget's: "
                         f"{' '.join(smoke.learners)} at smoke, bc iql cql mbpo-ppo mopo-ppo else)")

    f3 = sub.add_parser("fig3", help="error and epistemic uncertainty over a long autoregressive rollout (Figure 3)",
                        description="Collect the mixed tier on real and train RWM-U (unless given), then "
                                    "`rwmu-eval world-model` from 32 history frames over --horizon steps. Writes "
                                    "fig3.json (error, epistemic, aleatoric per step; their Spearman overall and per "
                                    "rollout) and fig3.png.")
    _common(f3, "fig3")
    f3.add_argument("--world-model", type=Path, metavar="CKPT", help="evaluate this world model (default: train one)")
    f3.add_argument("--dataset", metavar="NAME@vN", help="evaluate (and train) on this dataset (default: collect one)")
    f3.add_argument("--horizon", type=count, help=f"predicted steps (default: the budget's: {smoke.horizon} at smoke, "
                                                f"{BUDGETS['cpu'].horizon} else)")

    f4 = sub.add_parser("fig4", help="the lambda sweep: MOPO-PPO's true return against its penalty (Figure 4)",
                        description="Collect the mixed tier on real and train RWM-U (unless given), then `rwmu-train "
                                    "sweep` over the lambdas, each final policy scored on real. Writes fig4.json and "
                                    "fig4.png (true return vs lambda).")
    _common(f4, "fig4")
    f4.add_argument("--world-model", type=Path, metavar="CKPT", help="train in this RWM-U (default: train one)")
    f4.add_argument("--dataset", metavar="NAME@vN", help="start histories from this dataset (default: collect one)")
    f4.add_argument("--lambda", dest="lambdas", type=_weights, metavar="L1,L2,...",
                    help="penalty weights (default: the budget's: "
                         f"{','.join(f'{v:g}' for v in smoke.lambdas)} at smoke, "
                         f"{','.join(f'{v:g}' for v in BUDGETS['cpu'].lambdas)} else)")

    t2 = sub.add_parser("table2", help="MOPO-PPO on sim:real mixtures, scored on real (the paper's Table 2)",
                        description="Collect sim (mixed tier) and real (expert tier), mix 1M:0, 800k:200k, 600k:400k "
                                    "and 400k:600k scaled to the budget, train RWM-U and MOPO-PPO per mixture, score "
                                    "each and the collecting policy on real at every evaluation seed. Writes "
                                    "table2.json and table2.png.")
    _common(t2, "table2")
    t2.add_argument("--sim-shares", type=_weights, metavar="S1,S2,...",
                    help="sim share of each mixture (default: 1,0.8,0.6,0.4; the first two at smoke)")
    t2.add_argument("--algo", choices=["mopo-ppo", "mbpo-ppo"], default="mopo-ppo",
                    help="learner per mixture (default: %(default)s)")
    return finite_numbers(p)


def _config(args):
    from rwmu_rl.repro import Fig3Config, Fig4Config, Table1Config, Table2Config

    common = {"task": args.task, "budget": args.budget, "out": args.out, "catalog": args.catalog}
    if args.command == "table1":
        return Table1Config(**common, tiers=_tuple(args.tiers), learners=_tuple(args.learners))
    if args.command == "fig3":
        return Fig3Config(**common, world_model=args.world_model, dataset=args.dataset, horizon=args.horizon)
    if args.command == "fig4":
        return Fig4Config(**common, world_model=args.world_model, dataset=args.dataset, lambdas=_tuple(args.lambdas))
    return Table2Config(**common, sim_shares=_tuple(args.sim_shares), algo=args.algo)


def _tuple(values):
    return None if values is None else tuple(values)


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def _cell(cell) -> str:
    if isinstance(cell, str):
        return cell
    return f"{_fmt(cell['mean'])} +- {_fmt(cell['sem'])}"


def print_report(report: dict) -> None:
    """The experiment's result in a few lines."""
    print(f"{report['experiment']} on {report['task']} ({report['budget']} budget): {report['status']}")
    if report.get("note"):
        print(f"  {report['note']}")
    if report["experiment"] == "table1":
        for tier, row in report["table"].items():
            print(f"  {tier:8s} " + "   ".join(f"{algo} {_cell(cell)}" for algo, cell in row.items()))
    elif report["experiment"] == "fig3" and report["status"] == "done":
        rho = report["per_rollout_spearman"]
        print(f"  error {_fmt(report['error'][0])} -> {_fmt(report['error'][-1])}, epistemic "
              f"{_fmt(report['epistemic'][0])} -> {_fmt(report['epistemic'][-1])} over {len(report['steps'])} steps; "
              f"Spearman {_fmt(report['correlation'].get('spearman'))} overall, per rollout {_fmt(rho['mean'])} +- "
              f"{_fmt(rho['sem'])} ({report['num_starts']} rollouts)")
    elif report["experiment"] == "fig4" and report["status"] == "done":
        for row in report["runs"]:
            print(f"  lambda {row['lambda']:<5g} {_fmt(row['normalized_return'])} +- "
                  f"{_fmt(row['normalized_return_std'])}")
    elif report["experiment"] == "table2" and report["status"] == "done":
        for row in report["mixtures"]:
            print(f"  {row['label']:>10s} sim:real  {_cell(row)}")
        print(f"  collecting policy     {_cell(report['collecting_policy'])}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> None:
        import logging

        from rwmu_rl.repro import run_fig3, run_fig4, run_table1, run_table2

        logging.getLogger("rwmu_rl.repro").setLevel(logging.INFO)
        config = _config(args)
        out = config.resolved_out
        print(f"{args.command} on {config.task}, {config.budget} budget -> {out} (commands.json, logs/)", flush=True)
        report = {"table1": run_table1, "fig3": run_fig3, "fig4": run_fig4, "table2": run_table2}[args.command](config)
        print_report(report)
        print(f"wrote {out / (args.command + '.json')}" + (f" and {report['figure']}" if report.get("figure") else ""))

    return run_main(run)


if __name__ == "__main__":
    sys.exit(main())
