"""The task registry: one :class:`TaskSpec` per task (its robot profile, observation and action sizes, action scale,
task config, MuJoCo env per domain and online-PPO recipe). Everything that dispatches on a task name reads
:data:`TASKS`: collection, behaviour PPO, imagination, the dataset learners, evaluation and export.

A policy checkpoint records its task in ``meta["task"]`` (:func:`rwmu_rl.behaviour.ppo.save_policy`); commands
that take ``--task`` read it from there when it is not given, and refuse a mismatch rather than running a
policy on a robot it was not trained for.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from rwmu_rl.errors import PolicyError

TaskName = Literal["anymal-velocity", "g1-velocity", "reach-franka"]


@dataclass(frozen=True, kw_only=True)
class TaskSpec:
    """One task: what its MuJoCo robot, its logs and its policies look like."""

    kind: Literal["velocity", "reach"]
    """Which task family: base-velocity tracking (legged robots) or end-effector pose reaching (arms)."""
    profile: str
    """The robot profile its logs and datasets follow."""
    obs_dim: int
    """Policy observation size."""
    num_actions: int
    """Joint position targets per step."""
    action_scale: float
    """Joint target offset (rad) per unit of policy action: targets = default pose + action_scale * action."""
    default_out: str
    """Default run folder of ``rwmu-train behaviour``."""
    world: str
    """``module:function`` building the env config of a domain: ``f(domain, *, num_envs, seed, ...)``."""
    task_config: str
    """``module:function`` building the task's reward, termination and command config (``f()``)."""
    env: str
    """``module:Class`` of the batched task env (rsl_rl's VecEnv), built from a ``world`` config."""
    recipe: dict = field(default_factory=dict)
    """The measured online-PPO recipe of ``rwmu-train behaviour``: ``BehaviourConfig`` fields, with ``ppo`` as
    ``PPOConfig`` overrides (docs/guide/robots.md)."""

    def resolve(self, name: str) -> Any:
        """The object a ``module:function`` field names, imported only now (the simulator stays unloaded until
        a task is run)."""
        module, path = getattr(self, name).split(":")
        obj = importlib.import_module(module)
        for attr in path.split("."):
            obj = getattr(obj, attr)
        return obj


TASKS: dict[str, TaskSpec] = {
    "anymal-velocity": TaskSpec(kind="velocity", profile="anymal_d", obs_dim=48, num_actions=12, action_scale=0.5,
                                default_out="runs/behaviour/anymal_sim_dr",
                                world="rwmu_rl.envs.velocity_env:world_config",
                                task_config="rwmu_rl.tasks.velocity.config:VelocityTaskConfig.anymal_d",
                                env="rwmu_rl.envs.velocity_env:VelocityEnv",
                                # walks (expert 0.721 sim at 400 iterations); with Isaac Lab's defaults (std 1.0,
                                # full penalties) PPO learned to fall, with std 0.5 to stand
                                recipe={"num_envs": 1024, "iterations": 400, "penalty_start": 0.1,
                                        "penalty_ramp_iterations": 400, "ppo": {"init_std": 1.0}}),
    "g1-velocity": TaskSpec(kind="velocity", profile="unitree_g1", obs_dim=99, num_actions=29, action_scale=0.25,
                            default_out="runs/behaviour/g1_velocity",
                            world="rwmu_rl.envs.velocity_env:g1_world_config",
                            task_config="rwmu_rl.tasks.velocity.config:VelocityTaskConfig.unitree_g1",
                            env="rwmu_rl.envs.velocity_env:VelocityEnv",
                            # the best of three tries; it still only stands
                            recipe={"num_envs": 256, "iterations": 600, "randomize": False, "penalty_start": 0.1,
                                    "penalty_ramp_iterations": 600, "ppo": {"init_std": 0.3}}),
    "reach-franka": TaskSpec(kind="reach", profile="franka_reach", obs_dim=35, num_actions=7, action_scale=0.5,
                             default_out="runs/behaviour/franka_reach",
                             world="rwmu_rl.envs.reach_env:reach_world_config",
                             task_config="rwmu_rl.tasks.reach.config:ReachTaskConfig",
                             env="rwmu_rl.envs.reach_env:ReachEnv",
                             # Isaac Lab's FrankaReachPPORunnerCfg; no failures, so time-outs are spread
                             recipe={"num_envs": 512, "iterations": 800, "spread_time_outs": True,
                                     "ppo": {"hidden_dims": (64, 64), "init_std": 1.0, "num_learning_epochs": 8,
                                             "entropy_coef": 0.001}}),
}
"""Tasks with a MuJoCo robot, by the name ``--task`` takes."""


def task_of_profile(profile: str) -> str:
    """The task whose logs follow robot profile ``profile`` (e.g. ``unitree_g1`` -> ``g1-velocity``).

    Raises:
        PolicyError: no task uses that profile.
    """
    for name, info in TASKS.items():
        if info.profile == profile:
            return name
    raise PolicyError(f"no task uses robot profile {profile!r}; the tasks' profiles are "
                      f"{sorted(i.profile for i in TASKS.values())}")


def check_task(task: str) -> str:
    """``task`` if it is known.

    Raises:
        PolicyError: an unknown task; the message lists the known ones.
    """
    if task not in TASKS:
        raise PolicyError(f"`task` must be one of {sorted(TASKS)}, got {task!r}")
    return task


def resolve_task(meta: dict, requested: str | None, path: str | Path) -> str:
    """The task to run a policy on: ``requested`` if given, else the checkpoint's own ``meta["task"]``.

    Checkpoints written before tasks were recorded are quadruped policies ("anymal-velocity").

    Raises:
        PolicyError: ``requested`` differs from the checkpoint's task, or the task has no MuJoCo robot.
    """
    trained = meta.get("task", "anymal-velocity")
    if requested is not None and requested != trained:
        raise PolicyError(f"{path}: the policy was trained for task {trained!r}, not {requested!r}; "
                          f"pass --task {trained} or leave --task out")
    if trained not in TASKS:
        raise PolicyError(f"{path}: the policy's task {trained!r} has no MuJoCo robot here; "
                          f"the tasks are {sorted(TASKS)}")
    info = TASKS[trained]
    if (meta.get("obs_dim"), meta.get("num_actions")) != (info.obs_dim, info.num_actions):
        raise PolicyError(f"{path}: the policy maps {meta.get('obs_dim')} observations to {meta.get('num_actions')} "
                          f"actions, task {trained!r} needs {info.obs_dim} -> {info.num_actions}")
    return trained


__all__ = ["TASKS", "TaskName", "TaskSpec", "check_task", "resolve_task", "task_of_profile"]
