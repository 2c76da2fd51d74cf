"""Does a policy drive the world model's GRU state (the heads' input) away from where the data put it?

The heads' epistemic spread is a function of the GRU state alone, so a policy whose imagined latents look like the
data's gets the data's uncertainty, whatever its actions. Reference: the latents of dataset histories,
teacher-forced over ``history`` logged frames. For a policy, the latents of its imagined episodes (ensemble mean,
from dataset starts, no restart), of the envs still running, scored by the median distance to the 10 nearest
reference latents; a held-out draw of reference latents gives the data's own level. Imagined falls move the latent
(fallen states are rare in the data); a gait the model believes in does not.
"""

from __future__ import annotations

import torch


@torch.no_grad()
def reference_latents(env, n: int, seed: int) -> torch.Tensor:
    """Last-layer GRU states (n, H) after ``env.cfg.history`` logged frames of n random dataset histories."""
    h, m = env.histories, env.model
    start = h.starts[torch.randint(len(h.starts), (n,), generator=torch.Generator().manual_seed(seed))]
    rows = start[:, None].cpu() + torch.arange(env.cfg.history)
    return torch.cat([m.warmup(h.state[r], h.action[r], domain=env.domain)[-1] for r in rows.split(2048)])


def knn_distance(x: torch.Tensor, ref: torch.Tensor, k: int = 10) -> float:
    """Median over ``x``'s rows of the mean distance to their ``k`` nearest rows of ``ref``."""
    return float(torch.cdist(x, ref).topk(min(k, len(ref)), largest=False).values.mean(-1).median())


@torch.no_grad()
def latent_report(env_factory, policies: dict, *, steps: int = 99, reference: int = 2048, marks=(1, 10, 30)) -> dict:
    """Each policy's latent distance from the data along ``steps`` imagined steps.

    Args:
        env_factory: a callable returning a fresh ``ImaginationEnv`` on the same model and starts (ensemble mean,
            no restart, episodes at least ``steps + 1`` long).
        policies: name -> callable from observations to actions.

    Returns:
        ``data`` (the held-out histories' distance, the data's own level) and per policy the distance at each mark
        (None once every env has ended) and the share of envs still running at the end.
    """
    base = env_factory()
    ref = reference_latents(base, 2 * reference, seed=1)
    fit, held_out = ref[:reference], ref[reference:]
    marks = sorted({*(t for t in marks if t <= steps), steps})
    rows = {}
    for name, policy in policies.items():
        env = env_factory()
        obs = env.get_observations()["policy"]
        alive = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
        at = {}
        for t in range(1, steps + 1):
            out, _, dones, _ = env.step(policy(obs))
            obs = out["policy"]
            alive &= ~dones  # an env that ended was reset onto a dataset history: leave it out
            if t in marks:
                at[t] = knn_distance(env.hidden[-1][alive], fit) if alive.any() else None
        rows[name] = {"distance": at, "running": float(alive.float().mean())}
    return {"data": knn_distance(held_out, fit), "steps": marks, "policies": rows}


__all__ = ["knn_distance", "latent_report", "reference_latents"]
