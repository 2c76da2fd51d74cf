"""A batched MuJoCo humanoid environment: ``num_envs`` G1-like robots stepped together, torch tensors out.

The humanoid counterpart of :class:`~rwmu_rl.envs.batched.QuadrupedEnv`, built the same way: one
``mujoco.batch.Batch`` (one state row per env, a thread pool across envs, no Python loop over envs); one control
step is one ``Batch.rollout`` of ``decimation`` physics steps recording contact sensors and actuator torques,
then a position/velocity ``forward``. The :class:`DomainConfig` applies as for the quadruped (friction, mass
added to the pelvis, motor strength, joint friction and damping, latency, sensor noise, pushes); its presets'
numbers were chosen for the 50 kg quadruped (``real_domain()`` adds 5 kg: 15 % of this robot).

Beyond the profile's ``observation.state`` (:meth:`HumanoidEnv.state`) it gives the 30 privileged dimensions
(:meth:`HumanoidEnv.privileged`). Rewards, commands and terminations belong to the task.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields

import mujoco
import mujoco.batch
import numpy as np
import torch

from rwmu_rl.envs.batched import DomainEnv, EnvError, env_indices, quat_rotate_inverse
from rwmu_rl.envs.domains import DomainConfig, DomainSample, sample_domain, sim_domain
from rwmu_rl.robots.humanoid import HumanoidModel
from rwmu_rl.tasks.state import RobotState

logger = logging.getLogger(__name__)

_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
_GRAVITY_W = (0.0, 0.0, -1.0)


@dataclass(kw_only=True)
class HumanoidEnvConfig:
    """A batch of humanoids: the robot, its dynamics domain and the batch layout."""

    num_envs: int = 64
    """Number of robots stepped together."""
    robot: HumanoidModel = field(default_factory=HumanoidModel)
    """The robot model, its pose and gains."""
    domain: DomainConfig = field(default_factory=sim_domain)
    """Dynamics and sensing parameters (``sim_domain()``, ``sim_domain(randomize=True)``, ``real_domain()``)."""
    device: str = "cpu"
    """Torch device of every tensor the env returns."""
    nthread: int = 2
    """Threads of the MuJoCo batch (0: all CPUs)."""
    reset_joint_noise_rad: float = 0.05
    """Reset joint angles are the default pose plus uniform noise in +-this (rad)."""
    seed: int = 0
    """Seed of the env's generator (reset noise, domain draws, sensor noise, pushes)."""

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise EnvError(f"`num_envs` must be >= 1, got {self.num_envs}")
        if self.nthread < 0:
            raise EnvError(f"`nthread` must be >= 0, got {self.nthread}")
        if self.reset_joint_noise_rad < 0:
            raise EnvError(f"`reset_joint_noise_rad` must be >= 0, got {self.reset_joint_noise_rad}")


class HumanoidEnv(DomainEnv):
    """``num_envs`` humanoids on a flat floor, PD position targets in, :class:`RobotState` out.

    Tensors are float32 on ``config.device``; joints and contacts follow the ``unitree_g1`` profile's order;
    feet are (left, right); ``(w, x, y, z)`` quaternions as MuJoCo writes them. Call :meth:`reset` on the envs a
    task terminates; nothing resets by itself.
    """

    def __init__(self, config: HumanoidEnvConfig) -> None:
        self.config = config
        self.robot = config.robot.compile()
        self.num_envs = n = config.num_envs
        self.num_joints = nj = self.robot.num_joints
        self.decimation = config.robot.decimation
        self.control_dt_s = config.robot.control_dt_s
        self.device = torch.device(config.device)
        self._gen = torch.Generator().manual_seed(config.seed)
        model = self._model = self.robot.model
        self.batch = mujoco.batch.Batch(model, n, nthread=config.nthread)
        self._qpos, self._qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._ctrl, self._sensordata = self.batch.bind("ctrl"), self.batch.bind("sensordata")
        self._geom_xpos, self._geom_xmat = self.batch.bind("geom_xpos"), self.batch.bind("geom_xmat")
        self._records = {"sensordata": np.zeros((n, self.decimation, model.nsensordata)),
                         "qfrc_actuator": np.zeros((n, self.decimation, model.nv))}
        self._sole_half_size = model.geom_size[self.robot.foot_geom_ids]  # (2, 3) box half sizes
        self._expand_domain_fields()
        self._latency = np.zeros(n, dtype=np.int64)
        self._targets = np.zeros((n, config.domain.max_latency_steps + 1, nj))
        """Target history, newest first: (num_envs, max_latency + 1, 29)."""
        self._noise = {f: torch.zeros(n, 3 if f.startswith(("base", "proj")) else nj, dtype=torch.float64)
                       for f in config.domain.noise_std}
        self._step_count = np.zeros(n, dtype=np.int64)
        self._warnings = np.zeros(n, dtype=np.int64)
        self.sim_warning = torch.zeros(n, dtype=torch.bool, device=self.device)
        """(num_envs,) MuJoCo warned (e.g. unstable, auto-reset) or failed in the last step; reset these envs."""
        self._foot_pos_prev = np.zeros((n, 2, 3))
        self.domain_params: DomainSample = sample_domain(config.domain, n, self._gen)
        """This episode's domain draw per env, (num_envs,) each."""
        self.reset()

    # ---------------------------------------------------------------- API

    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Reset envs to the standing pose with small random joint offsets and a fresh domain draw.

        Args:
            env_ids: (k,) indices (or a (num_envs,) bool mask) of the envs to reset; None: all.
        """
        ids = env_indices(env_ids, self.num_envs)
        if len(ids) == 0:
            return
        r, k = self.robot, len(ids)
        sample = sample_domain(self.config.domain, k, self._gen)
        for f in fields(DomainSample):
            full, part = getattr(self.domain_params, f.name), getattr(sample, f.name)
            if full is not None:
                full[torch.from_numpy(ids)] = part
        self._apply_domain(ids, sample)
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        unit = 2 * torch.rand(k, self.num_joints, generator=self._gen, dtype=torch.float64) - 1
        qpos = np.tile(r.default_qpos, (k, 1))
        qpos[:, r.qpos_adr] += self.config.reset_joint_noise_rad * unit.numpy()
        self._qpos[ids] = qpos
        self._qvel[ids] = 0.0
        default = np.asarray(r.config.default_joint_pos)
        self._ctrl[ids[:, None], r.actuator_ids] = default
        self._targets[ids] = default
        self._step_count[ids] = 0
        self._records["qfrc_actuator"][ids] = 0.0
        self.sim_warning[torch.from_numpy(ids).to(self.device)] = False
        self._draw_noise(ids)
        self.batch.forward(ids, stage=_VEL)
        self._records["sensordata"][ids] = self._sensordata[ids][:, None]
        self._foot_pos_prev[ids] = self._geom_xpos[ids][:, r.foot_geom_ids]
        self._warnings[ids] = self.batch.warning[ids, :, 1].sum(axis=1)
        self._update()

    def step(self, joint_pos_targets: torch.Tensor) -> None:
        """Advance every env by one control step (``decimation`` physics steps) under PD position targets.

        Args:
            joint_pos_targets: (num_envs, 29) joint angle targets (rad), profile joint order. With latency L
                (``domain_params.latency_steps``) the actuators get the targets sent L steps ago.

        Raises:
            EnvError: the targets have the wrong shape.
        """
        shape = (self.num_envs, self.num_joints)
        if tuple(joint_pos_targets.shape) != shape:
            raise EnvError(f"joint_pos_targets must be {shape}, got {tuple(joint_pos_targets.shape)}")
        self._targets[:, 1:] = self._targets[:, :-1]
        self._targets[:, 0] = joint_pos_targets.detach().to("cpu", torch.float64).numpy()
        self._ctrl[:, self.robot.actuator_ids] = self._targets[np.arange(self.num_envs), self._latency]
        self._push()
        self._foot_pos_prev[:] = self._geom_xpos[:, self.robot.foot_geom_ids]
        failed = np.zeros(self.num_envs, dtype=bool)
        try:
            self.batch.rollout(self.decimation, record=tuple(self._records), out=self._records)
        except mujoco.batch.SimulationError as err:  # those envs kept their state; flag them for a reset
            logger.warning("%s", err)
            failed[err.ids] = True
        self._step_count += 1
        self.batch.forward(None, stage=_VEL)
        warnings = self.batch.warning[:, :, 1].sum(axis=1).astype(np.int64)
        self.sim_warning = torch.from_numpy((warnings > self._warnings) | failed).to(self.device)
        self._warnings = warnings
        self._draw_noise(np.arange(self.num_envs))
        self._update()

    def state(self, *, noisy: bool = True) -> RobotState:
        """The robots' proprioceptive state after the last step or reset.

        Shapes: base_lin_vel_b, base_ang_vel_b, projected_gravity_b (num_envs, 3); joint_pos, joint_vel,
        joint_torque (num_envs, 29); contacts (num_envs, 26), 0/1, any floor contact during the last control step.

        Args:
            noisy: add this step's sensor noise (the domain's ``noise_*``); False: the true state.
        """
        if not noisy:
            return self._state
        return RobotState(**{f.name: self._noisy(f.name) for f in fields(RobotState)})

    def privileged(self) -> torch.Tensor:
        """The profile's ``observation.privileged``: contacts 26, foot heights 2, foot speeds 2 (true values).

        Returns:
            (num_envs, 30): :attr:`RobotState.contacts`, then ``foot_height`` (left, right, m) and
            ``foot_speed`` (left, right, m/s).
        """
        return torch.cat([self._state.contacts, self.foot_height, self.foot_speed], dim=-1)

    # ---------------------------------------------------------------- extra state (true, never noisy)

    @property
    def base_pos_w(self) -> torch.Tensor:
        """(num_envs, 3) pelvis position, world (m)."""
        q = self.robot.root_qpos_adr
        return self._t(self._qpos[:, q:q + 3])

    @property
    def base_quat_w(self) -> torch.Tensor:
        """(num_envs, 4) pelvis orientation quaternion (w, x, y, z), body to world, as MuJoCo."""
        q = self.robot.root_qpos_adr
        return self._t(self._qpos[:, q + 3:q + 7])

    @property
    def base_height(self) -> torch.Tensor:
        """(num_envs,) pelvis height above the flat floor (m)."""
        return self.base_pos_w[:, 2]

    @property
    def base_lin_vel_w(self) -> torch.Tensor:
        """(num_envs, 3) pelvis linear velocity, world (m/s)."""
        v = self.robot.root_dof_adr
        return self._t(self._qvel[:, v:v + 3])

    @property
    def foot_pos_w(self) -> torch.Tensor:
        """(num_envs, 2, 3) sole box centres, left and right, world (m)."""
        return self._t(self._geom_xpos[:, self.robot.foot_geom_ids])

    @property
    def foot_vel_w(self) -> torch.Tensor:
        """(num_envs, 2, 3) sole velocities over the last control step (finite difference), world (m/s)."""
        return self._t((self._geom_xpos[:, self.robot.foot_geom_ids] - self._foot_pos_prev) / self.control_dt_s)

    @property
    def foot_height(self) -> torch.Tensor:
        """(num_envs, 2) height of each sole's lowest corner above the floor (m); slightly < 0 when pressed in."""
        ids = self.robot.foot_geom_ids
        rot_z = self._geom_xmat[:, ids, 6:9]  # third row of the box's rotation: world z of its axes
        # Lowest corner: centre z minus sum_j |R_zj| * half_size_j.
        return self._t(self._geom_xpos[:, ids, 2] - (np.abs(rot_z) * self._sole_half_size).sum(axis=-1))

    @property
    def foot_speed(self) -> torch.Tensor:
        """(num_envs, 2) horizontal speed of each sole over the last control step (m/s)."""
        return torch.linalg.vector_norm(self.foot_vel_w[..., :2], dim=-1)

    @property
    def foot_contacts(self) -> torch.Tensor:
        """(num_envs, 2) 0/1, each foot touched the floor during the last control step (left, right)."""
        return self._t((self._records["sensordata"][:, :, self.robot.foot_contact_adr] > 0).any(axis=1))

    @property
    def bad_contact(self) -> torch.Tensor:
        """(num_envs,) bool: the pelvis or the torso touched the floor during the last control step."""
        adr = self.robot.contact_adr[self.robot.bad_contact_ids]
        return torch.from_numpy((self._records["sensordata"][:, :, adr] > 0).any(axis=(1, 2))).to(self.device)

    @property
    def joint_pos_targets_applied(self) -> torch.Tensor:
        """(num_envs, 29) the targets the actuators track now (after latency), profile order (rad)."""
        return self._t(self._ctrl[:, self.robot.actuator_ids])

    @property
    def step_count(self) -> torch.Tensor:
        """(num_envs,) int64 control steps since each env's reset."""
        return torch.from_numpy(self._step_count.copy()).to(self.device)

    # ---------------------------------------------------------------- internals

    def _update(self) -> None:
        """Recompute the cached true state from the batch's arrays."""
        r = self.robot
        qpos, qvel = torch.from_numpy(self._qpos), torch.from_numpy(self._qvel)
        quat = qpos[:, r.root_qpos_adr + 3:r.root_qpos_adr + 7]
        lin_vel_w = qvel[:, r.root_dof_adr:r.root_dof_adr + 3]
        gravity_w = torch.tensor(_GRAVITY_W, dtype=torch.float64).expand(self.num_envs, 3)
        contacts = (self._records["sensordata"][:, :, r.contact_adr] > 0).any(axis=1)
        self._state = RobotState(
            base_lin_vel_b=self._t(quat_rotate_inverse(quat, lin_vel_w)),
            base_ang_vel_b=self._t(qvel[:, r.root_dof_adr + 3:r.root_dof_adr + 6]),  # free joint: body frame
            projected_gravity_b=self._t(quat_rotate_inverse(quat, gravity_w)),
            joint_pos=self._t(qpos[:, r.qpos_adr]), joint_vel=self._t(qvel[:, r.dof_adr]),
            joint_torque=self._t(self._records["qfrc_actuator"][:, -1, r.dof_adr]),  # the last physics step's
            contacts=self._t(contacts),
        )

    def _t(self, array: np.ndarray | torch.Tensor) -> torch.Tensor:
        tensor = torch.from_numpy(np.asarray(array)) if not isinstance(array, torch.Tensor) else array
        return tensor.to(self.device, torch.float32)


__all__ = ["HumanoidEnv", "HumanoidEnvConfig"]
