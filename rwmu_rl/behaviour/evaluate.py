"""Policy evaluation on the MuJoCo robots, in the ``sim`` or ``real`` world; the policy's task picks the robot.

Quadruped (``anymal-velocity``): normalized episodic return = episode return / the return of perfect
tracking with no penalty over a full episode, ``(w_lin_xy + w_yaw) * dt * episode_length`` (1.5 * 0.02 *
1000 = 30 for ANYmal D): 1.0 is perfect tracking for 20 s at zero cost; falling early or paying penalties
lowers it; it can be negative.

Humanoid (``g1-velocity``): the same definition and the same 30. Its foot-clearance term (weight +1, the
paper's G1 column) is not tracking and is not in the denominator, so the score can exceed 1 (at most
2.5 / 1.5); the term pays about 1 per second even to a robot standing still (still feet weigh nothing in
its kernel), so compare a G1 score with the standing policy's, not with the quadruped's.

Arm (``reach-franka``): normalized episodic return = episode return / the return of perfect tracking with
no penalty, ``w_position_tracking * dt * episode_length`` (0.1 * 0.02 * 600 = 1.2): the only positive term
is the exp position kernel, 1 on target. Zero error all episode at zero cost scores 1.0; the position and
orientation error terms make it negative as soon as the hand is a few cm off (holding the ready pose
scores about -1.4). The final errors are taken on the last step each target is held (every 4 s), when
the arm has had its time to get there.

Each of the ``episodes`` envs runs exactly one episode, with seeded commands.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from rwmu_rl.behaviour.ppo import Policy, PolicyError, load_policy
from rwmu_rl.envs.velocity_env import VelocityEnv
from rwmu_rl.errors import TaskError
from rwmu_rl.tasks.registry import TASKS, resolve_task


@dataclass
class PolicyScore:
    domain: str
    episodes: int
    normalized_return_mean: float
    normalized_return_std: float
    failure_rate: float
    lin_vel_error_mps: float
    """Mean |c_xy - v_xy| over the steps the robots were alive."""
    yaw_rate_error_radps: float
    mean_length_s: float

    def describe(self) -> str:
        return (f"{self.domain}: normalized return {self.normalized_return_mean:.3f} +- {self.normalized_return_std:.3f} "
                f"over {self.episodes} episodes, failure rate {100 * self.failure_rate:.1f}%, tracking error "
                f"{self.lin_vel_error_mps:.3f} m/s, {self.yaw_rate_error_radps:.3f} rad/s, "
                f"mean length {self.mean_length_s:.1f} s")


@dataclass
class ReachScore:
    domain: str
    episodes: int
    normalized_return_mean: float
    normalized_return_std: float
    final_position_error_m: float
    """Mean |p - p*| on the last step each target is held, over envs and targets."""
    final_orientation_error_rad: float
    """Mean geodesic angle to the target orientation, on the same steps."""
    mean_position_error_m: float
    """Mean |p - p*| over every step (the reaching transients included)."""
    mean_length_s: float
    task: str = "reach-franka"

    def describe(self) -> str:
        return (f"{self.domain}: normalized return {self.normalized_return_mean:.3f} +- {self.normalized_return_std:.3f} "
                f"over {self.episodes} episodes, final position error {1e3 * self.final_position_error_m:.1f} mm, "
                f"final orientation error {self.final_orientation_error_rad:.3f} rad, mean position error "
                f"{1e3 * self.mean_position_error_m:.1f} mm, length {self.mean_length_s:.1f} s")


def evaluate_policy(policy: str | Path | Callable[[torch.Tensor], torch.Tensor], domain: str = "sim",
                    episodes: int = 64, seed: int = 1, steps: int | None = None,
                    task: str | None = None, observer: Callable[..., None] | None = None,
                    failure_rule: str | None = None) -> PolicyScore | ReachScore:
    """Run ``episodes`` episodes with the policy's mean action on its task's robot and score them.

    Args:
        policy: a checkpoint path, or any callable from a batch of observations (episodes, obs_dim) to actions
            (episodes, num_actions) in the task's raw policy units, e.g. another library's policy wrapped::

                evaluate_policy(lambda obs: torch.as_tensor(algo.predict(obs.numpy())), "real",
                                task="anymal-velocity")
        task: the task to run on; None: the checkpoint's own ``meta["task"]`` (required for a callable).
        observer: called after every step as ``observer(env, command, reward, alive)``, ``alive`` the episodes
            still running before the step (e.g. ``rwmu-eval policy --rrd``'s recorder).
        failure_rule: the legged task's failure rule (``VelocityTaskConfig.with_failure_rule``: ``paper``, base
            contact or tilt; ``thigh``, a thigh contact too); None: the task's default (``paper``).

    Raises:
        PolicyError: no such checkpoint, ``task`` differs from the checkpoint's, or its task has no robot here.
    """
    if isinstance(policy, (str, Path)):
        path = policy
        policy = load_policy(path)
        task_name = resolve_task(policy.meta, task, path)
    else:
        if task is None:
            raise PolicyError("a policy callable carries no task: pass task='anymal-velocity' (or another of "
                              f"{sorted(TASKS)})")
        if task not in TASKS:
            raise PolicyError(f"task {task!r} has no MuJoCo robot here; the tasks are {sorted(TASKS)}")
        task_name = task
    if TASKS[task_name].kind == "reach":
        if failure_rule not in (None, "paper"):
            raise PolicyError(f"`failure_rule` {failure_rule!r}: the {task_name} task has no failures; leave it out")
        return evaluate_reach(policy, domain, episodes, seed, steps, observer)
    world = TASKS[task_name].resolve("world")
    world_cfg = world(domain, num_envs=episodes, seed=seed, safe_commands=False)
    if failure_rule is not None:
        try:
            world_cfg.task = world_cfg.task.with_failure_rule(failure_rule)
        except TaskError as err:
            raise PolicyError(str(err)) from None
    env = VelocityEnv(world_cfg)
    task = env.task
    length = steps or task.episode_length_steps
    best = (task.weights.track_lin_vel_xy + task.weights.track_ang_vel_z) * length
    if task.scale_rewards_by_dt:
        best *= task.dt_s
    ret = torch.zeros(episodes)
    alive = torch.ones(episodes, dtype=torch.bool)
    failed = torch.zeros(episodes, dtype=torch.bool)
    alive_steps = torch.zeros(episodes)
    lin_err = torch.zeros(episodes)
    yaw_err = torch.zeros(episodes)
    obs = env.get_observations()["policy"]
    for _ in range(length):
        command = env.command.clone()
        obs, reward, dones, _ = env.step(torch.as_tensor(policy(obs), dtype=torch.float32))
        obs = obs["policy"]
        state = env.last_state
        if observer is not None:
            observer(env, command, reward, alive.clone())
        ret += torch.where(alive, reward, 0.0)
        err = (command[:, :2] - state.base_lin_vel_b[:, :2]).norm(dim=1)
        lin_err += torch.where(alive, err, 0.0)
        yaw_err += torch.where(alive, (command[:, 2] - state.base_ang_vel_b[:, 2]).abs(), 0.0)
        alive_steps += alive.float()
        failed |= alive & env.last_terminated
        alive &= ~dones
        if not alive.any():
            break
    norm = (ret / best).numpy()
    n_alive = alive_steps.clamp(min=1)
    return PolicyScore(domain=domain, episodes=episodes, normalized_return_mean=float(norm.mean()),
                       normalized_return_std=float(norm.std()), failure_rate=float(failed.float().mean()),
                       lin_vel_error_mps=float((lin_err / n_alive).mean()),
                       yaw_rate_error_radps=float((yaw_err / n_alive).mean()),
                       mean_length_s=float(alive_steps.mean() * task.dt_s))


def evaluate_reach(policy: Policy | Callable[[torch.Tensor], torch.Tensor], domain: str = "sim", episodes: int = 64,
                   seed: int = 1, steps: int | None = None,
                   observer: Callable[..., None] | None = None) -> ReachScore:
    """Score an arm policy on ``episodes`` reach episodes (see the module docstring); ``observer`` as in
    :func:`evaluate_policy` (every arm episode runs to the time-out)."""
    from rwmu_rl.envs.reach_env import ReachEnv, reach_world_config
    from rwmu_rl.tasks.reach.rewards import orientation_error, position_error_l2

    env = ReachEnv(reach_world_config(domain, num_envs=episodes, seed=seed))
    task = env.task
    length = steps or task.episode_length_steps
    best = task.weights.position_tracking * length * (task.dt_s if task.scale_rewards_by_dt else 1.0)
    ret = torch.zeros(episodes)
    pos_err_sum = torch.zeros(episodes)
    final_pos, final_rot = [], []
    obs = env.get_observations()["policy"]
    for k in range(1, length + 1):
        command = env.command.clone()
        obs, reward, _, _ = env.step(torch.as_tensor(policy(obs), dtype=torch.float32))
        obs = obs["policy"]
        if observer is not None:
            observer(env, command, reward, torch.ones(episodes, dtype=torch.bool))
        ret += reward
        pos_err = position_error_l2(env.last_state.ee_pos_w, command[:, :3])
        pos_err_sum += pos_err
        if k % task.resample_interval_steps == 0 or k == length:  # every env's target is held until now
            final_pos.append(pos_err)
            final_rot.append(orientation_error(env.last_state.ee_quat_w, command[:, 3:7]))
    norm = (ret / best).numpy()
    return ReachScore(domain=domain, episodes=episodes, normalized_return_mean=float(norm.mean()),
                      normalized_return_std=float(norm.std()),
                      final_position_error_m=float(torch.stack(final_pos).mean()),
                      final_orientation_error_rad=float(torch.stack(final_rot).mean()),
                      mean_position_error_m=float((pos_err_sum / length).mean()), mean_length_s=length * task.dt_s)


def save_score(score: PolicyScore | ReachScore, path: Path, policy: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"policy": str(policy), **asdict(score)}, indent=2))


__all__ = ["PolicyScore", "ReachScore", "evaluate_policy", "evaluate_reach", "save_score"]
