"""MuJoCo robots that stand in for both "sim" and "real": models, name maps and their compiled index arrays."""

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

__all__ = ["ASSET_PATH", "CONTACT_NAMES", "DEFAULT_JOINT_POS", "FOOT_NAMES", "LEGS", "THIGH_NAMES",
           "CompiledQuadruped", "QuadrupedModel", "RobotError"]
