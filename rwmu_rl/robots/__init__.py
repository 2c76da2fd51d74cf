"""MuJoCo robots that stand in for both "sim" and "real": models, name maps, poses and their compiled index arrays.

A robot owns its poses (standing, home, ready); tasks import them from here, never the reverse.
"""

from rwmu_rl.robots.humanoid import (
    HUMANOID_ASSET_PATH,
    HUMANOID_BAD_CONTACT_BODIES,
    HUMANOID_FOOT_BODIES,
    HUMANOID_FOOT_GEOMS,
    HUMANOID_HOME_POSE,
    HUMANOID_KP,
    HUMANOID_KV,
    CompiledHumanoid,
    HumanoidModel,
    humanoid_home_joint_pos,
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
           "HUMANOID_BAD_CONTACT_BODIES", "HUMANOID_FOOT_BODIES", "HUMANOID_FOOT_GEOMS", "HUMANOID_HOME_POSE",
           "HUMANOID_KP", "HUMANOID_KV", "LEGS", "THIGH_NAMES", "CompiledHumanoid", "CompiledQuadruped", "HumanoidModel",
           "QuadrupedModel", "RobotError", "humanoid_home_joint_pos"]
