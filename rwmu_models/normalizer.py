"""Fixed state normalisers: stds set by hand per state group, as the authors' world model uses (REFERENCE.md, "The
authors' offline recipe"), where rwmu otherwise scales each dimension by the training data's spread.

Why it matters: the normaliser weighs each dimension in the loss and in the epistemic uncertainty. The data's spread
puts projected gravity x / y at 0.065 / 0.087 and roll rate at 1.28, so a tilt error costs 11-19x less than under
the authors' 0.02 / 0.3, and rwmu's models damp the tilt of a fall. The means stay the data's.
"""

from __future__ import annotations

import numpy as np

from rwmu_models.errors import ModelError

AUTHORS_ANYMAL_D_STD: dict[str, tuple[float, ...]] = {
    "base_lin_vel": (0.5, 0.5, 0.1),
    "base_ang_vel": (0.3, 0.3, 0.5),
    "gravity": (0.02, 0.02, 0.04),
    "joint_pos": (0.15,),
    "joint_vel": (1.0, 1.5, 2.5),  # by joint type: HAA, HFE, KFE
    "joint_torque": (15.0,),
}
"""The authors' hand-set state stds for ANYmal D (``robotic_world_model_lite``), by group of the ``anymal_d`` state
layout: base linear velocity m/s (x, y, z), angular velocity rad/s (x, y, z), projected gravity (x, y, z), joint
positions rad, joint velocities rad/s per joint type, joint torques N m."""

NORMALIZERS = ("data", "authors")


def authors_state_std(state_dim: int) -> np.ndarray:
    """The authors' fixed state stds in the ``anymal_d`` order (45: 3 + 3 + 3 + 12 + 12 + 12). Shape: (45,).

    Raises:
        ModelError: a state of another width (their stds exist for the quadruped's layout only).
    """
    if state_dim != 45:
        raise ModelError(f"`normalizer` 'authors': the authors' fixed stds are for the anymal_d state (45 wide), the "
                         f"dataset's is {state_dim} wide; use `normalizer` 'data'")
    g = AUTHORS_ANYMAL_D_STD
    joints = 4  # legs, each HAA, HFE, KFE in the profile's joint order
    std = [*g["base_lin_vel"], *g["base_ang_vel"], *g["gravity"], *g["joint_pos"] * 3 * joints,
           *g["joint_vel"] * joints, *g["joint_torque"] * 3 * joints]
    return np.asarray(std, dtype=np.float32)


def fixed_state_stats(stats: dict, normalizer: str) -> dict:
    """``stats`` (``normalization_stats``'s buffers) with the state std replaced by ``normalizer``'s fixed one; the
    data's mean is kept. ``data`` returns ``stats`` unchanged.

    Raises:
        ModelError: an unknown normaliser, or one that does not fit the state's width.
    """
    import torch

    if normalizer == "data":
        return stats
    if normalizer != "authors":
        raise ModelError(f"`normalizer` must be one of {', '.join(NORMALIZERS)}, got {normalizer!r}")
    width = int(stats["state_std"].shape[0])
    return {**stats, "state_std": torch.from_numpy(authors_state_std(width))}


__all__ = ["AUTHORS_ANYMAL_D_STD", "NORMALIZERS", "authors_state_std", "fixed_state_stats"]
