"""MuJoCo robots that stand in for both "sim" and "real": models, name maps and their compiled index arrays."""

from rwmu_rl.robots.humanoid import (
    HUMANOID_ASSET_PATH,
    HUMANOID_BAD_CONTACT_BODIES,
    HUMANOID_FOOT_BODIES,
    HUMANOID_FOOT_GEOMS,
    HUMANOID_KP,
    HUMANOID_KV,
    CompiledHumanoid,
    HumanoidModel,
)
from rwmu_rl.robots.quadruped import (
    ASSET_PATH,
    CONTACT_NAMES,
    DEFAULT_JOINT_POS,
    FOOT_NAMES,
    LEGS,
    THIGH_NAMES,
    CompiledQuadruped,
    QuadrupedModel,
    RobotError,
)

__all__ = ["ASSET_PATH", "CONTACT_NAMES", "DEFAULT_JOINT_POS", "FOOT_NAMES", "HUMANOID_ASSET_PATH",
           "HUMANOID_BAD_CONTACT_BODIES", "HUMANOID_FOOT_BODIES", "HUMANOID_FOOT_GEOMS", "HUMANOID_KP", "HUMANOID_KV",
           "LEGS", "THIGH_NAMES", "CompiledHumanoid", "CompiledQuadruped", "HumanoidModel", "QuadrupedModel",
           "RobotError"]
