"""Where a MOPO-PPO iteration in imagination spends its time, at the authors' shape (8192 envs x 24 steps).

The real training loop (``train_in_imagination``: rsl_rl's runner, our imagination env) on the paper's RWM-U with
random weights and zeroed output layers (``bench_imagination.quiet_model``: a trained model's FLOPs, no falls), with
timers on each stage:

- ``world model``: ``WorldModel.step`` inside the env step;
- ``warm-up``: ``WorldModel.warmup``, the GRU over each restarted env's M - 1 history frames (the paper's starts;
  the authors' cold starts skip it);
- ``terms + resets``: the rest of the env step (rewards, penalty, exits, restarts, observations);
- ``policy act``: rsl_rl's ``PPO.act`` (actor and critic forward, sampling) and ``process_env_step``;
- ``returns``: GAE; ``PPO update``: ``PPO.update`` (5 epochs x 4 minibatches by default).

FLOPs per stage come from ``torch.utils.flop_counter.FlopCounterMode`` (model step, actor + critic forward; the
update as 3x the forward of its samples per epoch), and the matmul peak from a 2048^3 matmul timed in the same run,
so each stage's share of the peak is a ratio measured on one machine at one time. The projection to the authors'
500 iterations (98M imagined steps) is the measured iteration time x 500.

    PYTHONPATH=. python bench/bench_ppo_imagination.py [--envs 8192] [--steps 24] [--iterations 3] [--threads 2]
        [--recipe paper|authors]

``--recipe paper``: every env restarted each iteration from a 32-frame warmed-up start; ``authors``: their cold
one-frame starts, episodes to 256 steps, pushes and uniform observation noise (``rwmu-train policy --recipe
authors``).

Prints a table and writes bench/out/bench_ppo_imagination.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_imagination import HORIZON, M, histories, quiet_model
from rsl_rl.algorithms import PPO

from rwmu_data.profile import load_profile
from rwmu_rl.imagination import imagination_ppo, train_in_imagination
from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv

SECONDS: dict[str, float] = defaultdict(float)


def timed(name: str, fn):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            SECONDS[name] += time.perf_counter() - t
    return wrapper


def matmul_peak(dtype: torch.dtype, n: int = 2048, repeats: int = 5) -> float:
    """FLOP/s of an n x n x n matmul, best of ``repeats``."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best


def flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=8192)
    ap.add_argument("--steps", type=int, default=24, help="imagined steps per env per iteration")
    ap.add_argument("--iterations", type=int, default=3, help="timed iterations (after one untimed)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--recipe", choices=["paper", "authors"], default="authors",
                    help="the imagination's starts and episodes (default: %(default)s, the 98M-step budget's)")
    ap.add_argument("--bf16-peak", action="store_true",
                    help="also time the bf16 matmul peak (minutes on CPUs without native bf16)")
    ap.add_argument("--out", help="JSON report (default: bench/out/bench_ppo_imagination-RECIPE.json)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    h, cols = histories()
    model = quiet_model(cols)
    paper = {"max_episode_length": HORIZON, "restart_every": args.steps}
    authors = {"max_episode_length": 256, "restart_every": 0, "warmup": "cold", "push_interval": (48, 96),
               "push_speed": 0.5, "obs_noise_form": "uniform", "uncertainty": "bstd-sum"}
    recipe = paper if args.recipe == "paper" else authors
    env = ImaginationEnv(ImaginationConfig(world_model="", dataset="bench", num_envs=args.envs, history=M, **recipe),
                         model=model, histories=h, profile=load_profile("anymal_d"))
    ppo = imagination_ppo(num_steps_per_env=args.steps)

    # FLOPs per imagined env-step (world model) and per sample (actor + critic forward).
    with torch.inference_mode():
        s, a = torch.randn(args.envs, 45), torch.randn(args.envs, 12)
        hidden = model.warmup(torch.randn(args.envs, M - 1, 45), torch.randn(args.envs, M - 1, 12))
        head = torch.randint(model.config.ensemble_size, (args.envs,))
        model_flops = flops(lambda: model.step(s, a, hidden, head)) / args.envs

    env.step = timed("env step", env.step)
    model.step = timed("world model", model.step)
    model.warmup = timed("warm-up", model.warmup)
    for name in ("act", "process_env_step", "compute_returns", "update"):
        setattr(PPO, name, timed(name, getattr(PPO, name)))
    peak32 = matmul_peak(torch.float32)
    peak16 = matmul_peak(torch.bfloat16, n=1024) if args.bf16_peak else None
    with tempfile.TemporaryDirectory() as tmp:
        train_in_imagination(env.cfg, ppo, 1, Path(tmp) / "warm", env=env, save_interval=1)
        SECONDS.clear()
        t = time.perf_counter()
        train_in_imagination(env.cfg, ppo, args.iterations, Path(tmp) / "timed", env=env,
                             save_interval=args.iterations)
        wall = (time.perf_counter() - t) / args.iterations
        from rwmu_rl.behaviour.ppo import load_policy

        actor = load_policy(Path(tmp) / "timed" / "policy.pt")
    obs = torch.randn(args.envs, env.num_obs)
    actor_flops = flops(lambda: actor(obs)) / args.envs  # the critic is the same MLP shape (rsl_rl: 128-128-128)
    per_iter = {k: v / args.iterations for k, v in SECONDS.items()}
    samples = args.envs * args.steps
    stages = {
        "world model": (per_iter["world model"], model_flops * samples),
        "warm-up": (per_iter.get("warm-up", 0.0), None),
        "terms + resets": (per_iter["env step"] - per_iter["world model"] - per_iter.get("warm-up", 0.0), None),
        "policy act": (per_iter["act"] + per_iter["process_env_step"], 2 * actor_flops * samples),
        "returns (GAE)": (per_iter["compute_returns"], None),
        "PPO update": (per_iter["update"], 3 * 2 * actor_flops * samples * ppo.num_learning_epochs),
    }
    accounted = sum(t for t, _ in stages.values())
    stages["runner, logging, saving"] = (wall - accounted, None)
    rows = {}
    print(f"{args.recipe} recipe: {args.envs} envs x {args.steps} steps = {samples:,} imagined steps per iteration, "
          f"{args.threads} threads; "
          f"matmul peak {peak32 / 1e9:.0f} GFLOP/s fp32" + (f", {peak16 / 1e9:.0f} bf16" if peak16 else ""))
    print(f"{'stage':<26}{'s / iteration':>14}{'share':>8}{'steps/s':>12}{'GFLOP/s':>10}{'of fp32 peak':>14}")
    for name, (sec, fl) in stages.items():
        rate = samples / sec if sec > 0 else None
        gflops = fl / sec / 1e9 if fl and sec > 0 else None
        rows[name] = {"seconds_per_iteration": sec, "share": sec / wall, "steps_per_s": rate,
                      "gflop_per_s": gflops, "share_of_fp32_peak": None if gflops is None else gflops * 1e9 / peak32}
        print(f"{name:<26}{sec:>14.3f}{100 * sec / wall:>7.1f}%{(rate or 0) / 1e3:>11.1f}k"
              + (f"{gflops:>10.1f}{100 * gflops * 1e9 / peak32:>13.1f}%" if gflops else ""))
    print(f"{'iteration':<26}{wall:>14.3f}{100.0:>7.1f}%{samples / wall / 1e3:>11.1f}k")
    print(f"500 iterations at this shape ({500 * samples / 1e6:.0f}M imagined steps; the authors' budget at 8192 x 24): "
          f"{500 * wall / 60:.0f} min projected (target: 90 min); world model {model_flops / 1e6:.2f} MFLOP per imagined step, actor "
          f"{actor_flops / 1e6:.3f} MFLOP per sample")
    result = {"machine": platform.processor() or platform.machine(), "threads": args.threads, "recipe": args.recipe,
              "envs": args.envs,
              "steps": args.steps, "iterations": args.iterations, "matmul_peak_flops": {"fp32": peak32, "bf16": peak16},
              "world_model_flops_per_step": model_flops, "actor_flops_per_sample": actor_flops,
              "iteration_s": wall, "projected_500_iterations_s": 500 * wall, "stages": rows}
    out = Path(args.out or f"bench/out/bench_ppo_imagination-{args.recipe}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
