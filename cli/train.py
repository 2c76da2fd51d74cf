"""``rwmu-train``: world models (RWM / RWM-U) and policies (MOPO-PPO in imagination)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.common import add_catalog_arg, fmt_count, run_main

EPILOG = """examples:
  rwmu-train world-model --dataset anymal-real@v1                 RWM-U (B = 5), CPU preset
  rwmu-train world-model --dataset anymal-real@v1 --ensemble 1    RWM (no uncertainty)
  rwmu-train world-model --dataset anymal-mix@v2 --preset paper --device cuda
  rwmu-train world-model --dataset anymal-real@v1 --out runs/wm --resume
  rwmu-train behaviour --out runs/behaviour/anymal_sim_dr        the data-collecting policy (online PPO)
  rwmu-train tiers --run runs/behaviour/anymal_sim_dr              pick and ship the random/medium/expert/mixed tiers
  torchrun --standalone --nproc_per_node 4 -m cli.train world-model --dataset anymal-mix@v2 --device cuda
                                                                  data-parallel on 4 GPUs (rwmu_models.distributed)
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-train", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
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
    w.add_argument("--loss", choices=["nll", "mse"], help="state loss (default: nll)")
    w.add_argument("--feedback", choices=["mean", "sample"], help="fed back in the forecast (default: mean)")
    w.add_argument("--precision", choices=["auto", "fp32", "bf16"], help="autocast (default: auto)")
    w.add_argument("--val-every", type=int, help="validate every this many iterations (default: the preset's)")
    w.add_argument("--val-windows", type=int, help="fixed validation windows (default: the preset's)")
    w.add_argument("--seed", type=int, help="seed (default: 0)")
    w.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: %(default)s)")
    w.add_argument("--out", type=Path, help="run folder (default: runs/world-model/NAME-vN-bB-PRESET)")
    w.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_catalog_arg(w)

    pol = sub.add_parser("policy", help="train a policy with MOPO-PPO in imagination on a world model",
                         description="PPO (rsl_rl) in a batched imagination environment on a world model: envs start "
                                     "from M-frame dataset histories, the reward is the task's minus lambda * "
                                     "epistemic uncertainty (times dt, as the rewards). --lambda 0 is MBPO-PPO with "
                                     "RWM-U; an RWM (B = 1) checkpoint gives MBPO-PPO. Writes policy_XXXXX.pt, "
                                     "policy.pt (score it with `rwmu-eval policy`), curve.jsonl, config.json and tb/.")
    pol.add_argument("--world-model", required=True, type=Path, metavar="CKPT",
                     help="world-model checkpoint (best.pt of `rwmu-train world-model`)")
    pol.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version the start histories come from")
    pol.add_argument("--lambda", dest="penalty_lambda", type=float, default=1.0,
                     help="uncertainty penalty weight lambda; 0: MBPO-PPO (default: %(default)s)")
    pol.add_argument("--num-envs", type=int, default=4096, help="imagined envs (default: %(default)s)")
    pol.add_argument("--iterations", type=int, default=2500, help="PPO iterations (default: %(default)s)")
    pol.add_argument("--steps-per-env", type=int, default=100,
                     help="imagined steps per env per iteration (default: %(default)s)")
    pol.add_argument("--history", type=int, default=32, help="M, dataset frames encoded at each reset (default: 32)")
    pol.add_argument("--history-pool", type=int, default=0,
                     help="encode this many start histories once and reset from them (no GRU work per reset); "
                          "0: encode each reset's fresh history (default: %(default)s)")
    pol.add_argument("--horizon", type=int, help="imagined episode length in steps (default: the task's, 1000)")
    pol.add_argument("--algorithm", choices=["ppo", "sac"], default="ppo",
                     help="ppo: MOPO-PPO / MBPO-PPO (default); sac: MOPO / MBPO with SAC for the same number of "
                          "transitions (iterations x steps-per-env batched steps); use fewer envs (e.g. 256)")
    pol.add_argument("--head-mode", choices=["random_per_env", "ensemble_mean"], default="random_per_env",
                     help="one random head per env until reset, or the ensemble mean (default: %(default)s)")
    pol.add_argument("--save-interval", type=int, default=50, help="policy checkpoint every N iterations "
                                                                   "(default: %(default)s)")
    pol.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    pol.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: %(default)s)")
    pol.add_argument("--out", type=Path, help="run folder (default: runs/policy/NAME-vN-lambdaL)")
    pol.add_argument("--resume", action="store_true", help="continue the run in --out from its runner_last.pt")
    add_catalog_arg(pol)

    beh = sub.add_parser("behaviour", help="train the data-collecting policy online with PPO in the MuJoCo sim",
                         description="PPO (rsl_rl) on the batched MuJoCo quadruped under heavy domain randomisation; "
                                     "a policy checkpoint every --save-interval iterations (the tiers' candidates) "
                                     "and curve.jsonl. Long: run it in the background.")
    beh.add_argument("--out", type=Path, default=Path("runs/behaviour/anymal_sim_dr"), help="run folder")
    beh.add_argument("--num-envs", type=int, default=512)
    beh.add_argument("--iterations", type=int, default=1000)
    beh.add_argument("--save-interval", type=int, default=25)
    beh.add_argument("--no-randomize", action="store_true", help="nominal dynamics instead of heavy randomisation")
    beh.add_argument("--seed", type=int, default=0)
    beh.add_argument("--resume", action="store_true", help="continue the run in --out")

    tiers = sub.add_parser("tiers", help="score a behaviour run's checkpoints and pick random/medium/expert/mixed",
                           description="Evaluate every policy_*.pt of a run on sim, choose the tiers (random = "
                                       "initial, expert = final, medium = nearest half the expert's score, mixed = "
                                       "spread over the run), copy them and write tiers.json with their sim and real "
                                       "scores.")
    tiers.add_argument("--run", type=Path, required=True)
    tiers.add_argument("--out", type=Path, default=Path("rwmu_rl/behaviour/checkpoints"))
    tiers.add_argument("--episodes", type=int, default=32)
    tiers.add_argument("--steps", type=int, default=500, help="steps per scoring episode (default: %(default)s)")
    cql = sub.add_parser("cql", help="train the CQL baseline (model-free offline RL) on a dataset version",
                         description="CQL(H) on SAC (Kumar et al. 2020) on the dataset's transitions, scored by the "
                                     "velocity task's rewards; gradient steps only, no environment. Writes "
                                     "policy.pt (score it with `rwmu-eval policy`) and curve.jsonl to --out.")
    cql.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version in the catalog")
    cql.add_argument("--steps", type=int, default=20000, help="gradient steps (default: %(default)s)")
    cql.add_argument("--cql-alpha", type=float, default=5.0, help="conservative weight (default: %(default)s)")
    cql.add_argument("--batch-size", type=int, default=256, help="transitions per step (default: %(default)s)")
    cql.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    cql.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: %(default)s)")
    cql.add_argument("--out", type=Path, help="run folder (default: runs/cql/NAME-vN)")
    add_catalog_arg(cql)
    return p


def cmd_behaviour(args) -> int:
    import logging

    from rwmu_rl.behaviour.ppo import BehaviourConfig, train_behaviour

    logging.getLogger("rwmu_rl").setLevel(logging.INFO)
    config = BehaviourConfig(num_envs=args.num_envs, iterations=args.iterations, save_interval=args.save_interval,
                             randomize=not args.no_randomize, seed=args.seed)
    curve = train_behaviour(config, args.out, resume=args.resume)
    last = curve[-1] if curve else {}
    print(f"behaviour policy in {args.out}: iteration {last.get('iteration')}, mean return {last.get('mean_return')}")
    return 0


def cmd_tiers(args) -> int:
    from rwmu_rl.behaviour.tiers import select_tiers

    command = (f"rwmu-train tiers --run {args.run} --out {args.out} --episodes {args.episodes} "
               f"--steps {args.steps}")
    index = select_tiers(args.run, args.out, episodes=args.episodes, steps=args.steps, command=command)
    for tier, names in index["tiers"].items():
        shown = ", ".join(f"{n} (sim {index['sim_score'][n]:.3f})" for n in names)
        print(f"  {tier:7s} {shown}")
    print("  real: " + ", ".join(f"{n} {v:.3f}" for n, v in index["real_score"].items()))
    print(f"wrote {args.out / 'tiers.json'}")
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
        "forecast": args.forecast, "lr": args.lr, "loss": args.loss, "feedback": args.feedback,
        "precision": args.precision, "val_every": args.val_every, "val_windows": args.val_windows,
        "seed": args.seed}.items() if v is not None}
    config = TrainConfig.preset(args.preset, device=device, **overrides)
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
        catalog.path(ref), {"ensemble_size": args.ensemble}, config, out_dir=out, resume=args.resume,
        lineage={"dataset": str(ref), "content_hash": lin["content_hash"], "profile": lin["profile"]["name"]},
        progress=not args.no_progress)
    m = result.metrics
    say(f"done: {result.iterations} iterations in {result.seconds:.1f} s; final validation loss {m['loss']:.4f} "
        f"(forecast mse {m['mse']:.4g} normalized, rel L1 {m['rel_l1']:.4f})")
    say(f"  best {result.best}")
    say(f"  last {result.last}")
    return 0


def cmd_policy(args) -> int:
    import torch

    from rwmu_data.catalog import Catalog
    from rwmu_rl.imagination import (
        ImaginationConfig,
        ImaginationEnv,
        ImaginationError,
        algorithm_name,
        imagination_ppo,
        train_in_imagination,
    )

    if torch.device(args.device).type == "cuda" and not torch.cuda.is_available():
        raise ImaginationError(f"--device {args.device}: CUDA is not available here; use --device cpu")
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    config = ImaginationConfig(world_model=str(args.world_model), dataset=str(ref),
                               catalog=str(catalog.root), num_envs=args.num_envs, history=args.history,
                               max_episode_length=args.horizon, penalty_lambda=args.penalty_lambda,
                               history_pool=args.history_pool,
                               head_mode=args.head_mode, seed=args.seed, device=args.device)
    ppo = imagination_ppo(num_steps_per_env=args.steps_per_env)
    out = args.out or Path("runs") / "policy" / f"{ref.name}-v{ref.version}-lambda{args.penalty_lambda:g}"
    env = ImaginationEnv(config)
    name = algorithm_name(env) if args.algorithm == "ppo" else algorithm_name(env).replace("PPO", "SAC")
    print(f"{'resuming' if args.resume else 'training'} {name} in imagination: world model "
          f"{args.world_model} (B = {env.ensemble_size}), histories of {config.history} frames from {ref}, "
          f"lambda {config.penalty_lambda:g} (penalty x{config.penalty_scale:g} per unit of uncertainty), "
          f"{config.num_envs} envs x {ppo.num_steps_per_env} steps, {args.iterations} iterations on {args.device}")
    print(f"  policies -> {out} (policy.pt, policy_XXXXX.pt, curve.jsonl, config.json, tb/)")
    if args.algorithm == "sac":
        return _train_sac(args, env, config, ppo.num_steps_per_env, out)
    curve = train_in_imagination(config, ppo, args.iterations, out, save_interval=min(args.save_interval,
                                 max(args.iterations, 1)), resume=args.resume, env=env)
    if curve:
        c = curve[-1]
        ret = "n/a (no episode ended)" if c["imagined_return"] is None else f"{c['imagined_return']:.3f}"
        print(f"done: {c['iteration']} iterations in {c['wall_s']:.1f} s; last iteration: imagined return {ret}, "
              f"step reward {c['step_reward']:.4g}, penalty {c['penalty']:.4g}, epistemic {c['epistemic']:.4g}")
    else:
        print("done: nothing to train (--iterations already reached)")
    print(f"  policy {out / 'policy.pt'}  (score it: rwmu-eval policy --policy {out / 'policy.pt'} --domain sim)")
    return 0


def _train_sac(args, env, config, steps_per_env: int, out: Path) -> int:
    """MOPO (lambda > 0) or MBPO (lambda 0) with SAC in the same imagination env."""
    import json
    from dataclasses import asdict

    from rwmu_rl.algorithms.sac import SACConfig, train_sac

    steps = args.iterations * steps_per_env
    sac = SACConfig(action_scale=2.0, learning_starts=min(10_000, steps * env.num_envs // 4), seed=args.seed)
    curve = train_sac(env, sac, steps, out=out)
    from rwmu_rl.imagination import algorithm_name

    meta = {"algorithm": algorithm_name(env).replace("PPO", "SAC"), "imagination": asdict(config)}
    (out / "run.json").write_text(json.dumps(meta, indent=2, default=str))
    last = curve[-1] if curve else {}
    print(f"done: {steps} batched steps x {env.num_envs} envs with SAC; last mean return {last.get('mean_return')}")
    print(f"  policy {out / 'policy.pt'}  (score it: rwmu-eval policy --policy {out / 'policy.pt'} --domain sim)")
    return 0


def cmd_cql(args) -> int:
    import torch

    from rwmu_data.catalog import Catalog
    from rwmu_data.dataset import read_frames
    from rwmu_rl.algorithms.cql import CQLConfig, train_cql
    from rwmu_rl.algorithms.sac import SACConfig, SACError
    from rwmu_rl.offline import dataset_transitions
    from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

    if torch.device(args.device).type == "cuda" and not torch.cuda.is_available():
        raise SACError(f"--device {args.device}: CUDA is not available here; use --device cpu")
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    profile = catalog.profile(ref)
    task = VelocityTaskConfig.anymal_d() if profile.name == "anymal_d" else VelocityTaskConfig.unitree_g1()
    transitions = dataset_transitions(read_frames(catalog.path(ref)), profile, task)
    config = CQLConfig(sac=SACConfig(action_scale=2.0, batch_size=args.batch_size, seed=args.seed),
                       cql_alpha=args.cql_alpha)
    out = args.out or Path("runs") / "cql" / f"{ref.name}-v{ref.version}"
    n = transitions["obs"].shape[0]
    print(f"training CQL (alpha_cql {args.cql_alpha:g}) on {ref}: {fmt_count(n)} transitions, "
          f"{int(transitions['terminated'].sum())} terminal; {args.steps} gradient steps on {args.device}")
    curve = train_cql(transitions, config, args.steps, out=out, device=args.device, meta={"dataset": str(ref)})
    last = curve[-1] if curve else {}
    print(f"done: critic loss {last.get('loss/critic', float('nan')):.4g}, CQL gap {last.get('cql/gap', float('nan')):.4g}, "
          f"Q {last.get('q/mean', float('nan')):.4g}")
    print(f"  policy {out / 'policy.pt'}  (score it: rwmu-eval policy --policy {out / 'policy.pt'} --domain sim)")
    return 0

def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:  # bare `rwmu-train`: say what exists
        parser.print_usage(sys.stderr)
        print("rwmu-train: choose a command: world-model (RWM / RWM-U), policy (MOPO-PPO / SAC in imagination), "
              "cql (model-free offline baseline), behaviour (online PPO in MuJoCo) or tiers (pick behaviour tiers).",
              file=sys.stderr)
        return 2
    return run_main(lambda: {"world-model": cmd_world_model, "policy": cmd_policy, "behaviour": cmd_behaviour,
                                   "tiers": cmd_tiers, "cql": cmd_cql}[args.command](args))


if __name__ == "__main__":
    sys.exit(main())
