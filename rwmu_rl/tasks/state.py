"""The robot state every task term reads, built from a profile's feature layout.

The simulator and the world model both produce the profile's features (``observation.state``,
``observation.privileged``); :func:`split_features` cuts them into named fields by the profile's
segments, so one reward function scores MuJoCo states and imagined states alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rwmu_data.profile import Profile

# (feature key, segment source) -> RobotState field.
_FIELDS = {
    ("observation.state", "odometry.linear_velocity"): "base_lin_vel_b",
    ("observation.state", "imu.angular_velocity"): "base_ang_vel_b",
    ("observation.state", "imu.projected_gravity"): "projected_gravity_b",
    ("observation.state", "joint_states.position"): "joint_pos",
    ("observation.state", "joint_states.velocity"): "joint_vel",
    ("observation.state", "joint_states.effort"): "joint_torque",
    ("observation.privileged", "contacts.in_contact"): "contacts",
}


@dataclass
class RobotState:
    """Proprioceptive state of a batch of robots. Shapes: (num_envs, dim); absent fields are None.

    ``contacts`` follows the profile's privileged order (anymal_d: LF/RF/LH/RH thigh, then foot), 0/1.
    """

    base_lin_vel_b: torch.Tensor | None = None
    base_ang_vel_b: torch.Tensor | None = None
    projected_gravity_b: torch.Tensor | None = None
    joint_pos: torch.Tensor | None = None
    joint_vel: torch.Tensor | None = None
    joint_torque: torch.Tensor | None = None
    contacts: torch.Tensor | None = None


def split_features(profile: Profile, features: dict[str, torch.Tensor]) -> RobotState:
    """Cut profile features (num_envs, dim) into a :class:`RobotState` by the profile's segments."""
    out = {}
    for key, feature in profile.features.items():
        if key not in features:
            continue
        start = 0
        for seg in feature.segments:
            name = _FIELDS.get((key, f"{seg.stream}.{seg.field}"))
            if name is not None:
                out[name] = features[key][..., start:start + seg.dim]
            start += seg.dim
    return RobotState(**out)


def feet_kinematics(profile: Profile, privileged: torch.Tensor | None) -> dict[str, torch.Tensor]:
    """The foot-clearance inputs a profile's ``observation.privileged`` carries (the humanoid's ``feet`` stream):
    ``{"foot_height_m": (n, feet), "foot_speed_mps": (n, feet)}`` from its ``foot_height_*`` and ``foot_speed_*``
    dimensions, ready for ``compute_rewards(**...)``; {} when it has none (the quadruped)."""
    feature = profile.features.get("observation.privileged")
    if privileged is None or feature is None:
        return {}
    names = feature.names
    height = [i for i, n in enumerate(names) if n.startswith("foot_height_")]
    speed = [i for i, n in enumerate(names) if n.startswith("foot_speed_")]
    if not height or len(height) != len(speed):
        return {}
    return {"foot_height_m": privileged[..., height], "foot_speed_mps": privileged[..., speed]}


def join_features(profile: Profile, state: RobotState) -> dict[str, torch.Tensor]:
    """The inverse of :func:`split_features` for the fields the state holds."""
    out = {}
    for key, feature in profile.features.items():
        parts = []
        for seg in feature.segments:
            name = _FIELDS.get((key, f"{seg.stream}.{seg.field}"))
            value = getattr(state, name) if name else None
            if value is None:
                break
            parts.append(value)
        else:
            out[key] = torch.cat(parts, dim=-1)
    return out


__all__ = ["RobotState", "join_features", "split_features"]
