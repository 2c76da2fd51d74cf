"""How big is the uncertainty penalty against the task reward, per uncertainty definition?

Rolls each policy for --steps imagined steps (every env from a dataset start, as MOPO-PPO's iterations) and
prints, per definition, the mean per-step penalty at lambda = 1 (lambda * u * dt, as in training) beside the
mean per-step task reward: the scale on which lambda = 1 is, or is not, a sensible weight.

    python experiments/sessions-01-20/penalty_scale.py --world-model runs/wm/best.pt --dataset anymal-mix@v1 --policy P1 P2 ...
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import torch

from rwmu_models.config import UncertaintyConfig
from rwmu_rl.behaviour.ppo import load_policy
from rwmu_rl.imagination import ImaginationConfig, ImaginationEnv

DEFINITIONS = ("var-mean", "std-mean", "var-sum", "std-sum")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world-model", required=True)
    p.add_argument("--dataset", required=True)
    p.add_argument("--catalog")
    p.add_argument("--policy", nargs="+", required=True)
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = ImaginationConfig(world_model=args.world_model, dataset=args.dataset, catalog=args.catalog,
                            num_envs=args.envs, penalty_lambda=0.0, obs_noise=1.0, max_episode_length=args.steps)
    base = ImaginationEnv(cfg)
    model, dt = base.model, cfg.task.dt_s
    print(f"{'policy':<40}{'task reward/step':>18}" + "".join(f"{d + ' pen/step':>20}" for d in DEFINITIONS))
    for path in args.policy:
        env = ImaginationEnv(cfg, model=model, histories=base.histories, profile=base.profile)
        policy = load_policy(path)
        obs = env.get_observations()["policy"]
        reward, pens, n = 0.0, dict.fromkeys(DEFINITIONS, 0.0), 0
        for _ in range(args.steps):
            obs, r, _, _ = env.step(policy(obs))
            obs = obs["policy"]
            heads_n = model.normalize_state(env.last_prediction["head_states"])
            for d in DEFINITIONS:
                model.config = replace(model.config, uncertainty=UncertaintyConfig.parse(d))
                pens[d] += float(model.epistemic(heads_n).mean()) * dt
            reward += float(r.mean())
            n += 1
        print(f"{path[-40:]:<40}{reward / n:>18.4g}" + "".join(f"{pens[d] / n:>20.4g}" for d in DEFINITIONS))


if __name__ == "__main__":
    main()
