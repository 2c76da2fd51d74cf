"""Online PPO for the data-collecting behaviour policy, with rsl_rl (the PPO the paper's authors build on).

The same rsl_rl runner trains in imagination later: it only needs a ``VecEnv``. Our policy checkpoints
hold plain tensors and primitives (``torch.load(weights_only=True)``), not rsl_rl's pickled dicts.

One loop (:func:`run_ppo`) runs every PPO training, here and in imagination (:mod:`rwmu_rl.imagination.train`); a
task only says how its env is built (the task registry). A run's folder::

    OUT/
    ├── curve.jsonl          one line per save interval: iteration, env steps, mean episode return and length
    ├── policy_00000.pt      the initial policy (the "random" tier), then one every save interval
    ├── runner_last.pt       rsl_rl's optimizer and model state: what ``resume`` continues from
    └── tb/                  rsl_rl's TensorBoard scalars (losses, KL, each reward term)
"""

from __future__ import annotations

import functools
import json
import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from rwmu_rl.errors import PolicyError
from rwmu_rl.tasks.registry import TASKS, TaskName, check_task

log = logging.getLogger(__name__)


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
    """A deterministic policy from a checkpoint: observation (num_envs, obs_dim) -> action (num_envs, num_actions)."""

    def __init__(self, actor: torch.nn.Module, meta: dict):
        super().__init__()
        self.actor = actor
        self.meta = meta

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        td = TensorDict({"policy": obs}, batch_size=[obs.shape[0]])
        return self.actor(td)


RANDOM_POLICY = "random:"
"""Prefix of a random-policy spec, ``random:STD[:TASK]``, accepted wherever a policy checkpoint is."""


class RandomPolicy(torch.nn.Module):
    """Gaussian actions of std ``std`` about zero, whatever the observation: the floor of a policy ranking (the gate's
    random policy). Seeded, so that two scorings of it draw the same actions."""

    def __init__(self, std: float, task: str = "anymal-velocity", seed: int = 0):
        super().__init__()
        from rwmu_rl.tasks.registry import TASKS, check_task

        info = TASKS[check_task(task)]
        self.std, self.seed, self._gen = std, seed, None
        self.meta = {"algorithm": "random", "std": std, "task": task, "obs_dim": info.obs_dim,
                     "num_actions": info.num_actions, "action_scale": info.action_scale}

    @classmethod
    def parse(cls, spec: str) -> RandomPolicy:
        """``random:STD[:TASK]``, e.g. ``random:1.0`` (the quadruped) or ``random:0.5:g1-velocity``."""
        parts = spec[len(RANDOM_POLICY):].split(":")
        try:
            std = float(parts[0])
        except ValueError:
            std = -1.0
        if len(parts) > 2 or not std > 0:
            raise PolicyError(f"random policy {spec!r}: write random:STD[:TASK] with STD > 0, e.g. random:1.0")
        return cls(std, *parts[1:])

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self._gen is None or self._gen.device != obs.device:
            self._gen = torch.Generator(device=obs.device).manual_seed(self.seed)
        shape = (obs.shape[0], self.meta["num_actions"])
        return self.std * torch.randn(shape, generator=self._gen, device=obs.device)


def _actor(obs_dim: int, num_actions: int, ppo: PPOConfig) -> torch.nn.Module:
    from rsl_rl.models import MLPModel

    dummy = TensorDict({"policy": torch.zeros(1, obs_dim)}, batch_size=[1])
    return MLPModel(dummy, {"actor": ["policy"]}, "actor", num_actions, hidden_dims=list(ppo.hidden_dims),
                    activation=ppo.activation, obs_normalization=ppo.obs_normalization,
                    distribution_cfg={"class_name": "rsl_rl.modules:GaussianDistribution", "init_std": ppo.init_std})


def save_policy(path: Path, actor: torch.nn.Module, meta: dict) -> None:
    """Write a policy checkpoint (tensors + JSON-able metadata + the tensors' sha256) atomically."""
    from rwmu_data.files import atomic_write
    from rwmu_models.checkpoint import tensors_sha256

    weights = {k: v.detach().cpu() for k, v in actor.state_dict().items()}
    blob = {"actor": weights, "meta": json.dumps(meta), "sha256": tensors_sha256(weights)}
    atomic_write(path, lambda tmp: torch.save(blob, tmp))


def read_policy_file(path: str | Path, device: str = "cpu") -> tuple[dict, dict]:
    """The (blob, meta) of a policy checkpoint, checked: readable as data, of the policy kind, intact.

    Raises:
        PolicyError: missing, truncated, not a policy (e.g. a world-model checkpoint), or damaged weights.
    """
    from rwmu_models.checkpoint import check_sha256

    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"{path}: no such policy checkpoint")
    try:
        blob = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many types for damaged or foreign files
        raise PolicyError(f"{path} is not a readable policy checkpoint ({type(e).__name__}: {str(e)[:160]}); "
                          "it may be truncated or not a torch file: point to a policy.pt written by rwmu-train") \
            from None
    if isinstance(blob, dict) and blob.get("format", "").startswith("rwmu-world-model"):
        raise PolicyError(f"{path} is a world-model checkpoint, not a policy: pass it as --world-model, and a "
                          "policy.pt (rwmu-train policy / behaviour) as --policy")
    if not isinstance(blob, dict) or not isinstance(blob.get("meta"), str) or not isinstance(blob.get("actor"), dict):
        raise PolicyError(f"{path} is not an rwmu policy checkpoint (it needs 'actor' weights and 'meta'); point "
                          "to a policy.pt written by rwmu-train")
    try:
        meta = json.loads(blob["meta"])
        for key in ("obs_dim", "num_actions"):
            int(meta[key])
    except (ValueError, KeyError, TypeError) as e:
        raise PolicyError(f"{path}: its metadata is damaged ({type(e).__name__}: {e}); restore the file") from None
    check_sha256(path, blob["actor"], blob.get("sha256"), PolicyError)
    return blob, meta


def load_policy(path: str | Path, device: str = "cpu") -> Policy | RandomPolicy:
    """Load a policy checkpoint written by :func:`save_policy` (weights only, no code), or make the random policy of
    a ``random:STD[:TASK]`` spec (:class:`RandomPolicy`)."""
    if str(path).startswith(RANDOM_POLICY):
        return RandomPolicy.parse(str(path))
    blob, meta = read_policy_file(path, device)
    if meta.get("algorithm") == "sac":  # an off-policy actor (MOPO/MBPO-SAC): same call, other network
        from rwmu_rl.algorithms.sac import load_sac_policy

        return load_sac_policy(path, device)
    try:
        actor = _actor(meta["obs_dim"], meta["num_actions"], PPOConfig(**_tuples(meta["ppo"])))
        actor.load_state_dict(blob["actor"])
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise PolicyError(f"{path}: its metadata and weights do not build a policy ({type(e).__name__}: "
                          f"{str(e)[:200]})") from None
    actor.eval()
    return Policy(actor.to(device), meta)


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


REACH_WEIGHT_CURRICULUM = (("action_rate", -5e-3, 188), ("joint_vel", -1e-3, 188))
"""Isaac Lab's Franka reach curriculum: after 4500 common steps (188 iterations of 24 steps) the action-rate and
joint-velocity penalties rise from -1e-4 to these. Without it our arm policy still chattered after 400 iterations
(mean |qd| about 0.5 rad/s and a 3 cm error at the end of each 4 s target, on nominal sim)."""


@dataclass(kw_only=True)
class BehaviourConfig:
    """Training the data-collecting policy online in the batched simulator."""

    task: TaskName = "anymal-velocity"
    """Which robot and task: velocity tracking for the quadruped or the humanoid, or the arm's reach.
    :meth:`for_task` gives each task's measured recipe."""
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
    weight_curriculum: tuple[tuple[str, float, int], ...] | None = None
    """(reward term, new weight, iteration) steps: from the first save interval at or after that iteration the
    term's weight is the new one (Isaac Lab's ``modify_reward_weight``). None: the task's own,
    :data:`REACH_WEIGHT_CURRICULUM` for the arm, none for the quadruped."""
    ppo: PPOConfig | None = None
    """PPO settings; None: the task's recipe's (``TASKS[task].recipe["ppo"]`` over the defaults)."""
    spread_time_outs: bool | None = None
    """Draw each env's starting episode step at random (Isaac Lab's ``init_at_random_ep_len``, once): for a task
    without failures (the arm), whose envs would otherwise all reset on the same step. None: the task's recipe's."""
    device: str = "cpu"
    """Torch device of the env's tensors and of PPO (physics is MuJoCo on the CPU)."""

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise PolicyError(f"`task` must be one of {sorted(TASKS)}, got {self.task!r}")
        for step in self.weight_curriculum or ():
            if len(step) != 3 or not isinstance(step[0], str) or not isinstance(step[2], int):
                raise PolicyError(f"`weight_curriculum` takes (term, weight, iteration) steps, got {step!r}")
        for name, low in (("num_envs", 1), ("iterations", 0), ("save_interval", 1), ("penalty_ramp_iterations", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise PolicyError(f"`{name}` must be an integer >= {low}, got {value!r}")

    @property
    def resolved_curriculum(self) -> tuple[tuple[str, float, int], ...]:
        """The reward-weight steps this run takes."""
        if self.weight_curriculum is not None:
            return tuple(tuple(step) for step in self.weight_curriculum)
        return REACH_WEIGHT_CURRICULUM if self.task == "reach-franka" else ()

    @property
    def resolved_ppo(self) -> PPOConfig:
        """The PPO settings this run uses."""
        if self.ppo is not None:
            return self.ppo
        return PPOConfig(**TASKS[self.task].recipe.get("ppo", {}))

    @classmethod
    def for_task(cls, task: str, **overrides) -> BehaviourConfig:
        """The task's measured recipe (``TASKS[task].recipe``), with ``overrides`` (None values ignored)."""
        recipe = dict(TASKS[check_task(task)].recipe)
        recipe["ppo"] = PPOConfig(**recipe.get("ppo", {}))
        return cls(task=task, **{**recipe, **{k: v for k, v in overrides.items() if v is not None}})

    def penalty_scale(self, iteration: int) -> float:
        frac = min(1.0, iteration / max(self.penalty_ramp_iterations, 1))
        return self.penalty_start + (1.0 - self.penalty_start) * frac


def training_env(config: BehaviourConfig):
    """The batched ``sim`` env ``config`` trains on, as the task registry builds it (world, then env class)."""
    info = TASKS[config.task]
    env = info.resolve("env")(info.resolve("world")("sim", num_envs=config.num_envs, randomize=config.randomize,
                                                    seed=config.seed, device=config.device))
    spread = config.spread_time_outs
    if spread is None:
        spread = info.recipe.get("spread_time_outs", False)
    if spread:  # drawn once here: rsl_rl would redraw it at every learn() call
        gen = torch.Generator().manual_seed(config.seed)
        env.episode_length_buf[:] = torch.randint(env.max_episode_length, (env.num_envs,), generator=gen).to(
            env.episode_length_buf.device)
    return env


def train_behaviour(config: BehaviourConfig, out: Path, resume: bool = False) -> list[dict]:
    """Train with PPO on ``config.task``'s env; write ``policy_XXXXX.pt`` checkpoints and ``curve.jsonl`` under ``out``.

    Returns:
        The training curve: one record per save interval (iteration, env steps, mean episode return/length).
    """
    ppo = config.resolved_ppo
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    env = training_env(config)
    info = TASKS[config.task]
    meta_base = {"task": config.task, "profile": info.profile, "obs_dim": info.obs_dim,
                 "num_actions": info.num_actions, "action_scale": env.cfg.action_scale,
                 "default_pose": env.default_pose.tolist(), "ppo": asdict(ppo),
                 "behaviour": asdict(config) | {"ppo": None, "weight_curriculum": config.resolved_curriculum}}
    weights = env.task.weights
    for term, _, _ in config.resolved_curriculum:
        if not hasattr(weights, term):
            raise PolicyError(f"`weight_curriculum` names {term!r}; the task's terms are {[k for k, _ in weights.items()]}")

    def before_chunk(iteration: int) -> None:
        env.penalty_scale = config.penalty_scale(iteration)
        for term, weight, at in config.resolved_curriculum:
            if iteration >= at and getattr(weights, term) != weight:
                log.info("iteration %d: reward weight %s -> %g", iteration, term, weight)
                setattr(weights, term, weight)

    def records(runner, first: int, last: int, wall_s: float) -> list[dict]:
        """One line per chunk: rsl_rl's running mean episode return and length."""
        rew, lens = list(runner.logger.rewbuffer), list(runner.logger.lenbuffer)
        return [{"iteration": last, "env_steps": last * ppo.num_steps_per_env * env.num_envs,
                 "mean_return": sum(rew) / max(len(rew), 1), "mean_length": sum(lens) / max(len(lens), 1),
                 "penalty_scale": env.penalty_scale, "wall_s": round(wall_s, 1)}]

    return run_ppo(env, ppo, out, iterations=config.iterations, save_interval=config.save_interval, resume=resume,
                   meta_base=meta_base, records=records, before_chunk=before_chunk,
                   final_metrics=lambda rec: {"final/mean_return": rec["mean_return"],
                                              "final/mean_length": rec["mean_length"]})


@functools.cache
def _runner_class():
    from rsl_rl.runners import OnPolicyRunner

    class Runner(OnPolicyRunner):
        """rsl_rl's on-policy runner without its own checkpoints (``tb/model_N.pt`` at every save interval and at
        the end of each ``learn``): rwmu writes each policy once (``policy_N.pt``) and the resumable state once
        (:meth:`checkpoint`). Only the public ``save`` hook is overridden."""

        writing = False

        def save(self, path: str, infos: dict | None = None) -> None:
            if self.writing:
                super().save(path, infos)

        def checkpoint(self, path: Path) -> None:
            """The runner state to resume from, written atomically."""
            from rwmu_data.files import atomic_write

            self.writing = True
            try:
                atomic_write(path, lambda tmp: super(Runner, self).save(str(tmp)))
            finally:
                self.writing = False

        def record_hparams(self, hparams: dict, metrics: dict) -> None:
            """Hyperparameters (flattened, as TensorBoard's HPARAMS tab shows them) with the run's final metrics."""
            from torch.utils.tensorboard import SummaryWriter

            flat = {k: v if isinstance(v, (int, float, str, bool)) else json.dumps(v) for k, v in _flatten(hparams)}
            with SummaryWriter(self.logger.log_dir) as w:
                w.add_hparams(flat, {k: v for k, v in metrics.items() if v is not None}, run_name=".")

    return Runner


def make_runner(env, ppo: PPOConfig, save_interval: int, log_dir: Path, device: str):
    """The on-policy runner every PPO loop here uses (behaviour in MuJoCo, MOPO-PPO in imagination)."""
    return _runner_class()(env, ppo.runner_cfg(save_interval), log_dir=str(log_dir), device=device)


def _flatten(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}/")
        elif v is not None:
            yield f"{prefix}{k}", v


def run_ppo(env, ppo: PPOConfig, out: Path, *, iterations: int, save_interval: int, resume: bool, meta_base: dict,
            records: Callable[[Any, int, int, float], list[dict]],
            final_metrics: Callable[[dict], dict[str, float]],
            on_runner: Callable[[Any, bool], None] | None = None,
            on_fresh_start: Callable[[], None] | None = None,
            before_chunk: Callable[[int], None] | None = None,
            keep_latest: bool = False) -> list[dict]:
    """The one PPO loop of every trainer (behaviour in MuJoCo, MOPO-PPO in imagination): ``save_interval``
    iterations of rsl_rl's ``OnPolicyRunner.learn`` at a time, then curve lines, a policy and a checkpoint.

    Args:
        env: an rsl_rl ``VecEnv``.
        ppo: PPO and network settings.
        out: run folder (exists).
        iterations: PPO iterations in total; a resumed run continues up to this count.
        save_interval: a policy checkpoint every this many iterations.
        resume: continue from ``out/runner_last.pt`` if it exists.
        meta_base: what every policy checkpoint records (task, layout, configs); ``iteration`` is added.
        records: ``(runner, first, last, wall_s)`` -> the curve lines of iterations first+1..last, just learned.
        final_metrics: the last curve line -> the run's final metrics (TensorBoard's HPARAMS tab).
        on_runner: ``(runner, resuming)``, called once the runner exists, before a resumed state loads
            (e.g. a warm start of the actor).
        on_fresh_start: called before iteration 0 of a run that does not resume (e.g. spread the first time-outs).
        before_chunk: called with the iteration each chunk starts at (curricula: penalty scale, reward weights).
        keep_latest: also keep ``out/policy.pt``, the latest policy.

    Returns:
        The whole training curve (a resumed run's earlier lines included).
    """
    out = Path(out)
    runner = make_runner(env, ppo, save_interval, out / "tb", str(env.device))
    last = out / "runner_last.pt"
    resuming = resume and last.exists()
    if on_runner is not None:
        on_runner(runner, resuming)
    if resuming:
        state = torch.load(last, map_location=env.device, weights_only=True)  # rsl_rl's own load unpickles; this is data only
        runner.alg.load(state, None, strict=True)
        runner.current_learning_iteration = state["iter"]
        log.info("resumed from iteration %d", runner.current_learning_iteration)
    curve_path = out / "curve.jsonl"
    curve = [json.loads(x) for x in curve_path.read_text().splitlines()] if resume and curve_path.exists() else []
    done_it = runner.current_learning_iteration

    def save(iteration: int) -> None:
        name = out / f"policy_{iteration:05d}.pt"
        save_policy(name, runner.alg.get_policy(), meta_base | {"iteration": iteration})
        if keep_latest:
            from rwmu_data.files import atomic_write

            atomic_write(out / "policy.pt", lambda tmp: shutil.copyfile(name, tmp))

    if done_it == 0:  # the initial policy: the "random" tier
        if on_fresh_start is not None:
            on_fresh_start()
        save(0)
    t0 = time.perf_counter()
    while done_it < iterations:
        chunk = min(save_interval, iterations - done_it)
        if before_chunk is not None:
            before_chunk(done_it)
        runner.learn(chunk)
        first, done_it = done_it, runner.current_learning_iteration + 1
        runner.current_learning_iteration = done_it
        lines = records(runner, first, done_it, time.perf_counter() - t0)
        curve += lines
        with open(curve_path, "a") as f:
            f.writelines(json.dumps(rec) + "\n" for rec in lines)
        save(done_it)
        runner.checkpoint(last)
        if lines:
            log.info("iteration %d: %s", done_it, ", ".join(f"{k} {v:.4g}" for k, v in lines[-1].items()
                                                           if isinstance(v, float)))
    if curve:
        runner.record_hparams(meta_base | {"iterations": iterations}, final_metrics(curve[-1]))
    return curve
