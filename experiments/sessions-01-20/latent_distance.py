"""Does a policy drive the world model's GRU state (the heads' input) away from where the data put it?

The heads' epistemic spread is a function of the GRU state alone, so a policy whose imagined latents look like
the data's gets the data's uncertainty, whatever its actions. Reference: the latents of dataset histories,
teacher-forced over ``--history`` logged frames. For each policy, the latents of its imagined episodes (ensemble
mean, from dataset starts, no restart within ``--steps``) of the envs still running at steps 1, 10, 30, 60 and
``--steps``, scored by two distances to the reference: Mahalanobis under the reference's covariance, and the mean
distance to the 10 nearest reference latents. Both are printed as medians; a held-out draw of reference latents
gives the data's own level.

Imagined falls move the latent (fallen states are rare in the data); a gait the model believes in does not:
on the seventeenth session's models, the from-scratch exploits' latents lie as near the data as BC's.

    python experiments/sessions-01-20/latent_distance.py --world-model W.pt --dataset NAME@vN --policy BC.pt P.pt random:1.0
"""

from __future__ import annotations

import argparse

import torch

from rwmu_rl.behaviour.policy import load_policy
from rwmu_rl.imagination import ImaginationConfig, ImaginationEnv

CHECKPOINTS = (1, 10, 30, 60)


@torch.no_grad()
def reference_latents(env: ImaginationEnv, n: int, seed: int) -> torch.Tensor:
    """Last-layer GRU states after ``history`` logged frames of n random dataset histories, (n, H)."""
    h, m = env.histories, env.model
    start = h.starts[torch.randint(len(h.starts), (n,), generator=torch.Generator().manual_seed(seed))]
    rows = start[:, None] + torch.arange(env.cfg.history)
    return torch.cat([m.warmup(h.state[r], h.action[r], domain=env.domain)[-1] for r in rows.split(2048)])


class Distance:
    """Mahalanobis and 10-nearest-neighbour distances to a reference set of latents."""

    def __init__(self, ref: torch.Tensor):
        self.mean = ref.mean(0)
        cov = torch.cov((ref - self.mean).T)
        self.precision = torch.linalg.inv(cov + 1e-4 * torch.eye(ref.shape[1]))
        self.ref = ref

    def __call__(self, x: torch.Tensor) -> tuple[float, float]:
        d = x - self.mean
        maha = ((d @ self.precision) * d).sum(-1).clamp(min=0).sqrt()
        knn = torch.cdist(x, self.ref).topk(10, largest=False).values.mean(-1)
        return maha.median().item(), knn.median().item()


@torch.no_grad()
def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world-model", required=True)
    p.add_argument("--dataset", required=True)
    p.add_argument("--catalog")
    p.add_argument("--policy", nargs="+", required=True, help="checkpoints, or random:STD")
    p.add_argument("--episodes", type=int, default=256)
    p.add_argument("--steps", type=int, default=99)
    p.add_argument("--reference", type=int, default=4096, help="reference latents (and as many held out)")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = ImaginationConfig(world_model=args.world_model, dataset=args.dataset, catalog=args.catalog,
                            num_envs=args.episodes, head_mode="ensemble_mean", obs_noise=1.0,
                            max_episode_length=args.steps + 1, restart_every=0, penalty_lambda=0.0, seed=0)
    base = ImaginationEnv(cfg)
    ref = reference_latents(base, 2 * args.reference, seed=1)
    dist = Distance(ref[:args.reference])
    marks = (*CHECKPOINTS, args.steps)
    print(f"data, held-out histories: Mahalanobis {dist(ref[args.reference:])[0]:.2f}, "
          f"10-NN {dist(ref[args.reference:])[1]:.2f}")
    print(f"{'policy':56s}" + "".join(f"{f'step {k}':>14s}" for k in marks) + "  (Mahalanobis / 10-NN)")
    for path in args.policy:
        policy = load_policy(path)
        env = ImaginationEnv(cfg, model=base.model, histories=base.histories, profile=base.profile)
        obs, alive, row = env.get_observations()["policy"], torch.ones(args.episodes, dtype=torch.bool), []
        for t in range(1, args.steps + 1):
            out, _, dones, _ = env.step(policy(obs))
            obs = out["policy"]
            alive &= ~dones  # an env that ended was reset onto a dataset history: leave it out
            if t in marks:
                row.append("{:7.2f} /{:5.2f}".format(*dist(env.hidden[-1][alive])) if alive.any() else "all ended")
        print(f"{path[-56:]:56s}" + "".join(f"{c:>14s}" for c in row)
              + f"  running at the end: {alive.float().mean():.0%}", flush=True)


if __name__ == "__main__":
    main()
