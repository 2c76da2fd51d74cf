"""Behaviour cloning and IQL: the dataset learners a user tries first, in our policy format."""

import pytest
import torch

from rwmu_rl.algorithms.bc import BCConfig, policy_meta, train_bc
from rwmu_rl.algorithms.iql import IQLConfig, train_iql
from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.behaviour.export import export_policy
from rwmu_rl.behaviour.ppo import PPOConfig, load_policy
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def bandit(n=4096, seed=0):
    """One-step episodes from 8 states, each logged with action +0.5 (reward 1) or -0.5 (reward 0) on every joint,
    half and half."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(8, 48, generator=g)[torch.arange(n) % 8]
    good = torch.rand(n, generator=g) < 0.5
    action = torch.where(good[:, None], 0.5, -0.5).expand(n, 12).clone()
    return {"obs": obs, "action": action, "reward": good.float(), "next_obs": obs.clone(),
            "terminated": torch.ones(n, dtype=torch.bool), "truncated": torch.zeros(n, dtype=torch.bool)}


def meta():
    task = VelocityTaskConfig.anymal_d()
    return policy_meta("anymal-velocity", 48, 12, 0.5, list(task.default_joint_pos), PPOConfig(), "x", {})


def test_bc_averages_the_logged_actions_and_iql_takes_the_better_ones(tmp_path):
    data = bandit()
    train_bc(data, BCConfig(batch_size=512), 300, meta=meta(), out=tmp_path / "bc")
    train_iql(data, IQLConfig(batch_size=256, lr=1e-3, hidden_dims=(64, 64)), 800, meta=meta(), out=tmp_path / "iql")
    obs = bandit(64)["obs"]
    bc = load_policy(tmp_path / "bc" / "policy.pt")(obs).mean()
    iql = load_policy(tmp_path / "iql" / "policy.pt")(obs).mean()
    # BC: the mean of +-0.5, drawn half and half. IQL: V is the 0.7-expectile of Q in {0, 1}, 0.7; the good action
    # weighs exp(3 * 0.3) against exp(-3 * 0.7), e^3 = 20 to 1: its mean lies near 0.5 * 19 / 21 = 0.45.
    assert abs(float(bc)) < 0.1
    assert float(iql) > 0.3


def test_bc_policy_scores_and_exports_like_any_policy(tmp_path):
    train_bc(bandit(512), BCConfig(batch_size=128), 20, meta=meta(), out=tmp_path)
    policy = load_policy(tmp_path / "policy.pt")
    assert policy.meta["algorithm"] == "BC" and policy.meta["task"] == "anymal-velocity"
    score = evaluate_policy(tmp_path / "policy.pt", "sim", episodes=2, steps=10)
    assert score.episodes == 2
    assert export_policy(tmp_path / "policy.pt", tmp_path / "bc.onnx").is_file()


def test_configs_refuse_bad_values():
    from rwmu_rl.algorithms.sac import SACError

    with pytest.raises(SACError, match="expectile"):
        IQLConfig(expectile=0.3)
    with pytest.raises(SACError):
        BCConfig(lr=0)
