"""Conservative Q-Learning, CQL(H) on SAC (Kumar et al. 2020, "Conservative Q-Learning for Offline
Reinforcement Learning", arXiv:2006.04779): the model-free offline baseline of rwm-u.tex.

Each critic j minimises SAC's TD loss plus

    alpha_cql * E_s[ log (1/2N) sum_i exp(Q_j(s, a_i) - log mu(a_i)) - E_{a ~ data} Q_j(s, a) ],

a_i: N actions uniform on (-action_scale, action_scale)^d (log mu = -d log(2 action_scale)) and N samples of
the current policy pi(.|s) (log mu = log pi(a_i|s)): an importance-sampled estimate of log int exp Q(s, a) da
(the reference code's ``cql_min_q_weight`` with temperature 1). It pushes Q down on actions the policy or
chance would pick and up on the dataset's, so out-of-distribution actions look no better than logged ones.
Actor and temperature are SAC's. ``train_cql`` fills the replay once with the dataset and only does
gradient steps (no environment).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch

from rwmu_rl.algorithms.sac import SAC, SACConfig, SACError, check_finite_losses, save_sac_policy


@dataclass(kw_only=True)
class CQLConfig:
    """CQL settings: SAC's plus the conservative weight and the sampled actions per state."""

    sac: SACConfig = field(default_factory=SACConfig)
    cql_alpha: float = 5.0
    """alpha_cql, the weight of the conservative term in each critic loss (CQL's min_q_weight: 5.0)."""
    num_sampled_actions: int = 10
    """N: uniform and N policy actions per state for the log-sum-exp."""

    def __post_init__(self):
        if isinstance(self.sac, dict):
            self.sac = SACConfig(**self.sac)
        if not self.cql_alpha >= 0:
            raise SACError(f"`cql_alpha` must be >= 0, got {self.cql_alpha!r}")
        if not isinstance(self.num_sampled_actions, int) or self.num_sampled_actions < 1:
            raise SACError(f"`num_sampled_actions` must be an integer >= 1, got {self.num_sampled_actions!r}")


def conservative_term(q_random: torch.Tensor, log_mu_random: torch.Tensor | float, q_policy: torch.Tensor,
                      log_mu_policy: torch.Tensor, q_data: torch.Tensor) -> torch.Tensor:
    """CQL(H)'s gap, mean over the batch: logsumexp_i(Q(s, a_i) - log mu(a_i)) - log(2N) - Q(s, a_data).

    Shapes: q_random, q_policy, log_mu_policy (batch, N); log_mu_random a scalar or (batch, N);
    q_data (batch,). Returns a scalar.
    """
    log_mu_random = torch.as_tensor(log_mu_random, dtype=q_random.dtype).expand_as(q_random)
    cat = torch.cat([q_random - log_mu_random, q_policy - log_mu_policy], dim=1)
    soft_max_q = torch.logsumexp(cat, dim=1) - math.log(cat.shape[1])
    return (soft_max_q - q_data).mean()


class CQL(SAC):
    """SAC whose critics carry CQL(H)'s conservative term; see the module doc."""

    def __init__(self, obs_dim: int, action_dim: int, config: CQLConfig, device: torch.device | str = "cpu"):
        super().__init__(obs_dim, action_dim, config.sac, device)
        self.cql_cfg = config

    def conservative_terms(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """CQL(H)'s gap of Q1 and of Q2 on a batch (scalars, differentiable in the critics only)."""
        obs, n, d = batch["obs"], self.cql_cfg.num_sampled_actions, self.action_dim
        b, scale = obs.shape[0], self.cfg.action_scale
        rep = obs.repeat_interleave(n, dim=0)  # (b * n, obs_dim), row i * n + k is state i
        random_a = scale * (2.0 * torch.rand(b * n, d, device=self.device, generator=self.generator) - 1.0)
        log_mu_random = -d * math.log(2.0 * scale)
        with torch.no_grad():
            policy_a, log_pi = self.actor.sample(rep)
        out = []
        for q in (self.q1, self.q2):
            out.append(conservative_term(q(rep, random_a).view(b, n), log_mu_random, q(rep, policy_a).view(b, n),
                                         log_pi.view(b, n), q(obs, batch["action"])))
        return out[0], out[1]

    def critic_loss(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """SAC's TD loss plus alpha_cql * (gap of Q1 + gap of Q2); actor, temperature and targets as SAC."""
        td_loss, q1, y, _ = super().critic_loss(b)
        gap1, gap2 = self.conservative_terms(b)
        loss = td_loss + self.cql_cfg.cql_alpha * (gap1 + gap2)
        return loss, q1, y, {"loss/td": td_loss.item(), "cql/gap": 0.5 * (gap1.item() + gap2.item())}


def make_cql(transitions: dict[str, torch.Tensor], config: CQLConfig, device: str = "cpu") -> CQL:
    """A fresh CQL agent whose replay holds ``transitions`` once, sized to them (``buffer_capacity`` = T,
    ``batch_size`` at most T, ``learning_starts`` 0). ``truncated`` pairs bootstrap, ``terminated`` ones do not."""
    n = transitions["obs"].shape[0]
    if n == 0:
        raise SACError("no transitions to train CQL on (episodes of one frame only?)")
    sac = replace(config.sac, buffer_capacity=n, learning_starts=0, batch_size=min(config.sac.batch_size, n))
    agent = CQL(transitions["obs"].shape[1], transitions["action"].shape[1], replace(config, sac=sac), device)
    agent.process_step(transitions["obs"].float(), transitions["action"].float(), transitions["reward"].float(),
                       transitions["next_obs"].float(), transitions["terminated"].bool(),
                       transitions["truncated"].bool())
    return agent


def train_cql(transitions: dict[str, torch.Tensor], config: CQLConfig, steps: int, out: str | Path | None = None,
              *, cql: CQL | None = None, device: str = "cpu", meta: dict | None = None) -> list[dict]:
    """Train CQL offline for ``steps`` gradient steps on ``transitions`` (:func:`rwmu_rl.offline.dataset_transitions`).

    ``cql``: an agent from :func:`make_cql` on the same transitions to go on training (and to inspect
    afterwards); None: a fresh one. No environment is stepped.

    Returns:
        The curve: every ``log_interval`` gradient steps and the last, the step and the update's losses.
        With ``out``, writes ``policy.pt`` (:func:`save_sac_policy`: algorithm "sac", baseline "CQL", so
        ``rwmu-eval policy`` scores it) and ``curve.jsonl`` there.
    """
    agent = cql if cql is not None else make_cql(transitions, config, device)
    n = agent.storage.size
    curve = []
    for step in range(1, steps + 1):
        stats = agent.update()
        check_finite_losses(stats, step, "CQL")
        if step % agent.cfg.log_interval == 0 or step == steps:
            curve.append({"step": step, **stats})
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        cql_meta = {k: v for k, v in asdict(agent.cql_cfg).items() if k != "sac"}
        save_sac_policy(out / "policy.pt", agent, {"baseline": "CQL", "cql": cql_meta, "transitions": n,
                                                   "curve_tail": curve[-1:], **(meta or {})})
        (out / "curve.jsonl").write_text("".join(json.dumps(r) + "\n" for r in curve))
    return curve


__all__ = ["CQL", "CQLConfig", "conservative_term", "make_cql", "train_cql"]
