"""``rwmu-train``: world models (RWM / RWM-U) and policies (MOPO-PPO in imagination)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.common import add_catalog_arg, count, finite_numbers, run_main, seed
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
from cli.sweep import add_sweep_parser, cmd_sweep
from rwmu_data.counts import fmt_count
from rwmu_rl.policy_config import DEFAULTS, PolicyTrainConfig
from rwmu_rl.policy_presets import ALGORITHMS
from rwmu_rl.tasks.registry import TASKS

EPILOG = """examples:
  rwmu-train world-model --dataset anymal-real@v1                 RWM-U (B = 5), CPU preset
  rwmu-train world-model --dataset anymal-real@v1 --ensemble 1    RWM (no uncertainty)
  rwmu-train world-model --dataset anymal-mix@v2 --preset paper --device cuda
  rwmu-train world-model --dataset anymal-real@v1 --out runs/wm --resume
  rwmu-train world-model --dataset anymal-mix@v1 --domain-input   one model of both worlds, imagined as real
  rwmu-train policy --world-model runs/wm/best.pt --dataset anymal-real@v1     MOPO-PPO, lambda 1, cpu preset
  rwmu-train policy --algo mbpo-ppo --world-model runs/wm/best.pt --dataset anymal-real@v1
  rwmu-train policy --algo mopo --world-model runs/wm/best.pt --dataset anymal-real@v1   SAC, 5-step branches
  rwmu-train policy --algo cql --dataset anymal-real@v1                           model-free offline baseline
  rwmu-train sweep --lambda 0,0.2,0.5,1,2,5 --world-model runs/wm/best.pt --dataset anymal-real@v1
  rwmu-train sweep --lambda 0,1 --sweep obs_noise=0.5,1 --world-model runs/wm/best.pt --dataset anymal-real@v1
  rwmu-train behaviour --out runs/behaviour/anymal_sim_dr        the data-collecting policy (online PPO)
  rwmu-train behaviour --task reach-franka                        the arm's (runs/behaviour/franka_reach)
  rwmu-train tiers --run runs/behaviour/anymal_sim_dr              pick and ship the random/medium/expert/mixed tiers
  rwmu-train walker-tiers                                         the G1's tiers from its walking controller
  torchrun --standalone --nproc_per_node 4 -m cli.train world-model --dataset anymal-mix@v2 --device cuda
                                                                  data-parallel on 4 GPUs (rwmu_models.distributed)
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-train", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_catalog_arg(p, top=True)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    w = sub.add_parser("world-model", help="train an RWM / RWM-U world model on a dataset version",
                       description="Autoregressive training (M history + N forecast frames) of a shared-GRU world "
                                   "model with B bootstrap heads. Writes best.pt, last.pt, run.json and TensorBoard "
                                   "scalars (tb/) to --out; --resume continues from last.pt exactly.")
    w.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version in the catalog")
    w.add_argument("--ensemble", type=int, default=5, help="heads B: 5 is RWM-U, 1 is RWM (default: %(default)s)")
    w.add_argument("--preset", choices=["cpu", "paper"], default="cpu",
                   help="training preset: cpu (batch 256, lr 1e-3 cosine, 5000 it.) or paper (batch 1024, "
                        "lr 1e-4, 2500 it.) (default: %(default)s)")
    w.add_argument("--iterations", type=int, help="optimizer steps (default: the preset's)")
    w.add_argument("--batch-size", type=int, help="windows per step (default: the preset's)")
    w.add_argument("--history", type=int, help="M, history frames (default: 32)")
    w.add_argument("--forecast", type=int, help="N, forecast frames (default: 8)")
    w.add_argument("--lr", type=float, help="learning rate (default: the preset's)")
    w.add_argument("--loss", choices=["nll", "mse"], help="state loss: mse of the fed-back sample (the authors'; best "
                                                          "measured here) or Gaussian nll (default: mse)")
    w.add_argument("--nll-beta", type=float, help="beta-NLL (Seitzer et al. 2022): each NLL term times sg(sigma^(2 "
                                                  "beta)); 0 plain NLL, 1 MSE-like; with --loss nll (default: 0.0)")
    w.add_argument("--feedback", choices=["mean", "sample"], help="fed back in the forecast (default: sample)")
    w.add_argument("--failure-windows", type=float, help="share of each batch drawn from windows that end on a failure, "
                                                         "so that the model sees falls often enough (default: 0.05)")
    w.add_argument("--normalizer", choices=["data", "authors"],
                   help="state normaliser: data (each dimension's std over the training episodes) or authors (their "
                        "fixed stds by state group, tight on attitude: gravity 0.02, roll and pitch rate 0.3; "
                        "anymal_d only) (default: data)")
    w.add_argument("--precision", choices=["auto", "fp32", "bf16"], help="autocast (default: auto)")
    w.add_argument("--val-every", type=int, help="validate every this many iterations (default: the preset's)")
    w.add_argument("--val-windows", type=int, help="fixed validation windows (default: the preset's)")
    w.add_argument("--checkpoint-every", type=count, default=50, metavar="N",
                   help="write last.pt every N iterations (and at the end): a killed run resumes from there with "
                        "--resume (default: %(default)s)")
    w.add_argument("--seed", type=seed, help="seed (default: 0)")
    w.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: %(default)s)")
    w.add_argument("--out", type=Path, help="run folder (default: runs/world-model/NAME-vN-bB-PRESET)")
    w.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    w.add_argument("--init", type=Path, metavar="CKPT",
                   help="start from this world model's weights and normalisation (same model options), with a fresh "
                        "optimizer and schedule: fine-tuning, e.g. with a longer --forecast (default: random weights)")
    w.add_argument("--domain-input", action="store_true",
                   help="tell the GRU each episode's domain (sim or real, from the dataset's episode metadata) as a "
                        "one-hot input, so that imagination can run as real (--imagine-domain); with --init from a "
                        "model without it, its weights on the domain start at zero. A departure from the paper "
                        "(default: off)")
    w.add_argument("--aux-trunk", action="store_true",
                   help="give the contact and termination head a GRU trunk of its own, trained teacher-forced on the "
                        "logged frames, as the authors' code does (experiment 007); off: it reads the state trunk's "
                        "features along each forecast (default: off)")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_catalog_arg(w)

    pol = sub.add_parser("policy", help="train a policy offline: MOPO-PPO (the paper's), MBPO-PPO, MOPO, MBPO or CQL",
                         description="Train a velocity-tracking policy without touching the robot. --algo:\n" +
                                     "\n".join(f"  {k:9s} {v}" for k, v in ALGORITHMS.items()) +
                                     "\nThe PPO learners run rsl_rl in a batched imagination env on the world model: "
                                     "envs start from M-frame dataset histories, the reward is the task's minus lambda "
                                     "* epistemic uncertainty (times dt, as the rewards). The SAC learners branch "
                                     "--rollout-length steps from dataset histories. Writes policy.pt (score it with "
                                     "`rwmu-eval policy`), curve.jsonl, config.json and tb/ to --out.",
                         formatter_class=argparse.RawDescriptionHelpFormatter, add_help=False)
    add_help_args(pol)
    add_recipe_arg(pol)
    pol.add_argument("--algo", choices=list(ALGORITHMS), default=DEFAULTS["algo"],
                     help="learner (default: %(default)s)")
    pol.add_argument("--world-model", type=Path, metavar="CKPT",
                     help="world-model checkpoint (best.pt of `rwmu-train world-model`); all but cql, bc and iql need it")
    pol.add_argument("--dataset", required=True, metavar="NAME@vN",
                     help="dataset version: start histories, real transitions (SAC) or the training data (cql)")
    pol.add_argument("--seed", type=seed, default=DEFAULTS["seed"], help="seed (default: %(default)s)")
    pol.add_argument("--device", default=DEFAULTS["device"], help="cpu, cuda or cuda:N (default: %(default)s)")
    pol.add_argument("--out", type=Path, help="run folder (default: runs/policy/NAME-vN-ALGO-lambdaL)")
    pol.add_argument("--resume", action="store_true", help="PPO: continue the run in --out from its runner_last.pt")
    add_catalog_arg(pol)
    add_budget_args(pol)
    add_imagination_args(pol)
    add_penalty_args(pol)
    add_ppo_args(pol)
    add_departure_args(pol)
    sac = pol.add_argument_group("SAC in imagination (mopo, mbpo)")
    sac.add_argument("--rollout-length", type=int, default=DEFAULTS["rollout_length"],
                     help="steps of each branch before it restarts from the dataset (default: %(default)s)")
    sac.add_argument("--real-ratio", type=float, default=DEFAULTS["real_ratio"],
                     help="share of each SAC batch from the dataset's transitions (default: %(default)s)")
    sac.add_argument("--updates-per-step", type=int, help="SAC updates per batched step (default: the preset's)")
    offline = pol.add_argument_group("dataset learners (cql, bc, iql)")
    offline.add_argument("--gradient-steps", "--steps", dest="gradient_steps", type=int,
                         help="gradient steps (default: the preset's; cpu: cql 20000, bc 10000, iql 30000)")
    offline.add_argument("--cql-alpha", type=float, default=DEFAULTS["cql_alpha"],
                         help="cql: conservative weight (default: %(default)s)")
    offline.add_argument("--batch-size", type=int, default=DEFAULTS["batch_size"],
                         help="cql / iql: transitions per step (default: %(default)s)")
    mark_recipe_defaults(pol)

    add_sweep_parser(sub)

    beh = sub.add_parser("behaviour", help="train the data-collecting policy online with PPO in the MuJoCo sim",
                         description="PPO (rsl_rl) on the batched MuJoCo robot of --task (velocity tracking for the "
                                     "quadruped or the G1-like humanoid, reach for the 7-DoF arm) with the task's "
                                     "measured recipe (see --help of each option), under heavy domain randomisation; a policy "
                                     "checkpoint every --save-interval iterations (the tiers' candidates) and "
                                     "curve.jsonl. Long: run it in the background.")
    beh.add_argument("--task", default="anymal-velocity", choices=list(TASKS),
                     help="robot and task (default: %(default)s)")
    beh.add_argument("--out", type=Path, help="run folder (default: runs/behaviour/anymal_sim_dr, "
                                              "runs/behaviour/franka_reach or runs/behaviour/g1_velocity)")
    beh.add_argument("--num-envs", type=int, help="envs (default: the task's recipe: 1024 quadruped, 512 arm, 256 G1)")
    beh.add_argument("--iterations", type=int, help="PPO iterations (default: the task's recipe: 400, 800, 600)")
    beh.add_argument("--save-interval", type=int, default=25,
                     help="policy checkpoint every N iterations, the tiers' candidates (default: %(default)s)")
    beh.add_argument("--no-randomize", action="store_true", help="nominal dynamics instead of heavy randomisation")
    beh.add_argument("--seed", type=seed, default=0)
    beh.add_argument("--penalty-start", type=float,
                     help="scale of the penalty terms at iteration 0, ramped to 1 (default: the task's recipe: 0.1 "
                          "for the legged robots, 1.0 = no curriculum for the arm)")
    beh.add_argument("--penalty-ramp", type=int, help="iterations of the penalty ramp (default: 400 quadruped, 600 G1)")
    beh.add_argument("--init-std", type=float, help="initial action noise std (default: the task's recipe: 1.0 "
                                                    "quadruped and arm, 0.3 G1)")
    beh.add_argument("--steps-per-env", type=int, help="PPO rollout steps per env per iteration (default: the task's "
                                                        "recipe: 24, as Isaac Lab; MOPO-PPO in imagination uses 100)")
    beh.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N: the env's tensors and PPO (MuJoCo "
                                                    "steps on the CPU either way) (default: %(default)s)")
    beh.add_argument("--resume", action="store_true", help="continue the run in --out")
    beh.add_argument("--log-history", type=Path, metavar="DIR",
                     help="also log the training rollouts of the first --log-envs envs as robot logs (MCAP, as "
                          "`rwmu-data collect` writes them, clean states), one file per env per --save-interval, "
                          "tier `history` for `rwmu-data ingest mcap DIR/*.mcap --profile P --domain sim` (legged robots; "
                          "an empty DIR unless --resume)")
    beh.add_argument("--log-envs", type=count, default=8, metavar="K",
                     help="--log-history: how many envs to log (default: %(default)s)")
    beh.add_argument("--log-every", type=count, default=1, metavar="N",
                     help="--log-history: log every N-th iteration (default: %(default)s: all); with N > 1 each "
                          "logged iteration is a file of --steps-per-env frames per env (24 by default, under "
                          "ingest's 50-frame minimum: raise --steps-per-env or ingest with --min-frames)")

    tiers = sub.add_parser("tiers", help="score a behaviour run's checkpoints and pick random/medium/expert/mixed",
                           description="Evaluate every policy_*.pt of a run on sim, choose the tiers (random = "
                                       "initial, expert = final, medium = nearest half the expert's score, mixed = "
                                       "spread over the run), copy them and write tiers.json with their sim and real "
                                       "scores.")
    tiers.add_argument("--run", type=Path, required=True, help="a `rwmu-train behaviour` run folder")
    tiers.add_argument("--out", type=Path,
                       help="folder for the tiers' checkpoints and tiers.json, for `rwmu-data collect --tiers-from "
                            "OUT`; --out rwmu_rl/behaviour/checkpoints[/TASK] replaces the shipped tiers "
                            "(default: runs/tiers/RUN_NAME)")
    tiers.add_argument("--episodes", type=count, default=32, help="scoring episodes per checkpoint (default: %(default)s)")
    tiers.add_argument("--eval-steps", "--steps", dest="eval_steps", type=count, default=500,
                       help="steps per scoring episode, as `sweep --eval-steps` (default: %(default)s)")
    walker = sub.add_parser("walker-tiers", help="write the G1's random/medium/expert/mixed tiers from its walking "
                                                 "controller",
                            description="Save the humanoid walking controller (expert) and its degradations (medium: "
                                        "slower and noisier; random: noisy standing) as policy checkpoints, score "
                                        "each on sim and real and write tiers.json (rwmu_rl.behaviour.walker_tiers).")
    walker.add_argument("--out", type=Path, default=Path("runs/tiers/g1-walker"),
                        help="folder for the tiers' checkpoints and tiers.json, for `rwmu-data collect --task "
                             "g1-velocity --tiers-from OUT`; --out rwmu_rl/behaviour/checkpoints/g1-velocity replaces "
                             "the shipped tiers (default: %(default)s)")
    walker.add_argument("--episodes", type=count, default=32, help="scoring episodes per tier and domain "
                                                                    "(default: %(default)s)")
    walker.add_argument("--eval-steps", dest="eval_steps", type=count, default=1000,
                        help="steps per scoring episode (default: %(default)s, the task's 20 s)")
    return finite_numbers(p)


def cmd_walker_tiers(args) -> int:
    from rwmu_rl.behaviour.walker_tiers import make_walker_tiers

    command = f"rwmu-train walker-tiers --out {args.out} --episodes {args.episodes} --eval-steps {args.eval_steps}"
    index = make_walker_tiers(args.out, episodes=args.episodes, steps=args.eval_steps, command=command)
    for domain in ("sim", "real"):
        for name, score in index["tracking"][domain].items():
            print(f"  {domain:4s} {name:18s} return {score['normalized_return_mean']:.3f}, falls "
                  f"{100 * score['failure_rate']:.1f}%, tracking error {score['lin_vel_error_mps']:.3f} m/s")
    print(f"wrote {args.out / 'tiers.json'}")
    return 0


def cmd_behaviour(args) -> int:
    import dataclasses
    import logging

    import torch

    from rwmu_rl.behaviour.ppo import BehaviourConfig, PolicyError, train_behaviour

    if torch.device(args.device).type == "cuda" and not torch.cuda.is_available():
        raise PolicyError(f"--device {args.device}: CUDA is not available here; use --device cpu")
    logging.getLogger("rwmu_rl").setLevel(logging.INFO)
    config = BehaviourConfig.for_task(args.task, num_envs=args.num_envs, iterations=args.iterations,
                                      save_interval=args.save_interval, randomize=False if args.no_randomize else None,
                                      seed=args.seed, penalty_start=args.penalty_start,
                                      penalty_ramp_iterations=args.penalty_ramp, device=args.device)
    ppo = {k: v for k, v in (("init_std", args.init_std), ("num_steps_per_env", args.steps_per_env)) if v is not None}
    if ppo:
        config.ppo = dataclasses.replace(config.resolved_ppo, **ppo)
    out = args.out or Path(TASKS[args.task].default_out)
    history = None
    if args.log_history is not None:
        from rwmu_rl.collect.history import HistoryConfig

        history = HistoryConfig(out=args.log_history, num_envs=args.log_envs, every=args.log_every)
    curve = train_behaviour(config, out, resume=args.resume, history=history)
    last = curve[-1] if curve else {}
    print(f"behaviour policy in {out}: iteration {last.get('iteration')}, mean return {last.get('mean_return')}")
    if history is not None:
        print(f"training history in {history.out}: {len(list(Path(history.out).glob('*.mcap')))} MCAP logs")
    return 0


def cmd_tiers(args) -> int:
    from rwmu_rl.behaviour.tiers import select_tiers

    args.out = args.out or Path("runs") / "tiers" / Path(args.run).resolve().name
    command = (f"rwmu-train tiers --run {args.run} --out {args.out} --episodes {args.episodes} "
               f"--eval-steps {args.eval_steps}")
    index = select_tiers(args.run, args.out, episodes=args.episodes, steps=args.eval_steps, command=command)
    for tier, names in index["tiers"].items():
        shown = ", ".join(f"{n} (sim {index['sim_score'][n]:.3f})" for n in names)
        print(f"  {tier:7s} {shown}")
    print("  real: " + ", ".join(f"{n} {v:.3f}" for n, v in index["real_score"].items()))
    print(f"wrote {args.out / 'tiers.json'}; collect from them with `rwmu-data collect --tiers-from {args.out}`")
    return 0


def cmd_world_model(args) -> int:
    import torch

    from rwmu_models import distributed
    from rwmu_models.errors import ModelError

    if torch.device(args.device).type == "cuda" and not torch.cuda.is_available():
        raise ModelError(f"--device {args.device}: CUDA is not available here; use --device cpu")
    # One process, or one of `torchrun --nproc_per_node W` (data-parallel, see rwmu_models.distributed).
    with distributed.process_group(args.device) as device:
        say = print if distributed.is_main() else _quiet
        return _world_model(args, device, distributed.world_size(), say)


def _quiet(*_args, **_kwargs) -> None:
    """``print`` for torchrun's ranks > 0: rank 0 speaks for the run."""


def _world_model(args, device: str, world: int, say) -> int:
    from rwmu_data.catalog import Catalog
    from rwmu_models.config import TrainConfig
    from rwmu_models.train import train_world_model

    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    lin = catalog.lineage(ref)
    overrides = {k: v for k, v in {
        "iterations": args.iterations, "batch_size": args.batch_size, "history": args.history,
        "forecast": args.forecast, "lr": args.lr, "loss": args.loss, "nll_beta": args.nll_beta, "feedback": args.feedback,
        "failure_windows": args.failure_windows, "normalizer": args.normalizer, "precision": args.precision, "val_every": args.val_every, "val_windows": args.val_windows,
        "checkpoint_every": args.checkpoint_every,
        "seed": args.seed}.items() if v is not None}
    config = TrainConfig.preset(args.preset, device=device, **overrides)
    robot = (lin.get("profile") or {}).get("name")
    if config.normalizer == "authors" and robot != "anymal_d":
        from rwmu_models.errors import ModelError

        raise ModelError(f"--normalizer authors: the authors' fixed stds are for the anymal_d layout, {ref} is "
                         f"{robot!r}; use --normalizer data")
    config.val_every = min(config.val_every, config.iterations)
    config.checkpoint_every = min(config.checkpoint_every, config.iterations)
    out = args.out or Path("runs") / "world-model" / f"{ref.name}-v{ref.version}-b{args.ensemble}-{args.preset}"
    kind = "RWM-U" if args.ensemble > 1 else "RWM"
    say(f"{'resuming' if args.resume else 'training'} {kind} (B = {args.ensemble}) on {ref} "
        f"({fmt_count(lin['frames'])} frames, {lin['episodes']} episodes): {config.iterations} iterations of "
        f"{config.batch_size} windows (M {config.history} + N {config.forecast}), {config.resolved_precision()} "
        f"on {config.device}" + (f" x {world} processes ({config.batch_size // world} windows each)" if world > 1
                                 else ""))
    say(f"  checkpoints -> {out} (best.pt, last.pt, run.json, tb/)")
    result = train_world_model(
        catalog.checked_path(ref), {"ensemble_size": args.ensemble, "aux_trunk": args.aux_trunk,
                                    "domains": ("sim", "real") if args.domain_input else ()},
        config, out_dir=out, resume=args.resume,
        lineage={"dataset": str(ref), "content_hash": lin["content_hash"], "profile": lin["profile"]["name"]},
        progress=not args.no_progress, init=args.init)
    m = result.metrics
    say(f"done: {result.iterations} iterations in {result.seconds:.1f} s; final validation loss {m['loss']:.4f} "
        f"(forecast mse {m['mse']:.4g} normalized, rel L1 {m['rel_l1']:.4f})")
    say(f"  best {result.best}")
    say(f"  last {result.last}")
    return 0


def policy_config(args) -> PolicyTrainConfig:
    """The ``policy`` command's config: the recipe's settings under the options given."""
    return recipe_config(args)


def cmd_policy(args) -> int:
    from rwmu_rl.policy_training import train_policy

    train_policy(policy_config(args))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:  # bare `rwmu-train`: say what exists
        parser.print_usage(sys.stderr)
        print("rwmu-train: choose a command: world-model (RWM / RWM-U), policy (MOPO-PPO, MBPO-PPO, MOPO, MBPO, "
              "CQL), sweep (lambda sweep), behaviour (online PPO in MuJoCo), tiers (pick behaviour tiers) or "
              "walker-tiers (the G1 walking controller's tiers).",
              file=sys.stderr)
        return 2
    return run_main(lambda: {"world-model": cmd_world_model, "policy": cmd_policy, "behaviour": cmd_behaviour,
                                   "tiers": cmd_tiers, "walker-tiers": cmd_walker_tiers, "sweep": cmd_sweep}[args.command](args))


if __name__ == "__main__":
    sys.exit(main())
