"""Reach-Franka in MuJoCo as an rsl_rl ``VecEnv``: ``num_envs`` arms stepped together, torch tensors out.

All envs live in one ``mujoco.batch.Batch`` (one state row per env, a thread pool across envs, no Python loop
over envs): one control step is one ``Batch.step`` of ``decimation`` physics steps that ends with the position
and velocity stages, so that the end-effector pose describes the new state. The policy acts in joint-offset
space: ``targets = default_pose + action_scale * action`` (rad), which is what the franka_reach profile logs as
``action``. Each env tracks a target end-effector pose, redrawn every ``resample_interval_s`` and at reset.
Episodes end by time-out only; resets happen inside :meth:`ReachEnv.step`, as rsl_rl expects.

Dynamics follow a :class:`~rwmu_rl.envs.domains.DomainConfig` (the arm's presets in :mod:`rwmu_rl.envs.arm_domains`:
nominal ``sim`` by default; randomised ``sim``; the fixed ``real`` gap): payload (``added_mass_kg`` at the hand), friction, damping and motor strength are per-env model fields
(``Batch.expand``) written at reset, latency is a ring buffer of targets, and sensor noise is added to the state
the policy observes. Rewards always score the true state.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields

import mujoco
import mujoco.batch
import numpy as np
import torch
from tensordict import TensorDict

from rwmu_rl.envs.arm_domains import arm_sim_domain, make_arm_domain
from rwmu_rl.envs.domain_env import LatencyBuffer, env_indices, expand_domain_fields, write_joint_dynamics
from rwmu_rl.envs.domains import DomainConfig, DomainSample, sample_domain
from rwmu_rl.errors import EnvError
from rwmu_rl.quat import from_mujoco, quat_canonical
from rwmu_rl.robots.arm import ArmModel
from rwmu_rl.tasks.curriculum import ForwardsPenaltyScale
from rwmu_rl.tasks.reach.config import ReachTaskConfig
from rwmu_rl.tasks.reach.rewards import TOOL_DOWN, ReachState
from rwmu_rl.tasks.reach.task import ReachTask

logger = logging.getLogger(__name__)

_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
_POS = mujoco.mjtStage.mjSTAGE_POS.value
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
    domain: DomainConfig = field(default_factory=arm_sim_domain)
    """Dynamics and sensing (``arm_sim_domain()``, ``arm_sim_domain(randomize=True)``, ``arm_real_domain()``)."""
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
    """Seed of the env's generators (reset noise and targets; domain draws and sensor noise on a second one)."""
    record_substeps: bool = False
    """Also keep the true state after every physics step (for logging sensors faster than control)."""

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


class ReachEnv(ForwardsPenaltyScale):
    """Batched Reach-Franka with rsl_rl's VecEnv interface.

    Attributes follow rsl_rl: ``num_envs``, ``num_actions``, ``max_episode_length``, ``episode_length_buf``
    (num_envs,), ``device``, ``cfg``. ``command`` (num_envs, 7) is the target pose (franka_reach
    ``observation.command``); :meth:`state` gives the arm's true ``observation.state``, :meth:`observed_state`
    what its sensors report. The policy observation is observed state 21, command 7 and last action 7. Tensors
    are float32 on ``cfg.device``.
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
        # Domain draws and sensor noise on their own stream: targets and reset poses do not depend on the domain.
        self._domain_gen = torch.Generator().manual_seed(config.seed + 1)
        self.batch = mujoco.batch.Batch(self.robot.model, n, nthread=config.nthread)
        self._qpos, self._qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._ctrl, self._xpos, self._xquat = self.batch.bind("ctrl"), self.batch.bind("xpos"), self.batch.bind("xquat")
        self._acts = self.robot.actuator_ids
        self._payload_body = _mass_body(self.robot.model, self.robot.ee_body_id)
        self._fields, self._nominal = expand_domain_fields(self.batch, self.robot.model, config.domain,
                                                          with_mass=("body_gravcomp",))
        self._latency = LatencyBuffer(n, NUM_JOINTS, config.domain.max_latency_steps)
        self.domain_params: DomainSample = sample_domain(config.domain, n, self._domain_gen)
        """This episode's domain draw per env, (num_envs,) each."""
        config.domain.check_noise_fields({f.name for f in fields(ReachState)}, "arm")
        self._noise = {k: torch.zeros(n, 4 if k == "ee_quat_w" else 3 if k == "ee_pos_w" else NUM_JOINTS)
                       for k in config.domain.noise_std}
        if config.record_substeps:
            self._records = {name: np.zeros((n, self.decimation, dim)) for name, dim in
                             (("qpos", self.robot.model.nq), ("qvel", self.robot.model.nv),
                              ("qfrc_actuator", self.robot.model.nv))}
            # Forward kinematics of every recorded physics step: one row per (env, substep).
            self._fk = mujoco.batch.Batch(self.robot.model, n * self.decimation, nthread=config.nthread)
            self._fk_qpos, self._fk_xpos, self._fk_xquat = (self._fk.bind(k) for k in ("qpos", "xpos", "xquat"))
        self.default_pose = torch.tensor(config.robot.default_joint_pos, dtype=torch.float32, device=self.device)
        self.action = torch.zeros(n, NUM_JOINTS, device=self.device)
        self.prev_action = torch.zeros(n, NUM_JOINTS, device=self.device)
        self.tracking = ReachTask(self.task, n, self._gen, self.device)
        """The task on these envs: targets, their timers, and each step's reward."""
        self.sim_failed = torch.zeros(n, dtype=torch.bool, device=self.device)
        """(num_envs,) MuJoCo failed in the last step; those envs were reset."""
        everyone = torch.ones(n, dtype=torch.bool, device=self.device)
        self._reset(everyone)
        self.tracking.advance(everyone)
        self._obs = self._observe()

    # ---------------------------------------------------------------- rsl_rl VecEnv

    def get_observations(self) -> TensorDict:
        """The policy observation {"policy": (num_envs, 35)}: observed state 21, command 7, last action 7."""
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
        reward, terms = self.tracking.step(state, self.action, self.prev_action)
        time_outs = self.episode_length_buf >= self.max_episode_length
        dones = time_outs | self.sim_failed
        extras = {"time_outs": time_outs,
                  "log": {f"reward/{k}": v.mean().item() for k, v in terms.items()}
                  | {"metric/position_error_m": (state.ee_pos_w - self.command[:, :3]).norm(dim=-1).mean().item(),
                     "termination/sim_failed": self.sim_failed.float().mean().item()}}
        self.last_state, self.last_terms = state, terms  # what this step reached, before resets replace it
        if dones.any():
            self._reset(dones)
        self.tracking.advance(dones)
        self._obs = self._observe()
        return self._obs, reward, dones, extras

    # ---------------------------------------------------------------- state

    @property
    def command(self) -> torch.Tensor:
        """(num_envs, 7) the target TCP poses (``tracking.command``)."""
        return self.tracking.command

    def joint_targets(self, action: torch.Tensor) -> torch.Tensor:
        """Joint position targets (rad) for policy actions. Shape: (num_envs, 7)."""
        return self.default_pose + self.cfg.action_scale * action

    def state(self) -> ReachState:
        """The arms' true state after the last step or reset, franka_reach layout; fields (num_envs, dim)."""
        r = self.robot
        return _reach_state(self._qpos[:, r.qpos_adr], self._qvel[:, r.dof_adr], self._xpos[:, r.ee_body_id],
                            self._xquat[:, r.ee_body_id], self.device)

    def observed_state(self) -> ReachState:
        """What the arms' sensors report: :meth:`state` plus this step's sensor noise (the domain's ``noise_*``).

        The quaternion stays a unit, sign-canonical quaternion. Fields (num_envs, dim).
        """
        true = self.state()
        std = self.cfg.domain.noise_std
        if not any(std.values()):
            return true
        noisy = {k: v + self._noise[k].to(self.device) if std.get(k) else v for k, v in vars(true).items()}
        noisy["ee_quat_w"] = quat_canonical(noisy["ee_quat_w"] / noisy["ee_quat_w"].norm(dim=-1, keepdim=True),
                                           TOOL_DOWN)
        return ReachState(**noisy)

    def substeps(self) -> dict[str, np.ndarray]:
        """The true state after each physics step of the last control step (needs ``record_substeps``).

        The end-effector pose is the forward kinematics of each recorded ``qpos``, so the last substep equals
        :meth:`state` before any reset.

        Returns:
            float64 arrays (num_envs, decimation, dim): ``joint_pos``, ``joint_vel``, ``joint_torque`` (profile
            order), ``ee_pos_w`` and ``ee_quat_w`` ((x, y, z, w), sign-canonical in the tool-down hemisphere).
        """
        if not self.cfg.record_substeps:
            raise EnvError("substeps() needs ReachEnvConfig(record_substeps=True)")
        return self._substeps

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

    # ---------------------------------------------------------------- domain

    def _apply_domain(self, ids: np.ndarray, sample: DomainSample) -> None:
        """Write one domain draw into the per-env model fields of envs ``ids``."""
        f, nom, acts, dofs = self._fields, self._nominal, self._acts, self.robot.dof_adr
        if "body_mass" in f:
            b = self._payload_body
            mass = nom["body_mass"][b] + sample.added_mass_kg.numpy()
            f["body_mass"][ids, b] = mass
            # Compensate the link's own mass only: the payload is a load the controller does not know of.
            f["body_gravcomp"][ids, b] = nom["body_gravcomp"][b] * nom["body_mass"][b] / mass
            self.batch.set_const(ids)  # body_mass and body_gravcomp feed mj_setConst
        write_joint_dynamics(f, nom, ids, acts, dofs, sample)
        self._latency.steps[ids] = sample.latency_steps.numpy()

    # ---------------------------------------------------------------- internals

    def _simulate(self, joint_pos_targets: torch.Tensor) -> None:
        self._ctrl[:, self._acts] = self._latency.send(joint_pos_targets.detach().cpu().double().numpy())
        self.sim_failed = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        try:
            if self.cfg.record_substeps:
                self.batch.rollout(self.decimation, record=tuple(self._records), out=self._records)
            else:
                self.batch.step(nstep=self.decimation, stage=_VEL)
        except mujoco.batch.SimulationError as err:  # those envs kept their state; reset them
            logger.warning("%s", err)
            self.sim_failed[torch.as_tensor(np.asarray(err.ids), dtype=torch.long)] = True
        if self.cfg.record_substeps:
            self.batch.forward(None, stage=_VEL)  # rollout leaves positions at the last substep's start
            self._substeps = self._record_substeps()

    def _record_substeps(self) -> dict[str, np.ndarray]:
        """Joint states and forward-kinematics end-effector poses of every recorded physics step."""
        r, n, dec = self.robot, self.num_envs, self.decimation
        rec = self._records
        self._fk_qpos[:] = rec["qpos"].reshape(n * dec, -1)
        self._fk.forward(None, stage=_POS)
        xpos = self._fk_xpos[:, r.ee_body_id].reshape(n, dec, 3)
        xquat = from_mujoco(self._fk_xquat[:, r.ee_body_id])
        quat = quat_canonical(torch.from_numpy(xquat), TOOL_DOWN).numpy().reshape(n, dec, 4)
        return {"joint_pos": rec["qpos"][:, :, r.qpos_adr].copy(), "joint_vel": rec["qvel"][:, :, r.dof_adr].copy(),
                "joint_torque": rec["qfrc_actuator"][:, :, r.dof_adr].copy(), "ee_pos_w": np.array(xpos),
                "ee_quat_w": quat}

    def _reset(self, mask: torch.Tensor) -> None:
        ids = mask.nonzero().squeeze(-1).cpu().numpy()
        r, k = self.robot, len(ids)
        sample = sample_domain(self.cfg.domain, k, self._domain_gen)
        for name, part in vars(sample).items():
            if part is not None:
                getattr(self.domain_params, name)[torch.from_numpy(ids)] = part
        self._apply_domain(ids, sample)
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        noise = self.cfg.reset_joint_noise_rad * (2 * torch.rand(k, NUM_JOINTS, generator=self._gen,
                                                                 dtype=torch.float64) - 1)
        joint_pos = np.clip(np.asarray(r.config.default_joint_pos) + noise.numpy(), r.joint_range[:, 0],
                            r.joint_range[:, 1])
        self._qpos[ids[:, None], r.qpos_adr] = joint_pos
        self._qvel[ids] = 0.0
        default = np.asarray(r.config.default_joint_pos)
        self._ctrl[ids[:, None], self._acts] = default
        self._latency.hold(ids, default)
        self.batch.forward(ids, stage=_VEL)
        self.episode_length_buf[mask] = 0
        self.action[mask] = 0.0
        self.prev_action[mask] = 0.0

    def _observe(self) -> TensorDict:
        for name, std in self.cfg.domain.noise_std.items():  # one fresh sensor-noise draw per observation
            if std > 0:
                buf = self._noise[name]
                buf[:] = std * torch.randn(buf.shape, generator=self._domain_gen)
        obs = torch.cat([self.observed_state().join(), self.command, self.action], dim=-1)
        return TensorDict({"policy": obs}, batch_size=[self.num_envs], device=self.device)

    def _ids(self, env_ids: torch.Tensor | None) -> np.ndarray:
        return env_indices(env_ids, self.num_envs)


def _reach_state(joint_pos: np.ndarray, joint_vel: np.ndarray, ee_pos_w: np.ndarray, ee_xquat_wxyz: np.ndarray,
                 device: torch.device) -> ReachState:
    """A :class:`ReachState` from MuJoCo's float64 arrays; the quaternion comes as MuJoCo's (w, x, y, z)."""

    def t(array: np.ndarray | torch.Tensor) -> torch.Tensor:
        # np.array copies: bound MuJoCo arrays are read-only views that the next call overwrites.
        tensor = torch.from_numpy(np.array(array)) if not isinstance(array, torch.Tensor) else array
        return tensor.to(device, torch.float32)

    quat = quat_canonical(torch.from_numpy(from_mujoco(ee_xquat_wxyz)), TOOL_DOWN)
    return ReachState(joint_pos=t(joint_pos), joint_vel=t(joint_vel), ee_pos_w=t(ee_pos_w), ee_quat_w=t(quat))


def _mass_body(model: mujoco.MjModel, body: int) -> int:
    """The nearest body at or above ``body`` that has mass (the TCP frame is massless; its hand carries it)."""
    while model.body_mass[body] == 0 and body > 0:
        body = int(model.body_parentid[body])
    return body


def reach_world_config(domain: str, *, num_envs: int, randomize: bool | str = False, seed: int = 0,
                       record_substeps: bool = False, **kwargs) -> ReachEnvConfig:
    """The arm's world of a domain: ``sim`` (nominal or randomised) or ``real`` (the fixed gap of
    :mod:`rwmu_rl.envs.arm_domains`); both at the model's 500 Hz physics.

    Raises:
        DomainError: ``domain`` is not ``sim`` or ``real``, or ``randomize`` is asked of ``real``.
    """
    return ReachEnvConfig(num_envs=num_envs, domain=make_arm_domain(domain, randomize=randomize), seed=seed,
                          record_substeps=record_substeps, **kwargs)


__all__ = ["ReachEnv", "ReachEnvConfig", "reach_world_config"]
