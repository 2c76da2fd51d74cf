"""rwmu's quaternions are (x, y, z, w); each helper is checked against MuJoCo's own (w, x, y, z) functions."""

import math

import mujoco
import numpy as np
import pytest
import torch

from rwmu_rl.quat import (
    from_mujoco,
    quat_canonical,
    quat_geodesic_angle,
    quat_mul,
    quat_rotate_inverse,
    quat_yaw,
    to_mujoco,
)


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_mujoco_order_round_trips_for_arrays_and_tensors():
    q = _random_quats(5)
    np.testing.assert_array_equal(from_mujoco(to_mujoco(q)), q)
    assert to_mujoco(np.array([0.1, 0.2, 0.3, 0.9])).tolist() == [0.9, 0.1, 0.2, 0.3]
    t = torch.from_numpy(q)
    assert torch.equal(to_mujoco(from_mujoco(t)), t)


def test_rotate_inverse_and_product_match_mujoco():
    q, v = _random_quats(16, 1), np.random.default_rng(2).normal(size=(16, 3))
    qt, vt = torch.from_numpy(q), torch.from_numpy(v)
    body = quat_rotate_inverse(qt, vt).numpy()
    prod = quat_mul(qt, torch.from_numpy(_random_quats(16, 3))).numpy()
    for i in range(16):
        expected, neg = np.zeros(3), np.zeros(4)
        mujoco.mju_negQuat(neg, to_mujoco(q[i]))
        mujoco.mju_rotVecQuat(expected, v[i], neg)
        np.testing.assert_allclose(body[i], expected, atol=1e-12)
        mq = np.zeros(4)
        mujoco.mju_mulQuat(mq, to_mujoco(q[i]), to_mujoco(_random_quats(16, 3)[i]))
        np.testing.assert_allclose(prod[i], from_mujoco(mq), atol=1e-12)


def test_yaw_angle_and_hemisphere():
    half = torch.tensor([0.3, -2.0, 3.0]) / 2
    about_z = torch.stack([torch.zeros(3), torch.zeros(3), half.sin(), half.cos()], dim=1)
    assert quat_yaw(about_z).tolist() == pytest.approx([0.3, -2.0, 3.0], abs=1e-6)
    assert quat_geodesic_angle(about_z[:1], about_z[1:2]).item() == pytest.approx(2.3, abs=1e-6)
    assert quat_geodesic_angle(about_z, -about_z).tolist() == pytest.approx([0.0] * 3, abs=1e-6)  # q ~ -q
    flipped = quat_canonical(-about_z)
    assert torch.all(flipped[:, 3] >= 0) and torch.equal(flipped, about_z)
    down = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    assert torch.equal(quat_canonical(-down, (1.0, 0.0, 0.0, 0.0)), down)
    assert math.isclose(quat_geodesic_angle(down, torch.tensor([[0.0, 0.0, 0.0, 1.0]])).item(), math.pi, abs_tol=1e-6)
