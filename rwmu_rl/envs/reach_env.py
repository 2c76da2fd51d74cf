"""Reach-Franka in MuJoCo as an rsl_rl ``VecEnv``: ``num_envs`` arms stepped together, torch tensors out.

All envs live in one ``mujoco.batch.Batch`` (one state row per env, a thread pool across envs, no Python loop
over envs): one control step is one ``Batch.step`` of ``decimation`` physics steps that ends with the position
and velocity stages, so that the end-effector pose describes the new state. The policy acts in joint-offset
space: ``targets = default_pose + action_scale * action`` (rad), which is what the franka_reach profile logs as
``action``. Each env tracks a target end-effector pose, redrawn every ``resample_interval_s`` and at reset.
Episodes end by time-out only; resets happen inside :meth:`ReachEnv.step`, as rsl_rl expects.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import mujoco
import mujoco.batch
import numpy as np
import torch
from tensordict import TensorDict

from rwmu_rl.envs.batched import EnvError, env_indices
from rwmu_rl.robots.arm import ArmModel
from rwmu_rl.tasks.reach.config import ReachTaskConfig, TargetConfig
from rwmu_rl.tasks.reach.rewards import ReachState, compute_rewards, quat_canonical, quat_mul

logger = logging.getLogger(__name__)

_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
NUM_JOINTS = 7


@dataclass(kw_only=True)
class ReachEnvConfig:
    """A batch of arms, the reach task and how actions map to joint targets."""

    num_envs: int = 64
    """Number of arms stepped together."""
    robot: ArmModel = field(default_factory=ArmModel)
    """The arm model and its rates."""
    task: ReachTaskConfig = field(default_factory=ReachTaskConfig)
    """Reward weights, targets and episode length."""
    action_scale: float = 0.5
    """Joint target offset (rad) per unit of policy action (Isaac Lab's Franka reach setting)."""
    action_clip: float = 10.0
    """Actions are clipped to +-this before scaling."""
    reset_joint_noise_rad: float = 0.1
    """Reset joint angles are the default pose plus uniform noise in +-this (rad), within the joint limits."""
    device: str = "cpu"
    """Torch device of every tensor the env returns."""
    nthread: int = 1
    """Threads of the MuJoCo batch (0: all CPUs)."""
    seed: int = 0
    """Seed of the env's generator (reset noise, targets)."""

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise EnvError(f"`num_envs` must be >= 1, got {self.num_envs}")
        if self.nthread < 0:
            raise EnvError(f"`nthread` must be >= 0, got {self.nthread}")
        if self.reset_joint_noise_rad < 0:
            raise EnvError(f"`reset_joint_noise_rad` must be >= 0, got {self.reset_joint_noise_rad}")
        if abs(self.task.dt_s - self.robot.control_dt_s) > 1e-9:
            raise EnvError(f"`task.dt_s` must equal the robot's control period {self.robot.control_dt_s}, "
                           f"got {self.task.dt_s}")


def _axis_quat(axis: int, angle: torch.Tensor) -> torch.Tensor:
    """Rotations by ``angle`` (n,) rad about world axis 0, 1 or 2, as (n, 4) (x, y, z, w)."""
    quat = torch.zeros(angle.shape[0], 4, dtype=angle.dtype, device=angle.device)
    quat[:, axis] = torch.sin(angle / 2)
    quat[:, 3] = torch.cos(angle / 2)
    return quat


def sample_target_poses(cfg: TargetConfig, num_envs: int, *, generator: torch.Generator | None = None,
                        device: torch.device | str | None = None) -> torch.Tensor:
    """Draw target TCP poses: uniform in the box, pointing down, then tilted about world x, y and turned about z.

    q = R_z(yaw) R_y(tilt_y) R_x(tilt_x) R_x(pi), made sign-canonical in the tool-down hemisphere (the
    profile's ``quat_reference``), so that small tilts around the pointing-down pose keep continuous numbers.

    Returns:
        Position 3 (m, world) then quaternion 4 (x, y, z, w). Shape: (num_envs, 7).
    """
    ranges = (cfg.pos_x_range_m, cfg.pos_y_range_m, cfg.pos_z_range_m, cfg.tilt_range_rad, cfg.tilt_range_rad,
              cfg.yaw_range_rad)
    low = torch.tensor([r[0] for r in ranges], device=device)
    high = torch.tensor([r[1] for r in ranges], device=device)
    u = low + (high - low) * torch.rand(num_envs, 6, generator=generator, device=device)
    down = _axis_quat(0, torch.full((num_envs,), torch.pi, device=device))
    quat = quat_mul(_axis_quat(2, u[:, 5]), quat_mul(_axis_quat(1, u[:, 4]), quat_mul(_axis_quat(0, u[:, 3]), down)))
    return torch.cat([u[:, :3], quat_canonical(quat)], dim=-1)


class ReachEnv:
    """Batched Reach-Franka with rsl_rl's VecEnv interface.

    Attributes follow rsl_rl: ``num_envs``, ``num_actions``, ``max_episode_length``, ``episode_length_buf``
    (num_envs,), ``device``, ``cfg``. ``command`` (num_envs, 7) is the target pose (franka_reach
    ``observation.command``); :meth:`state` gives the arm's ``observation.state``. The policy observation is
    state 21, command 7 and last action 7. Tensors are float32 on ``cfg.device``.
    """

    def __init__(self, config: ReachEnvConfig) -> None:
        self.cfg = config
        self.robot = config.robot.compile()
        self.task = config.task
        self.num_envs = n = config.num_envs
        self.num_actions = NUM_JOINTS
        self.device = torch.device(config.device)
        self.decimation = config.robot.decimation
        self.max_episode_length = self.task.episode_length_steps
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=self.device)
        self._gen = torch.Generator().manual_seed(config.seed)
        self.batch = mujoco.batch.Batch(self.robot.model, n, nthread=config.nthread)
        self._qpos, self._qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._ctrl, self._xpos, self._xquat = self.batch.bind("ctrl"), self.batch.bind("xpos"), self.batch.bind("xquat")
        self._acts = self.robot.actuator_ids
        self.default_pose = torch.tensor(config.robot.default_joint_pos, dtype=torch.float32, device=self.device)
        self.action = torch.zeros(n, NUM_JOINTS, device=self.device)
        self.prev_action = torch.zeros(n, NUM_JOINTS, device=self.device)
        self.command = torch.zeros(n, 7, device=self.device)
        self.command_steps_left = torch.zeros(n, dtype=torch.long, device=self.device)
        self.sim_failed = torch.zeros(n, dtype=torch.bool, device=self.device)
        """(num_envs,) MuJoCo failed in the last step; those envs were reset."""
        everyone = torch.ones(n, dtype=torch.bool, device=self.device)
        self._reset(everyone)
        self._update_commands(everyone)
        self._obs = self._observe()

    # ---------------------------------------------------------------- rsl_rl VecEnv

    def get_observations(self) -> TensorDict:
        """The policy observation {"policy": (num_envs, 35)}: state 21, command 7, last action 7."""
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Apply actions (num_envs, 7), score the step, reset timed-out envs; rsl_rl's return tuple.

        Returns:
            observations, rewards (num_envs,), dones (num_envs,) bool, extras {"time_outs", "log"}.
        """
        if actions.shape != (self.num_envs, NUM_JOINTS):
            raise EnvError(f"actions must be ({self.num_envs}, {NUM_JOINTS}), got {tuple(actions.shape)}")
        self.prev_action = self.action
        self.action = actions.detach().to(self.device, torch.float32).clamp(-self.cfg.action_clip,
                                                                            self.cfg.action_clip)
        self._simulate(self.joint_targets(self.action))
        self.episode_length_buf += 1
        state = self.state()
        reward, terms = compute_rewards(self.task, state, self.command, self.action, self.prev_action)
        time_outs = self.episode_length_buf >= self.max_episode_length
        dones = time_outs | self.sim_failed
        extras = {"time_outs": time_outs,
                  "log": {f"reward/{k}": v.mean().item() for k, v in terms.items()}
                  | {"metric/position_error_m": (state.ee_pos_w - self.command[:, :3]).norm(dim=-1).mean().item(),
                     "termination/sim_failed": self.sim_failed.float().mean().item()}}
        self.last_state, self.last_terms = state, terms  # what this step reached, before resets replace it
        if dones.any():
            self._reset(dones)
        self._update_commands(dones)
        self._obs = self._observe()
        return self._obs, reward, dones, extras

    # ---------------------------------------------------------------- state

    def joint_targets(self, action: torch.Tensor) -> torch.Tensor:
        """Joint position targets (rad) for policy actions. Shape: (num_envs, 7)."""
        return self.default_pose + self.cfg.action_scale * action

    def state(self) -> ReachState:
        """The arms' true state after the last step or reset, franka_reach layout; fields (num_envs, dim)."""
        r = self.robot
        xquat = self._xquat[:, r.ee_body_id]  # MuJoCo's (w, x, y, z)
        quat = torch.from_numpy(xquat[:, [1, 2, 3, 0]])  # fancy indexing copies
        return ReachState(joint_pos=self._t(self._qpos[:, r.qpos_adr]), joint_vel=self._t(self._qvel[:, r.dof_adr]),
                          ee_pos_w=self._t(self._xpos[:, r.ee_body_id]), ee_quat_w=self._t(quat_canonical(quat)))

    def set_joint_state(self, env_ids: torch.Tensor | None = None, *, joint_pos: torch.Tensor | None = None,
                        joint_vel: torch.Tensor | None = None) -> None:
        """Overwrite joint angles (k, 7) rad and/or velocities (k, 7) rad/s of envs, profile order."""
        ids = self._ids(env_ids)
        if joint_pos is not None:
            self._qpos[ids[:, None], self.robot.qpos_adr] = joint_pos.detach().cpu().double().numpy()
        if joint_vel is not None:
            self._qvel[ids[:, None], self.robot.dof_adr] = joint_vel.detach().cpu().double().numpy()
        self.batch.forward(ids, stage=_VEL)
        self._obs = self._observe()

    # ---------------------------------------------------------------- internals

    def _simulate(self, joint_pos_targets: torch.Tensor) -> None:
        self._ctrl[:, self._acts] = joint_pos_targets.detach().cpu().double().numpy()
        self.sim_failed = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        try:
            self.batch.step(nstep=self.decimation, stage=_VEL)
        except mujoco.batch.SimulationError as err:  # those envs kept their state; reset them
            logger.warning("%s", err)
            self.sim_failed[torch.as_tensor(np.asarray(err.ids), dtype=torch.long)] = True

    def _reset(self, mask: torch.Tensor) -> None:
        ids = mask.nonzero().squeeze(-1).cpu().numpy()
        r, k = self.robot, len(ids)
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        noise = self.cfg.reset_joint_noise_rad * (2 * torch.rand(k, NUM_JOINTS, generator=self._gen,
                                                                 dtype=torch.float64) - 1)
        joint_pos = np.clip(np.asarray(r.config.default_joint_pos) + noise.numpy(), r.joint_range[:, 0],
                            r.joint_range[:, 1])
        self._qpos[ids[:, None], r.qpos_adr] = joint_pos
        self._qvel[ids] = 0.0
        self._ctrl[ids[:, None], self._acts] = np.asarray(r.config.default_joint_pos)
        self.batch.forward(ids, stage=_VEL)
        self.episode_length_buf[mask] = 0
        self.action[mask] = 0.0
        self.prev_action[mask] = 0.0

    def _update_commands(self, force: torch.Tensor) -> None:
        """Count one step down; redraw the targets whose time is up or that ``force`` (num_envs,) asks for.

        Targets are drawn for every env on every call, so the draws do not depend on which envs resample.
        """
        self.command_steps_left -= 1
        resample = (self.command_steps_left <= 0) | force
        fresh = sample_target_poses(self.task.targets, self.num_envs, generator=self._gen).to(self.device)
        self.command = torch.where(resample[:, None], fresh, self.command)
        self.command_steps_left[resample] = self.task.resample_interval_steps

    def _observe(self) -> TensorDict:
        obs = torch.cat([self.state().join(), self.command, self.action], dim=-1)
        return TensorDict({"policy": obs}, batch_size=[self.num_envs], device=self.device)

    def _ids(self, env_ids: torch.Tensor | None) -> np.ndarray:
        return env_indices(env_ids, self.num_envs)

    def _t(self, array: np.ndarray | torch.Tensor) -> torch.Tensor:
        # np.array copies: bound MuJoCo arrays are read-only views that the next call overwrites.
        tensor = torch.from_numpy(np.array(array)) if not isinstance(array, torch.Tensor) else array
        return tensor.to(self.device, torch.float32)


__all__ = ["ReachEnv", "ReachEnvConfig", "sample_target_poses"]
