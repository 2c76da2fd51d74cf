"""What every batched MuJoCo robot env shares: one domain draw written into per-env model fields, pushes, sensor
noise, and env-index handling. The legged envs inherit :class:`DomainEnv`; the arm's env (a fixed base, its load
at the hand) reuses :func:`expand_domain_fields`, :func:`write_joint_dynamics`, :class:`LatencyBuffer` and :func:`env_indices`."""

from __future__ import annotations

import numpy as np
import torch

from rwmu_rl.envs.domains import DomainConfig, DomainSample
from rwmu_rl.errors import EnvError


def write_joint_dynamics(fields: dict[str, np.ndarray], nominal: dict[str, np.ndarray], ids: np.ndarray,
                         acts: np.ndarray, dofs: np.ndarray, sample) -> None:
    """Motor strength (kp, kv, torque limit), joint friction and added damping of one domain draw, written into
    the per-env model fields that vary (``Batch.expand``) for envs ``ids``; shared by every robot's domain."""
    f, nom = fields, nominal
    if "actuator_gainprm" in f:
        s = sample.motor_strength.numpy()
        f["actuator_gainprm"][ids[:, None], acts, 0] = nom["actuator_gainprm"][acts, 0] * s[:, None]
        f["actuator_biasprm"][ids[:, None], acts, 1:3] = nom["actuator_biasprm"][acts, 1:3] * s[:, None, None]
        f["actuator_forcerange"][ids[:, None], acts] = nom["actuator_forcerange"][acts] * s[:, None, None]
    if "dof_frictionloss" in f:
        f["dof_frictionloss"][ids[:, None], dofs] = nom["dof_frictionloss"][dofs] + sample.joint_friction_nm.numpy()[:, None]
    if "dof_damping" in f:
        added = sample.added_joint_damping_nms.numpy()[:, None]
        f["dof_damping"][ids[:, None], dofs] = nom["dof_damping"][dofs] + added


def expand_domain_fields(batch, model, domain: DomainConfig, *,
                         with_mass: tuple[str, ...] = ()) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Give per-env values (``Batch.expand``) to the model fields ``domain`` varies; the others stay shared, cheaper.

    ``with_mass`` names further fields that change with the added mass (the arm's gravity compensation).

    Returns:
        (the per-env fields by name, the nominal values of every field a domain may vary).
    """
    mass = domain.added_mass_kg != (0.0, 0.0)
    strength = domain.motor_strength != (1.0, 1.0)
    varies = ({"geom_friction": domain.friction is not None, "body_mass": mass} | dict.fromkeys(with_mass, mass)
              | {"dof_frictionloss": domain.joint_friction_nm != (0.0, 0.0),
                 "dof_damping": domain.added_joint_damping_nms != (0.0, 0.0)}
              | dict.fromkeys(("actuator_gainprm", "actuator_biasprm", "actuator_forcerange"), strength))
    nominal = {name: getattr(model, name).copy() for name in varies}
    return {name: batch.expand(name) for name, on in varies.items() if on}, nominal


class DomainEnv:
    """What the batched robot envs share: per-env dynamics fields, pushes and sensor noise of a :class:`DomainConfig`.

    Robot-agnostic: subclasses set ``config.domain``, ``batch``, ``robot`` (``actuator_ids``, ``dof_adr``,
    ``base_body_id``, ``root_dof_adr``), ``_model`` and the buffers ``_gen``, ``_qvel``, ``_noise``, ``_state``,
    ``_latency`` (a :class:`LatencyBuffer`), ``_step_count`` and ``control_dt_s``.
    """

    def _expand_domain_fields(self) -> None:
        self._fields, self._nominal = expand_domain_fields(self.batch, self._model, self.config.domain)
        self._acts, self._dofs = self.robot.actuator_ids, self.robot.dof_adr

    def _apply_domain(self, ids: np.ndarray, sample: DomainSample) -> None:
        """Write one domain draw into the per-env model fields of envs ``ids``."""
        f, nom, acts, dofs = self._fields, self._nominal, self._acts, self._dofs
        if "geom_friction" in f:
            f["geom_friction"][ids, :, 0] = sample.friction.numpy()[:, None]
        if "body_mass" in f:
            base = self.robot.base_body_id
            f["body_mass"][ids, base] = nom["body_mass"][base] + sample.added_mass_kg.numpy()
            self.batch.set_const(ids)  # body_mass feeds mj_setConst (subtree masses, inverse weights)
        write_joint_dynamics(f, nom, ids, acts, dofs, sample)
        self._latency.steps[ids] = sample.latency_steps.numpy()

    def _push(self) -> None:
        d = self.config.domain
        if d.push_interval_s is None or d.push_vel_mps == 0:
            return
        every = max(1, round(d.push_interval_s / self.control_dt_s))
        ids = np.flatnonzero((self._step_count > 0) & (self._step_count % every == 0))
        if ids.size:
            kick = d.push_vel_mps * (2 * torch.rand(ids.size, 2, generator=self._gen, dtype=torch.float64) - 1)
            v = self.robot.root_dof_adr
            self._qvel[ids, v:v + 2] += kick.numpy()

    def _draw_noise(self, ids: np.ndarray) -> None:
        idx = torch.from_numpy(ids)
        for name, std in self.config.domain.noise_std.items():
            if std > 0:
                buf = self._noise[name]
                buf[idx] = std * torch.randn(len(ids), buf.shape[1], generator=self._gen, dtype=torch.float64)

    def _noisy(self, name: str) -> torch.Tensor:
        value = getattr(self._state, name)
        std = self.config.domain.noise_std.get(name, 0.0)
        return value + self._noise[name].to(self.device, torch.float32) if std > 0 else value


class LatencyBuffer:
    """Actuator latency of every robot env: the joint targets sent, newest first, and the ones the actuators act on.

    An env whose latency is L (``steps``, drawn with the domain at each reset) gets the targets sent L control
    steps ago. The history is float64 numpy, as MuJoCo's ``ctrl``.
    """

    def __init__(self, num_envs: int, num_joints: int, max_latency_steps: int) -> None:
        self.steps = np.zeros(num_envs, dtype=np.int64)
        """(num_envs,) this episode's latency of each env, in control steps."""
        self._sent = np.zeros((num_envs, max_latency_steps + 1, num_joints))
        self._rows = np.arange(num_envs)

    def send(self, targets: np.ndarray) -> np.ndarray:
        """Record this step's targets (num_envs, num_joints); returns the ones to apply now, same shape."""
        self._sent[:, 1:] = self._sent[:, :-1]
        self._sent[:, 0] = targets
        return self._sent[self._rows, self.steps]

    def hold(self, ids: np.ndarray, targets: np.ndarray) -> None:
        """After a reset: envs ``ids`` behave as if ``targets`` (num_joints,) had always been sent."""
        self._sent[ids] = targets


def env_indices(env_ids, num_envs: int) -> np.ndarray:
    """Env indices as int64 numpy: None -> all, a bool mask -> its True positions; checked against ``num_envs``.

    Raises:
        EnvError: an index outside [0, num_envs).
    """
    if env_ids is None:
        return np.arange(num_envs)
    ids = np.asarray(env_ids.detach().cpu().numpy() if isinstance(env_ids, torch.Tensor) else env_ids)
    if ids.dtype == bool:
        ids = np.flatnonzero(ids)
    ids = ids.astype(np.int64).reshape(-1)
    if ids.size and (ids.min() < 0 or ids.max() >= num_envs):
        raise EnvError(f"env_ids must lie in [0, {num_envs}), got {ids.min()}..{ids.max()}")
    return ids


__all__ = ["DomainEnv", "LatencyBuffer", "env_indices", "expand_domain_fields", "write_joint_dynamics"]
