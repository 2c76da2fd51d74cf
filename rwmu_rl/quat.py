"""Quaternions, batched, in rwmu's one convention: (x, y, z, w), body to world.

That is the order of ROS messages and so of every dataset, log and task state. MuJoCo stores (w, x, y, z);
:func:`from_mujoco` and :func:`to_mujoco` convert where its arrays are read or written, and nowhere else.
"""

from __future__ import annotations

import numpy as np
import torch

IDENTITY = (0.0, 0.0, 0.0, 1.0)
"""No rotation; its hemisphere (w >= 0) is the default sign convention, as the profiles' ``quat_reference``."""

_FROM_MUJOCO, _TO_MUJOCO = [1, 2, 3, 0], [3, 0, 1, 2]


def from_mujoco(quat_wxyz: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    """MuJoCo's (w, x, y, z) as (x, y, z, w); a copy. Shape: (..., 4)."""
    return quat_wxyz[..., _FROM_MUJOCO]


def to_mujoco(quat_xyzw: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    """(x, y, z, w) as MuJoCo's (w, x, y, z); a copy. Shape: (..., 4)."""
    return quat_xyzw[..., _TO_MUJOCO]


def quat_canonical(quat: torch.Tensor, reference: tuple[float, ...] = IDENTITY) -> torch.Tensor:
    """The same rotation in the hemisphere of ``reference`` (q and -q are one rotation), as the ingest
    does with a profile's ``quat_reference``. Shape: (..., 4)."""
    ref = torch.tensor(reference, dtype=quat.dtype, device=quat.device)
    return torch.where((quat * ref).sum(dim=-1, keepdim=True) < 0, -quat, quat)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b (rotate by b, then by a). Shapes: (..., 4)."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    v = aw * bv + bw * av + torch.cross(av, bv, dim=-1)
    w = aw * bw - (av * bv).sum(dim=-1, keepdim=True)
    return torch.cat([v, w], dim=-1)


def quat_geodesic_angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle (rad, in [0, pi]) of the rotation between unit quaternions a and b, sign-invariant.

    Shapes: (..., 4), (..., 4) -> (...,).
    """
    conj_a = torch.cat([-a[..., :3], a[..., 3:]], dim=-1)
    err = quat_mul(conj_a, b)
    # 2 atan2(|v|, |w|) rather than 2 acos(|w|): accurate near zero error, and |w| folds q ~ -q.
    return 2 * torch.atan2(torch.linalg.norm(err[..., :3], dim=-1), err[..., 3].abs())


def quat_rotate_inverse(quat: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
    """Rotate world vectors into the body frame: ``R(q)^T v``.

    Args:
        quat: Unit quaternions, body to world. Shape: (n, 4).
        vec: World vectors. Shape: (n, 3).

    Returns:
        Body-frame vectors. Shape: (n, 3).
    """
    xyz, w = quat[:, :3], quat[:, 3:]
    # R^T v = v (2w^2 - 1) - 2w (xyz x v) + 2 xyz (xyz . v)
    return (vec * (2 * w * w - 1) - 2 * w * torch.cross(xyz, vec, dim=-1)
            + 2 * xyz * (xyz * vec).sum(dim=-1, keepdim=True))


def quat_yaw(quat: torch.Tensor) -> torch.Tensor:
    """Heading (rad): the rotation about world z of the body's x axis. Shape: (n, 4) -> (n,)."""
    x, y, z, w = quat.unbind(dim=-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


__all__ = ["IDENTITY", "from_mujoco", "quat_canonical", "quat_geodesic_angle", "quat_mul", "quat_rotate_inverse",
           "quat_yaw", "to_mujoco"]
