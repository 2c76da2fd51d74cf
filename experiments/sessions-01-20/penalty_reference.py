"""Does lambda = 1 reward staying near the data and punish leaving it? Epistemic uncertainty against its data level.

u_data is the world model's epistemic uncertainty on the data's own frames: each logged frame predicted from the
logged frames before it, over windows of --steps (one MOPO-PPO iteration); the open-loop level (the model's own
predictions fed back under the logged actions) is printed beside it. Each policy is
then imagined as MOPO-PPO's iterations do (fresh dataset starts, --steps steps, observation noise). Printed
per policy: the task reward per step, u / u_data, and the per-step reward at lambda = 1 under the raw penalty
(lambda * u * dt, the authors') and the data-relative one (lambda * r_max * max(0, u / u_data - 1), r_max the
per-step reward of perfect tracking). A penalty that leaves a walking expert at <= 0 per step makes falling
the best PPO can do (a fall ends the episode at value 0).

    python experiments/sessions-01-20/penalty_reference.py --world-model runs/wm/best.pt --dataset anymal-mix@v1 --policy P1 P2 ...
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import torch

from rwmu_models.config import UncertaintyConfig
from rwmu_rl.behaviour.ppo import load_policy
from rwmu_rl.imagination import ImaginationConfig, ImaginationEnv
from rwmu_rl.imagination.env import HEAD_MODES
from rwmu_rl.imagination.penalty import data_uncertainty


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world-model", required=True)
    p.add_argument("--dataset", required=True)
    p.add_argument("--catalog")
    p.add_argument("--policy", nargs="+", required=True)
    p.add_argument("--uncertainty", default="std-sum")
    p.add_argument("--envs", type=int, default=512)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--penalty-model", help="price u with this world model's heads (ImaginationConfig.penalty_model); "
                                           "u_data is then its level on the logged frames")
    p.add_argument("--head-mode", default="random_per_env", choices=HEAD_MODES,
                   help="how imagination uses the heads (ImaginationConfig.head_mode)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = ImaginationConfig(world_model=args.world_model, dataset=args.dataset, catalog=args.catalog,
                            num_envs=args.envs, penalty_lambda=0.0, obs_noise=1.0, max_episode_length=args.steps,
                            restart_every=args.steps, uncertainty=args.uncertainty, head_mode=args.head_mode,
                            penalty_model=args.penalty_model)
    base = ImaginationEnv(cfg)
    model = base.model
    judge = base.penalty_model or model
    judge.config = replace(judge.config, uncertainty=UncertaintyConfig.parse(args.uncertainty))
    loop = data_uncertainty(judge, base.histories, history=cfg.history, steps=args.steps, samples=args.envs,
                            feed="open-loop")
    print(f"{args.uncertainty}: open-loop logged actions u {loop['mean']:.4g} (median {loop['median']:.4g}, "
          f"p90 {loop['p90']:.4g})")
    ref = data_uncertainty(judge, base.histories, history=cfg.history, steps=args.steps, samples=args.envs)
    r_max = base.r_max  # the task's per-step reward of perfect tracking
    dt = base.cfg.penalty_unit  # the raw penalty's factor at lambda = 1
    print(f"{args.uncertainty}: u_data {ref['mean']:.4g} (median {ref['median']:.4g}, p90 {ref['p90']:.4g}) over "
          f"{args.envs} logged-action rollouts of {args.steps} steps; r_max {r_max:.4g} per step")
    print(f"{'policy':<34}{'reward/step':>12}{'u/u_data':>10}{'falls/ep':>10}{'raw pen':>10}{'raw r~':>10}"
          f"{'rel pen':>10}{'rel r~':>10}")
    for path in args.policy:
        env = ImaginationEnv(cfg, model=model, histories=base.histories, profile=base.profile)
        policy = load_policy(path)
        obs = env.get_observations()["policy"]
        reward = ratio = raw = rel = falls = 0.0
        for _ in range(args.steps):
            obs, r, _, _ = env.step(policy(obs))
            obs = obs["policy"]
            u = env.last_prediction["epistemic"]
            reward += float(r.mean())
            ratio += float((u / ref["mean"]).mean())
            raw += float(u.mean()) * dt
            rel += float((u / ref["mean"] - 1.0).clamp(min=0.0).mean()) * r_max
            falls += float(env.last_terminated.float().mean())
        n = args.steps
        print(f"{path[-34:]:<34}{reward / n:>12.4g}{ratio / n:>10.3g}{falls:>10.3g}{raw / n:>10.4g}"
              f"{(reward - raw) / n:>10.4g}{rel / n:>10.4g}{(reward - rel) / n:>10.4g}")


if __name__ == "__main__":
    main()
