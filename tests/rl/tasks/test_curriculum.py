import pytest
import torch

from rwmu_rl.behaviour.ppo import BehaviourConfig
from rwmu_rl.tasks.curriculum import penalty_ramp, scale_penalties


def test_penalty_ramp_is_linear_from_start_to_one_then_flat():
    assert [penalty_ramp(0.1, 400, i) for i in (0, 100, 200, 400, 800)] == pytest.approx([0.1, 0.325, 0.55, 1.0, 1.0])
    assert penalty_ramp(0.1, 0, 0) == 1.0  # no ramp: no curriculum
    # The behaviour runs' schedule is this ramp (a 0-iteration ramp there reaches 1 at iteration 1).
    beh = BehaviourConfig(penalty_start=0.2, penalty_ramp_iterations=10)
    assert [beh.penalty_scale(i) for i in (0, 5, 10)] == pytest.approx([0.2, 0.6, 1.0])


def test_scale_penalties_scales_only_negative_weight_terms():
    terms = {"track": torch.tensor([1.0, 2.0]), "torque": torch.tensor([-0.5, -1.0]), "off": torch.tensor([0.0, 0.0])}
    weights = {"track": 1.0, "torque": -2e-5, "off": 0.0}
    torch.testing.assert_close(scale_penalties(terms, weights, 0.1), torch.tensor([0.95, 1.9]))


def test_the_mujoco_env_scores_with_its_tasks_scale():
    from rwmu_rl.envs.velocity_env import VelocityEnv, world_config

    env = VelocityEnv(world_config("sim", num_envs=2, seed=0))
    env.penalty_scale = 0.0  # what `rwmu-train behaviour`'s curriculum sets
    assert env.tracking.penalty_scale == 0.0
    _, reward, _, _ = env.step(torch.zeros(2, 12))
    weights = dict(env.task.weights.items())
    torch.testing.assert_close(reward, sum(v for k, v in env.last_terms.items() if weights[k] > 0))
