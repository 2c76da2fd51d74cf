"""The task runtimes that the MuJoCo envs and imagination both run: commands, their timers, and the step."""

import torch

from rwmu_rl.tasks.reach import ReachTask, ReachTaskConfig, sample_target_poses
from rwmu_rl.tasks.state import RobotState
from rwmu_rl.tasks.velocity import VelocityTask, VelocityTaskConfig, compute_rewards, sample_commands


def _standing(n: int, cfg: VelocityTaskConfig) -> RobotState:
    nj = cfg.num_joints
    return RobotState(base_lin_vel_b=torch.zeros(n, 3), base_ang_vel_b=torch.zeros(n, 3),
                      projected_gravity_b=torch.tensor([[0.0, 0.0, -1.0]]).repeat(n, 1),
                      joint_pos=torch.tensor(cfg.default_joint_pos).repeat(n, 1), joint_vel=torch.zeros(n, nj),
                      joint_torque=torch.zeros(n, nj), contacts=torch.zeros(n, len(cfg.contact_bodies)))


def test_velocity_task_scores_with_the_task_functions_and_resamples_only_what_is_due():
    cfg = VelocityTaskConfig.anymal_d()
    task = VelocityTask(cfg, 4, torch.Generator().manual_seed(3), "cpu")
    assert torch.equal(task.command, sample_commands(cfg.commands, 4, generator=torch.Generator().manual_seed(3)))
    now, action = _standing(4, cfg), torch.zeros(4, cfg.num_joints)
    timers = task.timers
    reward, _, terminated, truncated, _ = task.step(now, now, action, action, torch.ones(4, dtype=torch.long))
    expected, _, _ = compute_rewards(cfg, now, now, task.command, action, action, timers)
    torch.testing.assert_close(reward, expected)
    assert not terminated.any() and not truncated.any()  # upright, no contacts, one step in
    before = task.command.clone()
    resampled = task.advance(torch.tensor([True, False, False, False]))  # commands are held >= 100 steps
    assert resampled.tolist() == [True, False, False, False]
    assert torch.equal(task.command[1:], before[1:]) and not torch.equal(task.command[0], before[0])


def test_reach_task_draws_every_target_first_then_holds_each_for_its_interval():
    cfg = ReachTaskConfig()
    task = ReachTask(cfg, 3, torch.Generator().manual_seed(5), "cpu")
    assert not task.command.any()  # unset until the backend's first advance
    task.advance(torch.ones(3, dtype=torch.bool))
    first = sample_target_poses(cfg.targets, 3, generator=torch.Generator().manual_seed(5))
    assert torch.equal(task.command, first)
    for _ in range(cfg.resample_interval_steps - 1):
        task.advance(torch.zeros(3, dtype=torch.bool))
    assert torch.equal(task.command, first)
    task.advance(torch.zeros(3, dtype=torch.bool))  # the interval is up for all three
    assert not torch.equal(task.command, first)
