"""The 7-DoF arm and Reach-Franka: profile layout, holding the ready pose, quaternions, rewards, batching."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rwmu_data.profile import load_profile
from rwmu_rl.envs.reach_env import ReachEnv, ReachEnvConfig
from rwmu_rl.quat import quat_canonical, quat_geodesic_angle
from rwmu_rl.robots.arm import ARM_DEFAULT_JOINT_POS, ArmModel
from rwmu_rl.tasks.reach import TOOL_DOWN, ReachState, ReachTaskConfig, TargetConfig, compute_rewards
from rwmu_rl.tasks.reach.commands import sample_target_poses

torch.set_num_threads(1)

READY_TCP_POS_W = (0.307, 0.0, 0.487)  # the real Panda's TCP in the ready pose (hand 0.590 m minus 0.1034 m)


@pytest.fixture(scope="module")
def franka():
    return load_profile("franka_reach")


def make_env(num_envs: int = 2, **kwargs) -> ReachEnv:
    return ReachEnv(ReachEnvConfig(num_envs=num_envs, **kwargs))


def test_model_has_profile_joints_in_order_and_rates(franka):
    arm = ArmModel().compile()
    model = arm.model
    assert arm.joint_names == franka.joints
    assert [model.joint(int(j)).name for j in model.dof_jntid[arm.dof_adr]] == list(franka.joints)
    assert [model.actuator(int(a)).name for a in arm.actuator_ids] == list(franka.joints)
    assert model.opt.timestep == 0.002 and arm.config.decimation == 10
    assert arm.config.control_dt_s == pytest.approx(1 / franka.fps)
    assert arm.total_mass_kg == pytest.approx(16.81)  # 4.97 + 0.65 + 3.23 + 3.59 + 1.23 + 1.67 + 0.74 + 0.73 = 16.81
    assert np.all((arm.joint_range[:, 0] <= ARM_DEFAULT_JOINT_POS) & (ARM_DEFAULT_JOINT_POS <= arm.joint_range[:, 1]))


def test_holds_the_ready_pose_for_5_s():
    env = make_env(1, reset_joint_noise_rad=0.0)
    start = env.state()
    assert start.ee_pos_w[0].tolist() == pytest.approx(READY_TCP_POS_W, abs=1e-3)
    for _ in range(250):  # 5 s at 50 Hz, zero action = the ready pose as targets
        env.step(torch.zeros(1, 7))
    end = env.state()
    assert (end.joint_pos - env.default_pose).abs().max() < 1e-3
    assert (end.ee_pos_w - start.ee_pos_w).norm() < 3e-3
    assert end.joint_vel.abs().max() < 1e-2


def test_state_command_and_action_follow_the_profile_layout(franka):
    env = make_env(3)
    joined = env.state().join()
    assert joined.shape == (3, franka.features["observation.state"].dim) == (3, 21)
    assert env.command.shape == (3, franka.features["observation.command"].dim) == (3, 7)
    assert env.num_actions == franka.features["action"].dim == 7
    names = franka.features["observation.state"].names
    assert names[14:17] == ["ee_pos_x_w", "ee_pos_y_w", "ee_pos_z_w"] and names[-1] == "ee_quat_w_w"
    back = ReachState.split(joined)
    assert torch.equal(back.join(), joined) and torch.equal(back.ee_quat_w, env.state().ee_quat_w)
    assert env.get_observations()["policy"].shape == (3, 21 + 7 + 7)


def test_ee_and_target_quaternions_are_unit_and_canonical():
    env = make_env(8, seed=1)
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        env.step(torch.randn(8, 7, generator=gen))
        quat = env.state().ee_quat_w
        assert torch.all(quat[:, 0] >= 0)  # the tool-down hemisphere: q . (1, 0, 0, 0) = x >= 0
        assert torch.allclose(quat.norm(dim=-1), torch.ones(8), atol=1e-5)
    cfg = TargetConfig()
    target = sample_target_poses(cfg, 256, generator=torch.Generator().manual_seed(0))
    assert torch.all(target[:, 3] >= 0) and torch.allclose(target[:, 3:].norm(dim=-1), torch.ones(256), atol=1e-6)
    for axis, (lo, hi) in enumerate((cfg.pos_x_range_m, cfg.pos_y_range_m, cfg.pos_z_range_m)):
        assert torch.all((target[:, axis] >= lo) & (target[:, axis] <= hi))
    # Pointing down is R_x(pi), (1, 0, 0, 0): each target lies within its tilt + yaw draw of it.
    down = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(256, 4)
    assert torch.all(quat_geodesic_angle(down, target[:, 3:]) <= math.pi / 2 + 2 * 0.2 + 1e-5)


def test_quaternion_helpers_by_hand():
    s = math.sin(0.25)
    identity = torch.tensor([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]])
    about_z = torch.tensor([[0.0, 0.0, s, math.cos(0.25)], [0.0, 0.0, -s, -math.cos(0.25)]])  # 0.5 rad, and -q
    # Both rows are the same 0.5 rad rotation about z; the angle ignores the sign.
    assert quat_geodesic_angle(identity, about_z).tolist() == pytest.approx([0.5, 0.5], abs=1e-6)
    assert quat_geodesic_angle(about_z, about_z).tolist() == pytest.approx([0.0, 0.0], abs=1e-6)
    assert torch.equal(quat_canonical(about_z, (0.0, 0.0, 0.0, 1.0))[1], about_z[0])  # w >= 0 hemisphere
    # In the tool-down hemisphere (1, 0, 0, 0) the sign follows x: (-0.1, 0, 0, 0.99) flips, w < 0 stays.
    q = torch.tensor([[-0.1, 0.0, 0.0, math.sqrt(1 - 0.01)], [0.1, 0.0, 0.0, -math.sqrt(1 - 0.01)]])
    assert torch.equal(quat_canonical(q, TOOL_DOWN)[0], -q[0]) and torch.equal(quat_canonical(q, TOOL_DOWN)[1], q[1])


def test_reward_terms_by_hand():
    cfg = ReachTaskConfig(position_tracking_sigma_m2=0.25, scale_rewards_by_dt=False)
    h = math.sqrt(0.5)
    state = ReachState(joint_pos=torch.zeros(2, 7), joint_vel=torch.tensor([[3.0, 4, 0, 0, 0, 0, 0], [0] * 7]),
                       ee_pos_w=torch.zeros(2, 3), ee_quat_w=torch.tensor([[0.0, 0, 0, 1]] * 2))
    command = torch.tensor([[0.3, 0.4, 0.0, 0.0, 0.0, h, h],     # 0.5 m away, turned pi/2 about z
                            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]])  # on target
    action = torch.tensor([[1.0, 2, 0, 0, 0, 0, 0], [0] * 7])
    total, terms = compute_rewards(cfg, state, command, action, torch.zeros(2, 7))
    # env 0: position_error -0.2 * 0.5 = -0.1; tracking 0.1 * exp(-0.25 / 0.25) = 0.0367879;
    # orientation -0.1 * pi/2 = -0.1570796; action rate -1e-4 * (1 + 4) = -5e-4; joint vel -1e-4 * (9 + 16) = -2.5e-3.
    # env 1: only tracking, 0.1 * exp(0) = 0.1.
    expected = {"position_error": [-0.1, 0.0], "position_tracking": [0.1 * math.exp(-1), 0.1],
                "orientation_error": [-0.1 * math.pi / 2, 0.0], "action_rate": [-5e-4, 0.0],
                "joint_vel": [-2.5e-3, 0.0]}
    for name, values in expected.items():
        assert terms[name].tolist() == pytest.approx(values, abs=1e-6), name
    assert total.tolist() == pytest.approx([-0.1 + 0.0367879 - 0.1570796 - 5e-4 - 2.5e-3, 0.1], abs=1e-6)
    scaled, _ = compute_rewards(ReachTaskConfig(position_tracking_sigma_m2=0.25), state, command, action,
                                torch.zeros(2, 7))
    assert scaled.tolist() == pytest.approx((0.02 * total).tolist(), abs=1e-7)  # x dt = 0.02 s


def test_batched_stepping_equals_a_single_env():
    gen = torch.Generator().manual_seed(3)
    batched = make_env(3, reset_joint_noise_rad=0.0)
    joint_pos = batched.default_pose + 0.1 * torch.randn(3, 7, generator=gen)
    batched.set_joint_state(joint_pos=joint_pos)
    actions = 0.5 * torch.randn(4, 3, 7, generator=gen)
    for a in actions:
        batched.step(a)
    single = make_env(1, reset_joint_noise_rad=0.0)
    single.set_joint_state(joint_pos=joint_pos[2:3])
    for a in actions:
        single.step(a[2:3])
    assert torch.allclose(single.state().join(), batched.state().join()[2:3], atol=1e-6)


def test_random_actions_run_without_nan_and_time_out():
    env = make_env(4, task=ReachTaskConfig(episode_length_s=0.1))  # 5 control steps
    gen = torch.Generator().manual_seed(0)
    for step in range(1, 8):
        obs, reward, dones, extras = env.step(2 * torch.randn(4, 7, generator=gen))
        assert torch.isfinite(obs["policy"]).all() and torch.isfinite(reward).all()
        assert torch.equal(dones, extras["time_outs"]) and dones.all() == (step == 5)
        assert all(math.isfinite(v) for v in extras["log"].values())
    assert env.episode_length_buf.tolist() == [2] * 4
