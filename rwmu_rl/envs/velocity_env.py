"""Velocity tracking in MuJoCo as an rsl_rl ``VecEnv``: the batched robot plus the task's terms.

One env serves every legged robot: the task's ``robot`` (its profile) picks the batched robot env
(:data:`ROBOT_ENVS`: ``anymal_d`` -> :class:`QuadrupedEnv`, ``unitree_g1`` -> :class:`HumanoidEnv`), and the joint
count of actions and observations is the task's ``num_joints`` (12 -> 48 observations, 29 -> 99). The policy acts in
joint-offset space: ``targets = default_pose + action_scale * action``; the targets
(rad) are what the robot applies and what a log records as ``/policy/action``. Observations use the
noisy sensed state (what a robot's policy sees); rewards and terminations score the true state.
Resets happen inside :meth:`step`, as rsl_rl expects; time-outs are reported apart from failures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDict

from rwmu_data.errors import ConfigError
from rwmu_rl.envs.batched import EnvError, QuadrupedEnv, QuadrupedEnvConfig
from rwmu_rl.envs.humanoid_env import HumanoidEnv, HumanoidEnvConfig
from rwmu_rl.quat import quat_yaw
from rwmu_rl.tasks.curriculum import ForwardsPenaltyScale
from rwmu_rl.tasks.state import RobotState
from rwmu_rl.tasks.velocity.commands import sample_safe_commands
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig
from rwmu_rl.tasks.velocity.observations import policy_observation
from rwmu_rl.tasks.velocity.rewards import RewardTimers
from rwmu_rl.tasks.velocity.task import VelocityTask

ROBOT_ENVS: dict[str, tuple[type, type]] = {"anymal_d": (QuadrupedEnvConfig, QuadrupedEnv),
                                            "unitree_g1": (HumanoidEnvConfig, HumanoidEnv)}
"""Task robot (profile name, ``VelocityTaskConfig.robot``) -> (its batched env's config class, the env class)."""

G1_ACTION_SCALE = 0.25
"""Joint target offset (rad) per unit of G1 policy action: unitree_rl_gym's G1 ``action_scale``. Half the ANYmal
value because our G1's PD gains (300-400 Nm/rad at the legs, :data:`rwmu_rl.robots.humanoid.HUMANOID_KP`) are
stiffer than the RL configs': a unit action already asks 75-100 Nm of a leg joint."""


@dataclass(kw_only=True)
class VelocityEnvConfig:
    """The robot batch, the task and how actions map to joint targets."""

    env: QuadrupedEnvConfig | HumanoidEnvConfig | None = None
    """The batched robot; None: the default config of the task's robot (:data:`ROBOT_ENVS`)."""
    task: VelocityTaskConfig = field(default_factory=VelocityTaskConfig.anymal_d)
    """The task; its ``robot`` picks the env (``VelocityTaskConfig.unitree_g1()`` for the humanoid)."""
    action_scale: float = 0.5
    """Joint target offset (rad) per unit of policy action (Isaac Lab's ANYmal setting; the G1 uses
    :data:`G1_ACTION_SCALE`)."""
    seed: int = 0
    """Seed of the command generator."""
    safe_commands: bool = False
    """Resample commands with the paper's real-robot rule: the integrated motion must stay in the
    task's safety box (``task.safe_commands``), else a command toward the origin."""

    def __post_init__(self) -> None:
        if self.task.robot not in ROBOT_ENVS:
            raise EnvError(f"`task.robot` must be one of {sorted(ROBOT_ENVS)} (a robot with a MuJoCo env), got "
                           f"{self.task.robot!r}")
        config_cls = ROBOT_ENVS[self.task.robot][0]
        if self.env is None:
            self.env = config_cls()
        if not isinstance(self.env, config_cls):
            raise EnvError(f"`env` must be a {config_cls.__name__} for task robot {self.task.robot!r}, got "
                           f"{type(self.env).__name__}; pass the robot's env config or use the task preset "
                           f"of the robot (world_config / g1_world_config)")
        if self.env.robot.profile != self.task.robot:
            raise EnvError(f"`env.robot.profile` is {self.env.robot.profile!r} but `task.robot` is "
                           f"{self.task.robot!r}; they must name the same profile")
        if not self.action_scale > 0:
            raise EnvError(f"`action_scale` must be > 0, got {self.action_scale!r}")


class VelocityEnv(ForwardsPenaltyScale):
    """Batched velocity tracking (quadruped or humanoid) with rsl_rl's VecEnv interface.

    Attributes follow rsl_rl: ``num_envs``, ``num_actions`` (the task's ``num_joints``), ``max_episode_length``,
    ``episode_length_buf`` (num_envs,), ``device``, ``cfg``.

    Raises:
        EnvError: the robot's joint count differs from the task's, or the task pays foot clearance on a robot
            that does not measure its feet (``foot_height``, ``foot_speed``).
    """

    def __init__(self, config: VelocityEnvConfig):
        self.cfg = config
        self.task = config.task
        self.robot = ROBOT_ENVS[self.task.robot][1](config.env)
        self.num_envs = n = self.robot.num_envs
        self.num_actions = nj = self.task.num_joints
        robot_joints = len(self.robot.robot.joint_names)
        if robot_joints != nj:
            raise EnvError(f"the robot has {robot_joints} joints but `task.default_joint_pos` has {nj}; use the "
                           f"task preset of robot {self.task.robot!r}")
        # Foot clearance reads the feet's heights and speeds, which only the humanoid env measures (true values).
        self._foot_clearance = self.task.weights.foot_clearance != 0.0
        if self._foot_clearance and not hasattr(type(self.robot), "foot_height"):
            raise EnvError(f"`task.weights.foot_clearance` is {self.task.weights.foot_clearance} but "
                           f"{type(self.robot).__name__} has no foot_height / foot_speed; set the weight to 0.0")
        self.device = self.robot.device
        self.max_episode_length = self.task.episode_length_steps
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=self.device)
        self.default_pose = torch.tensor(self.robot.robot.config.default_joint_pos, dtype=torch.float32,
                                         device=self.device)
        self._gen = torch.Generator(device=self.device).manual_seed(config.seed)
        self.tracking = VelocityTask(self.task, n, self._gen, self.device)
        """The task on these envs: commands, reward timers, reward and failures of each step."""
        self.action = torch.zeros(n, nj, device=self.device)
        self.prev_action = torch.zeros(n, nj, device=self.device)
        self.prev_state: RobotState = self.robot.state(noisy=False)
        self.episode_return = torch.zeros(n, device=self.device)
        self._obs = self._observe()

    @property
    def command(self) -> torch.Tensor:
        """(num_envs, 3) the commanded base velocity, base frame (``tracking.command``)."""
        return self.tracking.command

    @property
    def timers(self) -> RewardTimers:
        """The reward timers (``tracking.timers``)."""
        return self.tracking.timers

    def joint_targets(self, action: torch.Tensor) -> torch.Tensor:
        """Joint position targets (rad) for policy actions. Shape: (num_envs, num_actions)."""
        return self.default_pose + self.cfg.action_scale * action

    def get_observations(self) -> TensorDict:
        return self._obs

    def _observe(self) -> TensorDict:
        obs = policy_observation(self.task, self.robot.state(), self.command, self.action)
        return TensorDict({"policy": obs}, batch_size=[self.num_envs], device=self.device)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Apply actions (num_envs, num_actions), score the step, reset finished envs; rsl_rl's return tuple."""
        self.prev_action = self.action
        self.action = actions.detach().clamp(-10.0, 10.0)
        self.robot.step(self.joint_targets(self.action))
        if getattr(self.robot.config, "record_substeps", False):  # before resets overwrite them; quadruped only
            self.last_substeps = {k: v.copy() for k, v in self.robot.substeps().items()}
        self.episode_length_buf += 1
        state = self.robot.state(noisy=False)
        feet = ({"foot_height_m": self.robot.foot_height, "foot_speed_mps": self.robot.foot_speed}
                if self._foot_clearance else {})
        reward, terms, terminated, truncated, why = self.tracking.step(
            state, self.prev_state, self.action, self.prev_action, self.episode_length_buf,
            base_contact=self.robot.bad_contact, **feet)
        terminated = terminated | self.robot.sim_warning
        truncated = truncated & ~terminated
        dones = terminated | truncated
        self.episode_return += reward
        extras = {"time_outs": truncated,
                  "log": {f"reward/{k}": v.mean().item() for k, v in terms.items()}
                  | {f"termination/{k}": v.float().mean().item() for k, v in why.items()}}
        self.last_terms, self.last_terminated, self.last_truncated = terms, terminated, truncated
        self.last_state = state  # the true state this step reached (resets below replace prev_state)
        self.prev_state = state
        if dones.any():
            self._reset(dones)
        resampled = self.tracking.advance(dones)
        if self.cfg.safe_commands and resampled.any():
            self._make_safe(resampled)
        self._obs = self._observe()
        return self._obs, reward, dones, extras

    def base_pose_w(self) -> torch.Tensor:
        """(num_envs, 3) planar base pose x, y (m) and yaw (rad) in the world frame."""
        pos = self.robot.base_pos_w
        return torch.stack([pos[:, 0], pos[:, 1], quat_yaw(self.robot.base_quat_w)], dim=1)

    def _make_safe(self, resampled: torch.Tensor) -> None:
        ids = resampled.nonzero().squeeze(-1)
        duration = self.tracking.command_steps_left[ids].float() * self.task.dt_s
        safe, _ = sample_safe_commands(self.task.commands, self.task.safe_commands, self.base_pose_w()[ids],
                                       duration, generator=self._gen)
        self.command[ids] = safe

    def _reset(self, mask: torch.Tensor) -> None:
        ids = mask.nonzero().squeeze(-1)
        self.robot.reset(ids)
        self.episode_length_buf[ids] = 0
        self.action[ids] = 0.0
        self.prev_action[ids] = 0.0
        self.tracking.reset(mask)
        self.episode_return[ids] = 0.0
        fresh = self.robot.state(noisy=False)
        self.prev_state = RobotState(**{k: torch.where(mask[:, None], getattr(fresh, k), v)
                                        for k, v in vars(self.prev_state).items() if v is not None})


def world_config(domain: str, *, num_envs: int, randomize: bool | str = False, seed: int = 0,
                 record_substeps: bool = False, safe_commands: bool | None = None,
                 device: str = "cpu") -> VelocityEnvConfig:
    """The quadruped world of a domain: ``sim`` (200 Hz physics, nominal or randomised: ``randomize`` as
    :func:`~rwmu_rl.envs.domains.sim_domain`) or ``real``.

    ``real`` is the fixed dynamics gap of :func:`rwmu_rl.envs.domains.real_domain`, simulated at 400 Hz
    (closer to the continuous world, and the rate its 400 Hz sensors are logged at), with the paper's
    safety-box command sampling unless ``safe_commands`` says otherwise.
    """
    from rwmu_rl.envs.domains import real_domain, sim_domain
    from rwmu_rl.robots.quadruped import QuadrupedModel

    if domain not in ("sim", "real"):
        raise ConfigError(f"`domain` must be 'sim' or 'real', got {domain!r}")
    real = domain == "real"
    robot = QuadrupedModel(timestep_s=0.0025, decimation=8) if real else QuadrupedModel()
    dyn = real_domain() if real else sim_domain(randomize=randomize)
    return VelocityEnvConfig(
        env=QuadrupedEnvConfig(num_envs=num_envs, robot=robot, domain=dyn, seed=seed, record_substeps=record_substeps,
                               device=device),
        seed=seed, safe_commands=real if safe_commands is None else safe_commands)


def g1_world_config(domain: str, *, num_envs: int, randomize: bool | str = False, seed: int = 0,
                    record_substeps: bool = False, safe_commands: bool | None = None,
                    device: str = "cpu") -> VelocityEnvConfig:
    """The Unitree G1 world of a domain, built as :func:`world_config` builds the quadruped's.

    ``sim``: 200 Hz physics, nominal or randomised (``sim_domain(randomize=True)``; its 1 m/s pushes, sized for the
    quadruped, are hard on a biped). ``real``: the G1's own fixed gap (``real_domain("unitree_g1")``: a 3.5 kg
    payload, joint friction and damping sized to its joints) at 400 Hz with safety-box commands; chosen, not
    measured on a G1. Actions are scaled by
    :data:`G1_ACTION_SCALE`; rewards are the paper's G1 column (``VelocityTaskConfig.unitree_g1()``).

    Raises:
        EnvError: ``domain`` is not ``sim`` or ``real``.
    """
    from rwmu_rl.envs.domains import real_domain, sim_domain
    from rwmu_rl.robots.humanoid import HumanoidModel

    if domain not in ("sim", "real"):
        raise EnvError(f"`domain` must be 'sim' or 'real', got {domain!r}")
    real = domain == "real"
    robot = HumanoidModel(timestep_s=0.0025, decimation=8) if real else HumanoidModel()
    dyn = real_domain("unitree_g1") if real else sim_domain(randomize=randomize)
    return VelocityEnvConfig(env=HumanoidEnvConfig(num_envs=num_envs, robot=robot, domain=dyn, seed=seed,
                                                   record_substeps=record_substeps, device=device),
                             task=VelocityTaskConfig.unitree_g1(), action_scale=G1_ACTION_SCALE, seed=seed,
                             safe_commands=real if safe_commands is None else safe_commands)


__all__ = ["G1_ACTION_SCALE", "ROBOT_ENVS", "VelocityEnv", "VelocityEnvConfig", "g1_world_config", "world_config"]
