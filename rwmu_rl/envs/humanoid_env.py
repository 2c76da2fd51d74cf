"""A batched MuJoCo humanoid environment: ``num_envs`` G1-like robots stepped together, torch tensors out.

Physics, domains, latency, sensing and resets are :class:`~rwmu_rl.envs.batched.LeggedEnv`'s, as for the
quadruped; the :class:`DomainConfig` applies the same way (friction, mass added to the pelvis, motor strength,
joint friction and damping, latency, sensor noise, pushes); ``real_domain("unitree_g1")`` is this robot's own
gap (``real_domain()``, the quadruped's, would add 5 kg: 15 % of this robot).

Beyond the profile's ``observation.state`` (:meth:`LeggedEnv.state`) it gives the 30 privileged dimensions
(:meth:`HumanoidEnv.privileged`): its own are the sole boxes' heights and speeds. Rewards, commands and
terminations belong to the task.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from rwmu_rl.envs.batched import LeggedEnv, LeggedEnvConfig
from rwmu_rl.robots.humanoid import HumanoidModel


@dataclass(kw_only=True)
class HumanoidEnvConfig(LeggedEnvConfig):
    """A batch of humanoids."""

    robot: HumanoidModel = field(default_factory=HumanoidModel)
    """The robot model, its pose and gains."""


class HumanoidEnv(LeggedEnv):
    """``num_envs`` humanoids (:class:`HumanoidEnvConfig`): 29 joints, 26 contact bodies, feet (left, right)."""

    def __init__(self, config: HumanoidEnvConfig) -> None:
        super().__init__(config)
        self._geom_xmat = self.batch.bind("geom_xmat")
        self._sole_half_size = self._model.geom_size[self.robot.foot_geom_ids]  # (2, 3) box half sizes

    def privileged(self) -> torch.Tensor:
        """The profile's ``observation.privileged``: contacts 26, foot heights 2, foot speeds 2 (true values).

        Returns:
            (num_envs, 30): :attr:`RobotState.contacts`, then ``foot_height`` (left, right, m) and
            ``foot_speed`` (left, right, m/s).
        """
        return torch.cat([self._state.contacts, self.foot_height, self.foot_speed], dim=-1)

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


__all__ = ["HumanoidEnv", "HumanoidEnvConfig"]
