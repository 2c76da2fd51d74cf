"""Online PPO for the data-collecting behaviour policy, with rsl_rl (the PPO the paper's authors build on).

The same rsl_rl runner trains in imagination later: it only needs a ``VecEnv``. The policy checkpoint format lives
in :mod:`rwmu_rl.policy_io`, PPO's actor in :mod:`rwmu_rl.behaviour.policy` and the loop in
:mod:`rwmu_rl.behaviour.runner`; their names are re-exported here.

One loop (:func:`run_ppo`) runs every PPO training, here and in imagination (:mod:`rwmu_rl.imagination.train`); a
task only says how its env is built (the task registry). A run's folder::

    OUT/
    ├── curve.jsonl          one line per save interval: iteration, env steps, mean episode return and length
    ├── policy_00000.pt      the initial policy (the "random" tier), then one every save interval
    ├── runner_last.pt       rsl_rl's optimizer and model state: what ``resume`` continues from
    └── tb/                  rsl_rl's TensorBoard scalars (losses, KL, each reward term)
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from rwmu_rl.behaviour.policy import (
    RANDOM_POLICY,
    Policy,
    PPOConfig,
    RandomPolicy,
    load_policy,
    read_policy_file,
    save_policy,
)
from rwmu_rl.behaviour.runner import make_runner, run_ppo
from rwmu_rl.errors import PolicyError
from rwmu_rl.tasks.curriculum import penalty_ramp
from rwmu_rl.tasks.registry import TASKS, TaskName, check_task

if TYPE_CHECKING:
    from rwmu_rl.collect.history import HistoryConfig

log = logging.getLogger(__name__)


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
        return penalty_ramp(self.penalty_start, max(self.penalty_ramp_iterations, 1), iteration)


def training_env(config: BehaviourConfig, record_substeps: bool = False):
    """The batched ``sim`` env ``config`` trains on, as the task registry builds it (world, then env class);
    ``record_substeps`` keeps each step's physics substeps for a log (the legged robots; the physics is the same)."""
    info = TASKS[config.task]
    world = {"record_substeps": True} if record_substeps else {}
    env = info.resolve("env")(info.resolve("world")("sim", num_envs=config.num_envs, randomize=config.randomize,
                                                    seed=config.seed, device=config.device, **world))
    spread = config.spread_time_outs
    if spread is None:
        spread = info.recipe.get("spread_time_outs", False)
    if spread:  # drawn once here: rsl_rl would redraw it at every learn() call
        gen = torch.Generator().manual_seed(config.seed)
        env.episode_length_buf[:] = torch.randint(env.max_episode_length, (env.num_envs,), generator=gen).to(
            env.episode_length_buf.device)
    return env


def train_behaviour(config: BehaviourConfig, out: Path, resume: bool = False,
                    history: HistoryConfig | None = None) -> list[dict]:
    """Train with PPO on ``config.task``'s env; write ``policy_XXXXX.pt`` checkpoints and ``curve.jsonl`` under ``out``.

    Args:
        history: also log the first envs' training rollouts as robot logs (:mod:`rwmu_rl.collect.history`); the
            training is the same with or without.

    Returns:
        The training curve: one record per save interval (iteration, env steps, mean episode return/length).

    Raises:
        PolicyError: ``history.out`` already holds logs and the run does not resume.
    """
    ppo = config.resolved_ppo
    out = Path(out)
    if history is not None and not (resume and (out / "runner_last.pt").exists()) and \
            any(Path(history.out).glob("*.mcap")):
        raise PolicyError(f"--log-history {history.out} already holds MCAP logs, and this run starts afresh: their "
                          "histories would mix; give an empty folder, or --resume the run that wrote them")
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    env = training_env(config, record_substeps=history is not None)
    logged = None
    if history is not None:
        from rwmu_rl.collect.history import HistoryLogger

        logged = HistoryLogger(env, history, task=config.task, seed=config.seed, randomize=config.randomize,
                               steps_per_iteration=ppo.num_steps_per_env)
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
        if logged is not None:
            logged.begin_chunk(iteration, min(iteration + config.save_interval, config.iterations) - 1)
        env.penalty_scale = config.penalty_scale(iteration)
        for term, weight, at in config.resolved_curriculum:
            if iteration >= at and getattr(weights, term) != weight:
                log.info("iteration %d: reward weight %s -> %g", iteration, term, weight)
                setattr(weights, term, weight)

    def records(runner, first: int, last: int, wall_s: float) -> list[dict]:
        """One line per chunk: rsl_rl's running mean episode return and length."""
        if logged is not None:  # the chunk's history, complete before its checkpoint
            logged.end_chunk()
        rew, lens = list(runner.logger.rewbuffer), list(runner.logger.lenbuffer)
        return [{"iteration": last, "env_steps": last * ppo.num_steps_per_env * env.num_envs,
                 "mean_return": sum(rew) / max(len(rew), 1), "mean_length": sum(lens) / max(len(lens), 1),
                 "penalty_scale": env.penalty_scale, "wall_s": round(wall_s, 1)}]

    try:
        return run_ppo(env if logged is None else logged, ppo, out, iterations=config.iterations,
                       save_interval=config.save_interval, resume=resume, meta_base=meta_base, records=records,
                       before_chunk=before_chunk, final_metrics=lambda rec: {"final/mean_return": rec["mean_return"],
                                                                             "final/mean_length": rec["mean_length"]})
    finally:
        if logged is not None:
            logged.close()


__all__ = ["RANDOM_POLICY", "REACH_WEIGHT_CURRICULUM", "BehaviourConfig", "PPOConfig", "Policy", "PolicyError",
           "RandomPolicy", "load_policy", "make_runner", "read_policy_file", "run_ppo", "save_policy", "train_behaviour",
           "training_env"]
