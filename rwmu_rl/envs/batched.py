"""Batched MuJoCo legged robots (the quadruped, the humanoid): ``num_envs`` robots stepped together, torch out.

All envs live in one ``mujoco.batch.Batch`` (one state row per env, a thread pool across envs, no Python loop
over envs). One control step is one ``Batch.rollout`` of ``decimation`` physics steps, recording the contact
sensors and actuator torques after every physics step, then a position/velocity ``forward`` so that positions
and contacts describe the new state. Per-env dynamics (friction, mass, motor strength, joint friction and
damping) are per-simulation model fields (``Batch.expand``), written at reset from the :class:`DomainConfig`;
actuator latency is a ring buffer of targets, sensor noise is added to the observed state.

The env is physics and sensing only; rewards, commands and terminations belong to the task, which reads
:meth:`LeggedEnv.state` and the properties below. :class:`LeggedEnv` holds all of it for any compiled robot
(``actuator_ids``, ``qpos_adr``, ``dof_adr``, ``contact_adr``, ``bad_contact_adr``, ``foot_geom_ids``, the free
joint's addresses, ``default_qpos``); :class:`QuadrupedEnv` and :class:`~rwmu_rl.envs.humanoid_env.HumanoidEnv`
name their robot and add what is their own.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields
from typing import Any

import mujoco
import mujoco.batch
import numpy as np
import torch

from rwmu_rl.envs.domain_env import DomainEnv, LatencyBuffer, env_indices
from rwmu_rl.envs.domains import DomainConfig, DomainSample, sample_domain, sim_domain
from rwmu_rl.errors import EnvError
from rwmu_rl.quat import from_mujoco, quat_rotate_inverse, to_mujoco
from rwmu_rl.robots.quadruped import QuadrupedModel
from rwmu_rl.tasks.state import RobotState

logger = logging.getLogger(__name__)

_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
_GRAVITY_W = (0.0, 0.0, -1.0)


@dataclass(kw_only=True)
class LeggedEnvConfig:
    """A batch of legged robots: the robot, its dynamics domain and the batch layout."""

    num_envs: int = 64
    """Number of robots stepped together."""
    robot: Any = None
    """The robot model (``QuadrupedModel``, ``HumanoidModel``): its ``compile()`` gives what :class:`LeggedEnv`
    reads."""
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
    record_substeps: bool = False
    """Also keep qpos and qvel after every physics step (for logging sensors faster than control)."""

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise EnvError(f"`num_envs` must be >= 1, got {self.num_envs}")
        if self.nthread < 0:
            raise EnvError(f"`nthread` must be >= 0, got {self.nthread}")
        if self.reset_joint_noise_rad < 0:
            raise EnvError(f"`reset_joint_noise_rad` must be >= 0, got {self.reset_joint_noise_rad}")
        if self.robot is None:
            raise EnvError("`robot` is required: a QuadrupedModel or a HumanoidModel")


@dataclass(kw_only=True)
class QuadrupedEnvConfig(LeggedEnvConfig):
    """A batch of quadrupeds."""

    robot: QuadrupedModel = field(default_factory=QuadrupedModel)
    """The robot model and its name map."""


class LeggedEnv(DomainEnv):
    """``num_envs`` legged robots on a flat floor, PD position targets in, :class:`RobotState` out.

    Tensors are float32 on ``config.device``; joints follow the profile's order; quaternions are
    rwmu's (x, y, z, w) (:mod:`rwmu_rl.quat`). Call :meth:`reset` on the envs a task terminates; nothing resets by itself.
    """

    def __init__(self, config: LeggedEnvConfig) -> None:
        self.config = config
        self.robot = config.robot.compile()
        self.num_envs = n = config.num_envs
        self.num_joints = nj = len(self.robot.actuator_ids)
        self.decimation = config.robot.decimation
        self.control_dt_s = config.robot.control_dt_s
        self.device = torch.device(config.device)
        self._gen = torch.Generator().manual_seed(config.seed)
        model = self.robot.model
        self._model = model
        self.batch = mujoco.batch.Batch(model, n, nthread=config.nthread)
        self._qpos, self._qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._ctrl, self._geom_xpos = self.batch.bind("ctrl"), self.batch.bind("geom_xpos")
        self._sensordata = self.batch.bind("sensordata")
        self._records = {"sensordata": np.zeros((n, self.decimation, model.nsensordata)),
                         "qfrc_actuator": np.zeros((n, self.decimation, model.nv))}
        if config.record_substeps:
            self._records |= {"qpos": np.zeros((n, self.decimation, model.nq)),
                              "qvel": np.zeros((n, self.decimation, model.nv))}
        self._expand_domain_fields()
        self._latency = LatencyBuffer(n, nj, config.domain.max_latency_steps)
        config.domain.check_noise_fields({f.name for f in fields(RobotState)} - {"contacts"}, "legged robot")
        self._noise = {f: torch.zeros(n, 3 if f.startswith(("base", "proj")) else nj, dtype=torch.float64)
                       for f in config.domain.noise_std}
        self._step_count = np.zeros(n, dtype=np.int64)
        self._warnings = np.zeros(n, dtype=np.int64)
        self.sim_warning = torch.zeros(n, dtype=torch.bool, device=self.device)
        """(num_envs,) MuJoCo warned (e.g. unstable, auto-reset) or failed in the last step; reset these envs."""
        self._foot_pos_prev = np.zeros((n, len(self.robot.foot_geom_ids), 3))
        self.domain_params: DomainSample = sample_domain(config.domain, n, self._gen)
        """This episode's domain draw per env, (num_envs,) each."""
        self.reset()

    # ---------------------------------------------------------------- API

    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Reset envs to the standing pose with small random joint offsets and a fresh domain draw.

        Args:
            env_ids: (k,) indices (or a (num_envs,) bool mask) of the envs to reset; None: all.
        """
        ids = self._ids(env_ids)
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
        noise = self.config.reset_joint_noise_rad * unit
        qpos = np.tile(r.default_qpos, (k, 1))
        qpos[:, r.qpos_adr] += noise.numpy()
        self._qpos[ids] = qpos
        self._qvel[ids] = 0.0
        default = np.asarray(r.config.default_joint_pos)
        self._ctrl[ids[:, None], self._acts] = default
        self._latency.hold(ids, default)
        self._step_count[ids] = 0
        self._records["qfrc_actuator"][ids] = 0.0
        self.sim_warning[torch.from_numpy(ids).to(self.device)] = False
        self._draw_noise(ids)
        self._teleported(ids)

    def step(self, joint_pos_targets: torch.Tensor) -> None:
        """Advance every env by one control step (``decimation`` physics steps) under PD position targets.

        Args:
            joint_pos_targets: (num_envs, num_joints) joint angle targets (rad), profile joint order. With latency
                L (``domain_params.latency_steps``) the actuators get the targets sent L steps ago.

        Raises:
            EnvError: the targets have the wrong shape.
        """
        shape = (self.num_envs, self.num_joints)
        if tuple(joint_pos_targets.shape) != shape:
            raise EnvError(f"joint_pos_targets must be {shape}, got {tuple(joint_pos_targets.shape)}")
        targets = joint_pos_targets.detach().to("cpu", torch.float64).numpy()
        self._ctrl[:, self._acts] = self._latency.send(targets)
        self._push()
        self._foot_pos_prev[:] = self._geom_xpos[:, self.robot.foot_geom_ids]
        failed = np.zeros(self.num_envs, dtype=bool)
        try:
            self.batch.rollout(self.decimation, record=tuple(self._records), out=self._records)
        except mujoco.batch.SimulationError as err:  # those envs kept their state; flag them for a reset
            logger.warning("%s", err)
            failed[err.ids] = True
        self._step_count += 1
        self._forward(None)
        warnings = self.batch.warning[:, :, 1].sum(axis=1).astype(np.int64)
        self.sim_warning = torch.from_numpy((warnings > self._warnings) | failed).to(self.device)
        self._warnings = warnings
        self._draw_noise(np.arange(self.num_envs))
        self._update()

    def state(self, *, noisy: bool = True) -> RobotState:
        """The robots' proprioceptive state after the last step or reset; fields (num_envs, dim).

        Args:
            noisy: add this step's sensor noise (the domain's ``noise_*``); False: the true state.
        """
        if not noisy:
            return self._state
        return RobotState(**{f.name: self._noisy(f.name) for f in fields(RobotState)})

    def set_root_state(self, env_ids: torch.Tensor | None = None, *, pos_w: torch.Tensor | None = None,
                       quat_w: torch.Tensor | None = None, lin_vel_w: torch.Tensor | None = None,
                       ang_vel_b: torch.Tensor | None = None) -> None:
        """Overwrite the base pose or twist of envs (for tests, resets from data); None leaves a part as it is.

        Args:
            env_ids: (k,) env indices; None: all.
            pos_w: (k, 3) base position, world (m).
            quat_w: (k, 4) base orientation (x, y, z, w), normalised here.
            lin_vel_w: (k, 3) base linear velocity, world (m/s).
            ang_vel_b: (k, 3) base angular velocity, body (rad/s).
        """
        ids = self._ids(env_ids)
        q, v = self.robot.root_qpos_adr, self.robot.root_dof_adr
        if pos_w is not None:
            self._qpos[ids, q:q + 3] = _np(pos_w)
        if quat_w is not None:
            quat = to_mujoco(_np(quat_w))
            self._qpos[ids, q + 3:q + 7] = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
        if lin_vel_w is not None:
            self._qvel[ids, v:v + 3] = _np(lin_vel_w)
        if ang_vel_b is not None:
            self._qvel[ids, v + 3:v + 6] = _np(ang_vel_b)
        self._teleported(ids)

    def set_joint_state(self, env_ids: torch.Tensor | None = None, *, joint_pos: torch.Tensor | None = None,
                        joint_vel: torch.Tensor | None = None) -> None:
        """Overwrite joint angles (k, num_joints) rad and/or velocities (k, num_joints) rad/s, profile order."""
        ids = self._ids(env_ids)
        if joint_pos is not None:
            self._qpos[ids[:, None], self.robot.qpos_adr] = _np(joint_pos)
        if joint_vel is not None:
            self._qvel[ids[:, None], self.robot.dof_adr] = _np(joint_vel)
        self._teleported(ids)

    # ---------------------------------------------------------------- extra state (true, never noisy)

    @property
    def base_pos_w(self) -> torch.Tensor:
        """(num_envs, 3) base position, world (m)."""
        return self._t(self._qpos[:, self.robot.root_qpos_adr:self.robot.root_qpos_adr + 3])

    @property
    def base_quat_w(self) -> torch.Tensor:
        """(num_envs, 4) base orientation quaternion (x, y, z, w), body to world."""
        return self._t(from_mujoco(self._qpos[:, self.robot.root_qpos_adr + 3:self.robot.root_qpos_adr + 7]))

    @property
    def base_height(self) -> torch.Tensor:
        """(num_envs,) base height above the flat floor (m)."""
        return self.base_pos_w[:, 2]

    @property
    def base_lin_vel_w(self) -> torch.Tensor:
        """(num_envs, 3) base linear velocity, world (m/s)."""
        return self._t(self._qvel[:, self.robot.root_dof_adr:self.robot.root_dof_adr + 3])

    @property
    def foot_pos_w(self) -> torch.Tensor:
        """(num_envs, feet, 3) foot centres (quadruped LF, RF, LH, RH; humanoid sole boxes left, right), world (m)."""
        return self._t(self._geom_xpos[:, self.robot.foot_geom_ids])

    @property
    def foot_vel_w(self) -> torch.Tensor:
        """(num_envs, feet, 3) foot velocities over the last control step (finite difference), world (m/s)."""
        return self._t((self._geom_xpos[:, self.robot.foot_geom_ids] - self._foot_pos_prev) / self.control_dt_s)

    @property
    def contacts_per_substep(self) -> torch.Tensor:
        """(num_envs, decimation, contacts) the profile's contacts after each physics step of the last control step."""
        return self._t(self._records["sensordata"][:, :, self.robot.contact_adr] > 0)

    def substeps(self) -> dict[str, np.ndarray]:
        """The true state after each physics step of the last control step (needs ``record_substeps``).

        Returns:
            float64 numpy arrays (num_envs, decimation, dim): ``joint_pos``, ``joint_vel``, ``joint_torque``
            (profile order), ``base_pos_w``, ``base_quat_w`` (x, y, z, w), ``base_lin_vel_w``,
            ``base_ang_vel_b`` and ``contacts`` (0/1, the profile's contacts).
        """
        if "qpos" not in self._records:
            raise EnvError("substeps() needs the env config's record_substeps=True")
        r, rec = self.robot, self._records
        qpos, qvel = rec["qpos"], rec["qvel"]
        q, v = r.root_qpos_adr, r.root_dof_adr
        return {"joint_pos": qpos[:, :, r.qpos_adr], "joint_vel": qvel[:, :, r.dof_adr],
                "joint_torque": rec["qfrc_actuator"][:, :, r.dof_adr], "base_pos_w": qpos[:, :, q:q + 3],
                "base_quat_w": from_mujoco(qpos[:, :, q + 3:q + 7]), "base_lin_vel_w": qvel[:, :, v:v + 3],
                "base_ang_vel_b": qvel[:, :, v + 3:v + 6],
                "contacts": (rec["sensordata"][:, :, r.contact_adr] > 0).astype(np.float64)}

    @property
    def bad_contact(self) -> torch.Tensor:
        """(num_envs,) bool: a body that must not touch the ground (``robot.bad_contact_adr``: the quadruped's base
        and thighs, the humanoid's pelvis and torso) touched it during the last control step."""
        sens = self._records["sensordata"][:, :, self.robot.bad_contact_adr]
        return torch.from_numpy((sens > 0).any(axis=(1, 2))).to(self.device)

    @property
    def joint_pos_targets_applied(self) -> torch.Tensor:
        """(num_envs, num_joints) the targets the actuators track now (after latency), profile order (rad)."""
        return self._t(self._ctrl[:, self._acts])

    @property
    def step_count(self) -> torch.Tensor:
        """(num_envs,) int64 control steps since each env's reset."""
        return torch.from_numpy(self._step_count.copy()).to(self.device)

    # ---------------------------------------------------------------- internals

    def _ids(self, env_ids: torch.Tensor | None) -> np.ndarray:
        return env_indices(env_ids, self.num_envs)

    def _forward(self, ids: np.ndarray | None) -> None:
        """Positions, velocities and contact sensors of the current state (mj_fwdPosition, mj_fwdVelocity)."""
        self.batch.forward(ids, stage=_VEL)

    def _teleported(self, ids: np.ndarray) -> None:
        """After writing the state of envs ``ids`` by hand: their positions, contacts and the cached state."""
        self._forward(ids)
        self._records["sensordata"][ids] = self._sensordata[ids][:, None]
        self._foot_pos_prev[ids] = self._geom_xpos[ids][:, self.robot.foot_geom_ids]
        self._warnings[ids] = self.batch.warning[ids, :, 1].sum(axis=1)
        self._update()

    def _update(self) -> None:
        """Recompute the cached true state from the batch's arrays."""
        r = self.robot
        qpos, qvel = torch.from_numpy(self._qpos), torch.from_numpy(self._qvel)
        quat = from_mujoco(qpos[:, r.root_qpos_adr + 3:r.root_qpos_adr + 7])
        lin_vel_w = qvel[:, r.root_dof_adr:r.root_dof_adr + 3]
        gravity_w = torch.tensor(_GRAVITY_W, dtype=torch.float64).expand(self.num_envs, 3)
        contacts = (self._records["sensordata"][:, :, r.contact_adr] > 0).any(axis=1)
        torque = self._records["qfrc_actuator"][:, -1, r.dof_adr]  # applied in the last physics step
        self._state = RobotState(
            base_lin_vel_b=self._t(quat_rotate_inverse(quat, lin_vel_w)),
            base_ang_vel_b=self._t(qvel[:, r.root_dof_adr + 3:r.root_dof_adr + 6]),  # free joint: body frame
            projected_gravity_b=self._t(quat_rotate_inverse(quat, gravity_w)),
            joint_pos=self._t(qpos[:, r.qpos_adr]), joint_vel=self._t(qvel[:, r.dof_adr]),
            joint_torque=self._t(torque), contacts=self._t(contacts),
        )

    def _t(self, array: np.ndarray | torch.Tensor) -> torch.Tensor:
        tensor = torch.from_numpy(np.asarray(array)) if not isinstance(array, torch.Tensor) else array
        return tensor.to(self.device, torch.float32)


class QuadrupedEnv(LeggedEnv):
    """``num_envs`` quadrupeds (:class:`QuadrupedEnvConfig`): 12 joints, contacts thighs then feet."""

    def __init__(self, config: QuadrupedEnvConfig) -> None:
        super().__init__(config)


def _np(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().to("cpu", torch.float64).numpy()


__all__ = ["EnvError", "LeggedEnv", "LeggedEnvConfig", "QuadrupedEnv", "QuadrupedEnvConfig"]
