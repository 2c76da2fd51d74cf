"""Soft Actor-Critic for batched rsl_rl ``VecEnv``s: the policy optimiser of the MBPO and MOPO baselines.

MBPO = RWM + SAC and MOPO = RWM-U + SAC (rwm-u.tex, Baseline architecture): the same imagination envs as
MBPO-PPO / MOPO-PPO, with SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications",
arXiv:1812.05905) in place of PPO. The inside follows cleanrl's ``sac_continuous_action.py``: twin Q
networks with Polyak-averaged targets, a tanh-squashed Gaussian actor, an auto-tuned temperature.

Our envs take unbounded joint offsets, SAC needs a bounded action: the actor outputs
``a = action_scale * tanh(u)``, ``u ~ N(mu, sigma)``, so every action lies in (-action_scale, action_scale).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from rwmu_rl.algorithms.replay import EpisodeStats, ReplayBuffer, step_targets
from rwmu_rl.errors import SACError
from rwmu_rl.policy_io import read_policy_file, save_policy

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
"""Bounds of the actor's log std (cleanrl's)."""


@dataclass(kw_only=True)
class SACConfig:
    """SAC settings; networks as the paper's policies (3 x 128 ELU), the rest SAC's usual defaults."""

    hidden_dims: tuple[int, ...] = (128, 128, 128)
    """Hidden layers of the actor and of each Q network (rwm-u.tex policies: 128, 128, 128)."""
    activation: str = "elu"
    """Hidden activation: ``elu``, ``relu`` or ``tanh``."""
    learning_rate: float = 3e-4
    """Adam learning rate of actor, critics and temperature."""
    gamma: float = 0.99
    tau: float = 0.005
    """Polyak factor of the target critics: theta' <- tau * theta + (1 - tau) * theta'."""
    batch_size: int = 1024
    """Transitions per gradient step."""
    buffer_capacity: int = 1_000_000
    """Transitions the replay ring holds; the oldest are overwritten."""
    learning_starts: int = 10_000
    """Transitions collected with uniform random actions before the first update."""
    updates_per_step: int = 1
    """Gradient steps per batched env step (which adds num_envs transitions): the update-to-data ratio is
    updates_per_step / num_envs."""
    init_alpha: float = 1.0
    """Initial entropy temperature alpha."""
    autotune_alpha: bool = True
    """Tune alpha towards the target entropy; False keeps ``init_alpha``."""
    target_entropy: float | None = None
    """Target policy entropy; None: -action_dim (Haarnoja et al. 2018)."""
    action_scale: float = 1.0
    """Actions are ``action_scale * tanh(u)``: our envs take unbounded offsets, this bounds them."""
    log_interval: int = 10
    """Batched env steps per record of ``train_sac``'s curve."""
    real_ratio: float = 0.0
    """Share of every batch drawn from real (dataset) transitions given to :meth:`SAC.add_real`; the rest
    comes from the env's replay. MOPO and MBPO use 0.05 (Yu et al. 2020; OfflineRL-Kit)."""
    seed: int = 0

    def __post_init__(self):
        self.hidden_dims = tuple(self.hidden_dims)
        if self.activation not in _ACTIVATIONS:
            raise SACError(f"`activation` must be one of {sorted(_ACTIVATIONS)}, got {self.activation!r}")
        for name in ("batch_size", "buffer_capacity", "updates_per_step", "log_interval"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise SACError(f"`{name}` must be an integer >= 1, got {getattr(self, name)!r}")
        if not 0.0 <= self.gamma < 1.0:
            raise SACError(f"`gamma` must be in [0, 1), got {self.gamma!r}")
        if not 0.0 < self.tau <= 1.0:
            raise SACError(f"`tau` must be in (0, 1], got {self.tau!r}")
        for name in ("learning_rate", "init_alpha", "action_scale"):
            if not getattr(self, name) > 0:
                raise SACError(f"`{name}` must be > 0, got {getattr(self, name)!r}")
        if self.learning_starts < 0:
            raise SACError(f"`learning_starts` must be >= 0, got {self.learning_starts!r}")
        if not 0.0 <= self.real_ratio < 1.0:
            raise SACError(f"`real_ratio` must be in [0, 1), got {self.real_ratio!r}")


_ACTIVATIONS = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}


def _mlp(in_dim: int, out_dim: int, config: SACConfig) -> nn.Sequential:
    layers, dim = [], in_dim
    for hidden in config.hidden_dims:
        layers += [nn.Linear(dim, hidden), _ACTIVATIONS[config.activation]()]
        dim = hidden
    return nn.Sequential(*layers, nn.Linear(dim, out_dim))


def squashed_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor, action_scale: float) -> torch.Tensor:
    """log pi(a) of a = action_scale * tanh(u), u ~ N(mean, exp(log_std)), by change of variables.

    log pi(a) = sum_i [log N(u_i) - log(action_scale) - log(1 - tanh(u_i)^2)], with the stable
    log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u)). Shape: (batch, action_dim) -> (batch,).
    """
    log_normal = torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
    log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u)) + math.log(action_scale)
    return (log_normal - log_det).sum(dim=-1)


class SquashedGaussianActor(nn.Module):
    """obs (batch, obs_dim) -> a = action_scale * tanh(u), u ~ N(mu(obs), sigma(obs))."""

    def __init__(self, obs_dim: int, action_dim: int, config: SACConfig):
        super().__init__()
        self.action_scale = config.action_scale
        self.net = _mlp(obs_dim, 2 * action_dim, config)

    def distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log_std) of u. Shape: (batch, action_dim) each."""
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1.0)  # cleanrl's bound
        return mean, log_std

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action (batch, action_dim) and its log-probability (batch,)."""
        mean, log_std = self.distribution(obs)
        u = mean + log_std.exp() * torch.randn_like(mean)
        return self.action_scale * torch.tanh(u), squashed_log_prob(u, mean, log_std, self.action_scale)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action action_scale * tanh(mu(obs)). Shape: (batch, action_dim)."""
        return self.action_scale * torch.tanh(self.distribution(obs)[0])


class QNetwork(nn.Module):
    """(obs (batch, obs_dim), action (batch, action_dim)) -> Q (batch,)."""

    def __init__(self, obs_dim: int, action_dim: int, config: SACConfig):
        super().__init__()
        self.net = _mlp(obs_dim + action_dim, 1, config)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1)).squeeze(-1)


class SAC:
    """Soft Actor-Critic (Haarnoja et al. 2018, arXiv:1812.05905), the policy optimiser of MBPO/MOPO (rwm-u.tex).

    Twin Q networks with Polyak targets, a tanh-squashed Gaussian actor, alpha tuned towards -action_dim.
    Terminations cut the bootstrap; time-outs are stored as not terminated, so they bootstrap.
    """

    def __init__(self, obs_dim: int, action_dim: int, config: SACConfig, device: torch.device | str = "cpu"):
        self.cfg, self.device, self.action_dim = config, torch.device(device), action_dim
        torch.manual_seed(config.seed)
        self.actor = SquashedGaussianActor(obs_dim, action_dim, config).to(self.device)
        self.q1, self.q2 = (QNetwork(obs_dim, action_dim, config).to(self.device) for _ in range(2))
        self.q1_target, self.q2_target = (QNetwork(obs_dim, action_dim, config).to(self.device) for _ in range(2))
        self.q1_target.load_state_dict(self.q1.state_dict())
        self.q2_target.load_state_dict(self.q2.state_dict())
        self.log_alpha = torch.tensor(float(config.init_alpha), device=self.device).log().requires_grad_(True)
        self.target_entropy = -float(action_dim) if config.target_entropy is None else config.target_entropy
        lr = config.learning_rate
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.q_optimizer = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=lr)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=lr)
        self.storage = ReplayBuffer(config.buffer_capacity, obs_dim, action_dim, self.device)
        self.real_storage: ReplayBuffer | None = None
        self.generator = torch.Generator(device=self.device).manual_seed(config.seed)
        self.num_transitions = 0

    @property
    def alpha(self) -> float:
        return self.log_alpha.exp().item()

    @property
    def ready(self) -> bool:
        """Enough transitions for learning to start (and for one batch)."""
        return self.storage.size >= max(self.cfg.learning_starts, 1)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Actions for obs (num_envs, obs_dim): uniform random before learning starts, else pi(obs).

        Shape: (num_envs, action_dim), within (-action_scale, action_scale).
        """
        obs = obs.to(self.device)
        if deterministic:
            return self.actor(obs)
        if not self.ready:
            return self.cfg.action_scale * (2.0 * torch.rand(obs.shape[0], self.action_dim, device=self.device) - 1.0)
        return self.actor.sample(obs)[0]

    def process_step(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        """Store a batched transition. Shapes: (num_envs, obs_dim), (num_envs, action_dim), (num_envs,) x 3.

        ``next_obs`` must be the state the step reached (for a time-out, the episode's final observation,
        not the next episode's first). Only ``terminated`` cuts the bootstrap; ``truncated`` (time-out)
        transitions are stored as non-terminal so that their value is bootstrapped.
        """
        del truncated  # kept in the signature so that callers keep the two apart; it does not mask anything
        self.storage.add(obs.to(self.device), action.to(self.device), reward.to(self.device),
                         next_obs.to(self.device), terminated.to(self.device))
        self.num_transitions += obs.shape[0]

    def add_real(self, transitions: dict[str, torch.Tensor]) -> None:
        """Hold dataset transitions (:func:`rwmu_rl.offline.dataset_transitions`) apart from the env's replay;
        ``real_ratio`` of every batch is drawn from them. Time-outs bootstrap, as in :meth:`process_step`."""
        n = transitions["obs"].shape[0]
        if n == 0:
            raise SACError("add_real: no transitions (episodes of one frame only?)")
        self.real_storage = ReplayBuffer(n, transitions["obs"].shape[1], self.action_dim, self.device)
        self.real_storage.add(*(transitions[k].to(self.device).float()
                                for k in ("obs", "action", "reward", "next_obs", "terminated")))

    def sample_batch(self) -> dict[str, torch.Tensor]:
        """A training batch: ``real_ratio`` of it from the real transitions (if any), the rest from the replay."""
        n = self.cfg.batch_size
        k = round(n * self.cfg.real_ratio) if self.real_storage is not None else 0
        if k == 0:
            return self.storage.sample(n, self.generator)
        real, model = self.real_storage.sample(k, self.generator), self.storage.sample(n - k, self.generator)
        return {key: torch.cat([real[key], model[key]]) for key in real}

    @torch.no_grad()
    def critic_target(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """y = r + gamma * (1 - terminated) * (min_j Q'_j(s', a') - alpha * log pi(a'|s')), a' ~ pi(s').

        Shape: (batch,).
        """
        next_action, next_log_prob = self.actor.sample(batch["next_obs"])
        min_q_next = torch.min(self.q1_target(batch["next_obs"], next_action),
                               self.q2_target(batch["next_obs"], next_action))
        soft_value_next = min_q_next - self.alpha * next_log_prob
        return batch["reward"] + self.cfg.gamma * (1.0 - batch["terminated"]) * soft_value_next

    def critic_loss(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """(critic loss, Q1 on the batch, targets y, extra logs); subclasses (CQL) add terms here."""
        y = self.critic_target(b)
        q1, q2 = self.q1(b["obs"], b["action"]), self.q2(b["obs"], b["action"])
        return F.mse_loss(q1, y) + F.mse_loss(q2, y), q1, y, {}  # J_Q = E[(Q_1 - y)^2] + E[(Q_2 - y)^2]

    def update(self) -> dict[str, float]:
        """One gradient step of critics, actor and temperature on a replay batch, then the Polyak update."""
        b = self.sample_batch()
        critic_loss, q1, y, extra = self.critic_loss(b)
        self.q_optimizer.zero_grad()
        critic_loss.backward()
        self.q_optimizer.step()

        action, log_prob = self.actor.sample(b["obs"])
        min_q = torch.min(self.q1(b["obs"], action), self.q2(b["obs"], action))
        actor_loss = (self.alpha * log_prob - min_q).mean()  # J_pi = E[alpha * log pi(a|s) - min_j Q_j(s, a)]
        self.actor_optimizer.zero_grad()
        actor_loss.backward()
        self.actor_optimizer.step()

        # J_alpha = E[-log(alpha) * (log pi(a|s) + H_target)]
        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        if self.cfg.autotune_alpha:
            self.alpha_optimizer.zero_grad()
            alpha_loss.backward()
            self.alpha_optimizer.step()

        with torch.no_grad():  # theta' <- tau * theta + (1 - tau) * theta'
            for net, target in ((self.q1, self.q1_target), (self.q2, self.q2_target)):
                for p, p_target in zip(net.parameters(), target.parameters(), strict=True):
                    p_target.lerp_(p, self.cfg.tau)
        return {"loss/critic": critic_loss.item(), "loss/actor": actor_loss.item(), "loss/alpha": alpha_loss.item(),
                "q/mean": q1.mean().item(), "q/target_mean": y.mean().item(), "alpha": self.alpha,
                "policy/entropy": -log_prob.mean().item(), **extra}


def check_finite_losses(losses: dict[str, float], step: int, learner: str) -> None:
    """Stop a learner whose loss is nan or inf: its weights are lost, and "training done" would be a lie.

    Raises:
        SACError: names the first non-finite value and the step.
    """
    for key, value in losses.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise SACError(f"{learner} training stopped at gradient step {step}: {key} is {value:g}, not a finite "
                           "number; the data (or the world model's predictions) may hold non-finite or huge values "
                           "(check the dataset with `rwmu-data validate NAME@vN`), or the learning rate is too high")


def train_sac(env, config: SACConfig, steps: int, out: str | Path | None = None, sac: SAC | None = None,
              meta: dict | None = None) -> list[dict]:
    """Train SAC on a batched rsl_rl ``VecEnv`` for ``steps`` batched env steps.

    ``sac``: an agent to go on training (its replay and optimisers kept); None: a fresh one from ``config``.

    Returns:
        The curve: every ``log_interval`` steps, the env steps so far, the mean return
        and length of episodes finished since the last record, and the latest update's losses.
        With ``out``, writes ``policy.pt`` (:func:`save_sac_policy`, with ``meta``) and ``curve.jsonl`` there.
    """
    obs = env.get_observations()["policy"]
    sac = sac or SAC(obs.shape[1], env.num_actions, config, getattr(env, "device", obs.device))
    episode = EpisodeStats(env.num_envs, sac.device)
    curve, stats = [], {}
    for step in range(1, steps + 1):
        action = sac.act(obs)
        next_obs, reward, dones, extras = env.step(action)
        next_obs = next_obs["policy"]
        stored_next, terminated, truncated = step_targets(obs, next_obs, dones, extras)
        sac.process_step(obs, action, reward, stored_next, terminated, truncated)
        for _ in range(sac.cfg.updates_per_step if sac.ready else 0):
            stats = sac.update()
            check_finite_losses(stats, step, "SAC")
        episode.add(reward, dones)
        obs = next_obs.to(sac.device)
        if step % sac.cfg.log_interval == 0 or step == steps:
            curve.append({"step": step, "env_steps": sac.num_transitions, **episode.pop(), **stats})
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        save_sac_policy(out / "policy.pt", sac, {"curve_tail": curve[-1:], **(meta or {})})
        (out / "curve.jsonl").write_text("".join(json.dumps(r) + "\n" for r in curve))
    return curve


class SACPolicy(nn.Module):
    """A deterministic SAC policy from a checkpoint: obs (num_envs, obs_dim) -> action (num_envs, num_actions)."""

    def __init__(self, actor: SquashedGaussianActor, meta: dict):
        super().__init__()
        self.actor, self.meta = actor, meta

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs)


def save_sac_policy(path: str | Path, sac: SAC, meta: dict | None = None) -> None:
    """Write the actor (tensors) and JSON metadata (obs/action dims, SAC config, ``meta``) atomically, in the policy
    checkpoint format (:mod:`rwmu_rl.policy_io`)."""
    obs_dim = sac.storage.obs.shape[1]
    full = {"algorithm": "sac", "obs_dim": obs_dim, "num_actions": sac.action_dim, "sac": asdict(sac.cfg),
            **(meta or {})}
    save_policy(Path(path), sac.actor, full)


def load_sac_checkpoint(path: str | Path, blob: dict, meta: dict, device: str = "cpu") -> SACPolicy:
    """The :data:`~rwmu_rl.policy_io.PolicyLoader` of ``"sac"`` checkpoints: the actor ``meta["sac"]``
    sizes, with the file's weights."""
    actor = SquashedGaussianActor(meta["obs_dim"], meta["num_actions"], SACConfig(**meta["sac"]))
    actor.load_state_dict(blob["actor"])
    return SACPolicy(actor.to(device).eval(), meta)


def load_sac_policy(path: str | Path, device: str = "cpu") -> SACPolicy:
    """Load a checkpoint written by :func:`save_sac_policy` (``torch.load(weights_only=True)``).

    Raises:
        PolicyError: the file is not an intact policy checkpoint.
        SACError: it holds another algorithm's policy.
    """
    blob, meta = read_policy_file(path, device)
    if meta.get("algorithm") != "sac":
        raise SACError(f"{path}: not a SAC policy checkpoint (algorithm {meta.get('algorithm')!r})")
    return load_sac_checkpoint(path, blob, meta, device)
