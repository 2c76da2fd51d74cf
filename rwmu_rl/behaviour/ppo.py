"""Online PPO for the data-collecting behaviour policy, with rsl_rl (the PPO the paper's authors build on).

The same rsl_rl runner trains in imagination later: it only needs a ``VecEnv``. Our policy checkpoints
hold plain tensors and primitives (``torch.load(weights_only=True)``), not rsl_rl's pickled dicts.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDict

from rwmu_data.errors import RwmuError

log = logging.getLogger(__name__)


class PolicyError(RwmuError):
    """A policy checkpoint is missing or does not fit the task."""


@dataclass(kw_only=True)
class PPOConfig:
    """PPO and network settings; defaults are the paper's MOPO-PPO table (rwm-u.tex, Training Parameters)."""

    num_steps_per_env: int = 24
    """Rollout length per iteration (Isaac Lab's ANYmal setting for online training; the paper uses 100 in imagination)."""
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    desired_kl: float = 0.01
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    entropy_coef: float = 0.005
    hidden_dims: tuple[int, ...] = (128, 128, 128)
    activation: str = "elu"
    init_std: float = 0.5
    """Initial action noise std. With 1.0 (Isaac Lab's) our robot thrashed, the penalties outweighed tracking
    and PPO learned to fall within 0.3 s (two 50-iteration runs); 0.5 starts calmer."""
    obs_normalization: bool = True
    """Running mean/std normalisation of observations (saved with the policy)."""

    def runner_cfg(self, save_interval: int) -> dict:
        """rsl_rl 5.x runner configuration."""
        model = {"class_name": "rsl_rl.models:MLPModel", "hidden_dims": list(self.hidden_dims),
                 "activation": self.activation, "obs_normalization": self.obs_normalization}
        return {
            "num_steps_per_env": self.num_steps_per_env, "save_interval": save_interval,
            "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
            "actor": {**model, "distribution_cfg": {"class_name": "rsl_rl.modules:GaussianDistribution",
                                                    "init_std": self.init_std}},
            "critic": model,
            "algorithm": {"class_name": "rsl_rl.algorithms:PPO", "learning_rate": self.learning_rate,
                          "num_learning_epochs": self.num_learning_epochs, "num_mini_batches": self.num_mini_batches,
                          "desired_kl": self.desired_kl, "gamma": self.gamma, "lam": self.lam,
                          "clip_param": self.clip_param, "entropy_coef": self.entropy_coef, "schedule": "adaptive"},
            "logger": "tensorboard", "multi_gpu": None,
        }


class Policy(torch.nn.Module):
    """A deterministic policy from a checkpoint: observation (num_envs, obs_dim) -> action (num_envs, 12)."""

    def __init__(self, actor: torch.nn.Module, meta: dict):
        super().__init__()
        self.actor = actor
        self.meta = meta

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        td = TensorDict({"policy": obs}, batch_size=[obs.shape[0]])
        return self.actor(td)


def _actor(obs_dim: int, num_actions: int, ppo: PPOConfig) -> torch.nn.Module:
    from rsl_rl.models import MLPModel

    dummy = TensorDict({"policy": torch.zeros(1, obs_dim)}, batch_size=[1])
    return MLPModel(dummy, {"actor": ["policy"]}, "actor", num_actions, hidden_dims=list(ppo.hidden_dims),
                    activation=ppo.activation, obs_normalization=ppo.obs_normalization,
                    distribution_cfg={"class_name": "rsl_rl.modules:GaussianDistribution", "init_std": ppo.init_std})


def save_policy(path: Path, actor: torch.nn.Module, meta: dict) -> None:
    """Write a policy checkpoint (tensors + JSON-able metadata) atomically."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"actor": {k: v.detach().cpu() for k, v in actor.state_dict().items()}, "meta": json.dumps(meta)}, tmp)
    os.replace(tmp, path)


def load_policy(path: str | Path, device: str = "cpu") -> Policy:
    """Load a policy checkpoint written by :func:`save_policy` (weights only, no code)."""
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"{path}: no such policy checkpoint")
    blob = torch.load(path, map_location=device, weights_only=True)
    meta = json.loads(blob["meta"])
    if meta.get("algorithm") == "sac":  # an off-policy actor (MOPO/MBPO-SAC): same call, other network
        from rwmu_rl.algorithms.sac import load_sac_policy

        return load_sac_policy(path, device)
    actor = _actor(meta["obs_dim"], meta["num_actions"], PPOConfig(**_tuples(meta["ppo"])))
    actor.load_state_dict(blob["actor"])
    actor.eval()
    return Policy(actor.to(device), meta)


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


@dataclass(kw_only=True)
class BehaviourConfig:
    """Training the data-collecting policy online in the batched simulator."""

    num_envs: int = 1024
    iterations: int = 600
    save_interval: int = 25
    """Policy checkpoints (the tiers' candidates) every this many iterations."""
    randomize: bool = True
    """Heavy domain randomisation, as the paper's behaviour policy (its mixed data come from such a run)."""
    seed: int = 0
    penalty_start: float = 1.0
    """Curriculum on the penalties: the negative-weight reward terms are scaled by this at iteration 0 and
    ramp linearly to 1 over ``penalty_ramp_iterations``. 1.0: no curriculum (Isaac Lab's recipe)."""
    penalty_ramp_iterations: int = 300
    ppo: PPOConfig | None = None

    def penalty_scale(self, iteration: int) -> float:
        frac = min(1.0, iteration / max(self.penalty_ramp_iterations, 1))
        return self.penalty_start + (1.0 - self.penalty_start) * frac


def train_behaviour(config: BehaviourConfig, out: Path, resume: bool = False) -> list[dict]:
    """Train with PPO; write ``policy_XXXXX.pt`` checkpoints and ``curve.jsonl`` under ``out``.

    Returns:
        The training curve: one record per save interval (iteration, env steps, mean episode return/length).
    """
    from rsl_rl.runners import OnPolicyRunner

    from rwmu_rl.envs.batched import QuadrupedEnvConfig
    from rwmu_rl.envs.domains import sim_domain
    from rwmu_rl.envs.velocity_env import VelocityEnv, VelocityEnvConfig

    ppo = config.ppo or PPOConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    env = VelocityEnv(VelocityEnvConfig(
        env=QuadrupedEnvConfig(num_envs=config.num_envs, domain=sim_domain(randomize=config.randomize),
                               seed=config.seed), seed=config.seed))
    runner = OnPolicyRunner(env, ppo.runner_cfg(config.save_interval), log_dir=str(out / "tb"), device="cpu")
    last = out / "runner_last.pt"
    if resume and last.exists():
        state = torch.load(last, weights_only=True)  # rsl_rl's own load unpickles; this is data only
        runner.alg.load(state, None, strict=True)
        runner.current_learning_iteration = state["iter"]
        log.info("resumed from iteration %d", runner.current_learning_iteration)
    meta_base = {"task": "anymal-velocity", "obs_dim": 48, "num_actions": 12, "action_scale": env.cfg.action_scale,
                 "default_pose": env.default_pose.tolist(), "ppo": asdict(ppo), "behaviour": asdict(config) | {"ppo": None}}
    curve_path = out / "curve.jsonl"
    curve = [json.loads(x) for x in curve_path.read_text().splitlines()] if resume and curve_path.exists() else []
    done_it = runner.current_learning_iteration
    if done_it == 0:  # the initial policy: the "random" tier
        save_policy(out / "policy_00000.pt", runner.alg.get_policy(), meta_base | {"iteration": 0})
    t0 = time.perf_counter()
    while done_it < config.iterations:
        chunk = min(config.save_interval, config.iterations - done_it)
        env.penalty_scale = config.penalty_scale(done_it)
        runner.learn(chunk)
        done_it = runner.current_learning_iteration + 1
        runner.current_learning_iteration = done_it
        rew = list(runner.logger.rewbuffer)
        lens = list(runner.logger.lenbuffer)
        rec = {"iteration": done_it, "env_steps": done_it * ppo.num_steps_per_env * config.num_envs,
               "mean_return": sum(rew) / max(len(rew), 1), "mean_length": sum(lens) / max(len(lens), 1),
               "penalty_scale": env.penalty_scale, "wall_s": round(time.perf_counter() - t0, 1)}
        curve.append(rec)
        with open(curve_path, "a") as f:
            f.write(json.dumps(rec) + "\n")
        save_policy(out / f"policy_{done_it:05d}.pt", runner.alg.get_policy(), meta_base | {"iteration": done_it})
        runner.save(str(last))
        log.info("iteration %d: mean return %.3f, length %.0f", done_it, rec["mean_return"], rec["mean_length"])
    return curve

