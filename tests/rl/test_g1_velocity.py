"""The G1 velocity-tracking task (``g1-velocity``): env layout, reward parity, falls, and the train / eval commands."""

from __future__ import annotations

import json

import pytest
import torch

from rwmu_rl.envs import EnvError, HumanoidEnvConfig, QuadrupedEnvConfig
from rwmu_rl.envs.velocity_env import G1_ACTION_SCALE, VelocityEnv, VelocityEnvConfig, g1_world_config
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig
from rwmu_rl.tasks.velocity.observations import policy_observation
from rwmu_rl.tasks.velocity.rewards import compute_rewards


@pytest.fixture(scope="module")
def env() -> VelocityEnv:
    return VelocityEnv(g1_world_config("sim", num_envs=3, seed=0))


def test_the_g1_env_has_99_observations_and_29_actions(env):
    assert env.num_actions == 29 and env.task.robot == "unitree_g1" and env.cfg.action_scale == G1_ACTION_SCALE
    assert env.get_observations()["policy"].shape == (3, 99)
    default = torch.tensor(env.task.default_joint_pos)
    torch.testing.assert_close(env.default_pose, default)
    # targets = q_0 + 0.25 * a: a unit action on every joint moves each target by 0.25 rad.
    torch.testing.assert_close(env.joint_targets(torch.ones(3, 29)), (default + 0.25).expand(3, 29))
    obs, reward, dones, extras = env.step(torch.zeros(3, 29))
    assert obs["policy"].shape == (3, 99) and reward.shape == (3,) and dones.shape == (3,)
    assert "reward/foot_clearance" in extras["log"] and "reward/joint_deviation" in extras["log"]
    assert "reward/feet_air_time" not in extras["log"]  # the G1 profile has no foot contacts: weight 0.0


def test_rewards_equal_compute_rewards_on_the_envs_state(env):
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        prev_state, prev_action, command, timers = env.prev_state, env.action.clone(), env.command.clone(), env.timers
        action = 0.3 * torch.randn(3, 29, generator=gen)
        obs, reward, dones, _ = env.step(action)
        assert not dones.any()  # no reset replaced the robots' feet before we read them below
        expected, terms, _ = compute_rewards(env.task, env.last_state, prev_state, command, action, prev_action,
                                             timers, foot_height_m=env.robot.foot_height,
                                             foot_speed_mps=env.robot.foot_speed)
        assert torch.isfinite(reward).all()
        torch.testing.assert_close(reward, expected)
        assert terms.keys() == env.last_terms.keys()
        # Nominal sim has no sensor noise: the observation is the task's function of the true state.
        torch.testing.assert_close(obs["policy"], policy_observation(env.task, env.last_state, env.command, action))
    # Feet that do not move weigh nothing in the clearance kernel: its value is near exp(0) = 1, times dt.
    assert env.last_terms["foot_clearance"].min() > 0.5 * env.task.dt_s


def test_a_shoved_robot_falls_and_terminates():
    fall = VelocityEnv(g1_world_config("sim", num_envs=2, seed=0))
    qvel = fall.robot.batch.bind("qvel")  # a view of the batch's velocities: a shove, as the domain's pushes do
    v = fall.robot.robot.root_dof_adr
    qvel[0, v + 1] = 2.5  # 2.5 m/s sideways to env 0 only
    for _ in range(100):  # 2 s
        _, _, dones, _ = fall.step(torch.zeros(2, 29))
        if dones.any():
            break
    assert fall.last_terminated.tolist() == [True, False] and not fall.last_truncated.any()
    assert fall.episode_length_buf[0] == 0  # reset inside step, as rsl_rl expects
    assert fall.robot.state(noisy=False).projected_gravity_b[0, 2] < -0.99  # upright again


def test_the_config_takes_its_env_from_the_tasks_robot():
    g1 = VelocityEnvConfig(task=VelocityTaskConfig.unitree_g1())
    assert isinstance(g1.env, HumanoidEnvConfig) and isinstance(VelocityEnvConfig().env, QuadrupedEnvConfig)
    with pytest.raises(EnvError, match=r"`env` must be a HumanoidEnvConfig for task robot 'unitree_g1'"):
        VelocityEnvConfig(task=VelocityTaskConfig.unitree_g1(), env=QuadrupedEnvConfig())
    with pytest.raises(EnvError, match=r"`task.robot` must be one of"):
        VelocityEnvConfig(task=VelocityTaskConfig(robot="spot"))
    with pytest.raises(EnvError, match="`domain` must be 'sim' or 'real'"):
        g1_world_config("lab", num_envs=1)


def test_two_ppo_iterations_write_a_checkpoint_that_evaluates(tmp_path, capsys):
    from cli import eval as eval_cli
    from cli import train as train_cli
    from rwmu_rl.behaviour.evaluate import evaluate_policy
    from rwmu_rl.behaviour.ppo import load_policy

    run = tmp_path / "run"
    assert train_cli.main(["behaviour", "--task", "g1-velocity", "--out", str(run), "--num-envs", "4",
                           "--iterations", "2", "--save-interval", "1", "--no-randomize"]) == 0
    assert len((run / "curve.jsonl").read_text().splitlines()) == 2
    policy = load_policy(run / "policy_00002.pt")
    assert policy.meta["task"] == "g1-velocity" and policy.meta["action_scale"] == G1_ACTION_SCALE
    assert policy(torch.zeros(2, 99)).shape == (2, 29)
    score = evaluate_policy(run / "policy_00002.pt", "real", episodes=2, steps=20)
    assert score.mean_length_s <= 20 * 0.02 and -10.0 < score.normalized_return_mean < 2.5 / 1.5
    out = tmp_path / "score.json"
    assert eval_cli.main(["policy", "--task", "g1-velocity", "--policy", str(run / "policy_00000.pt"),
                          "--episodes", "1", "--out", str(out)]) == 0
    assert "sim: normalized return" in capsys.readouterr().out and json.loads(out.read_text())["episodes"] == 1
