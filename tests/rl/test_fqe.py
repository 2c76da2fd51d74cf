"""Fitted-Q evaluation against values computed by hand."""

import pytest
import torch

from rwmu_rl.errors import PolicyError
from rwmu_rl.fqe import FQEConfig, episode_starts, fqe_values


class Constant(torch.nn.Module):
    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def forward(self, obs):
        return torch.full((obs.shape[0], 1), self.value)


def one_step_bandit(n=4096):
    """One-step episodes, reward -(a - 0.5)^2, every step a failure (no bootstrap): Q(s, a) = r(a)."""
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(n, 3, generator=g)
    action = torch.rand(n, 1, generator=g) * 2 - 1
    return {"obs": obs, "action": action, "reward": -(action[:, 0] - 0.5) ** 2, "next_obs": obs,
            "terminated": torch.ones(n, dtype=torch.bool), "truncated": torch.zeros(n, dtype=torch.bool)}


def test_fqe_values_each_policy_by_the_reward_of_its_action_and_ranks_them():
    tr = one_step_bandit()
    cfg = FQEConfig(steps=500, batch_size=256, lr=3e-3, hidden_dims=(64, 64))
    out = fqe_values([Constant(0.5), Constant(0.0), Constant(-1.0)], tr, torch.arange(0, 4096, 7), cfg)
    # by hand: r(0.5) = 0, r(0) = -0.25, r(-1) = -2.25
    assert out["estimate"] == pytest.approx([0.0, -0.25, -2.25], abs=0.08)
    assert out["estimate"][0] > out["estimate"][1] > out["estimate"][2]


def test_time_outs_bootstrap_and_failures_do_not():
    """Reward 1 every step: with every step a time-out, Q = 1 / (1 - gamma) = 2 at gamma 0.5; with failures, 1."""
    n = 2048
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(n, 2, generator=g)
    tr = {"obs": obs, "action": torch.zeros(n, 1), "reward": torch.ones(n), "next_obs": obs.roll(1, 0),
          "terminated": torch.zeros(n, dtype=torch.bool), "truncated": torch.ones(n, dtype=torch.bool)}
    cfg = FQEConfig(gamma=0.5, steps=500, batch_size=256, lr=3e-3, hidden_dims=(32, 32), target_tau=0.05)
    assert fqe_values([Constant(0.0)], tr, torch.arange(64), cfg)["estimate"][0] == pytest.approx(2.0, abs=0.1)
    tr["terminated"] = torch.ones(n, dtype=torch.bool)
    assert fqe_values([Constant(0.0)], tr, torch.arange(64), cfg)["estimate"][0] == pytest.approx(1.0, abs=0.05)


def test_episode_starts_skip_one_frame_episodes_and_bad_settings_are_refused():
    assert episode_starts([3, 1, 4]).tolist() == [0, 2]  # pairs 2, 0, 3: the third episode's first pair is row 2
    with pytest.raises(PolicyError, match="gamma in"):
        FQEConfig(gamma=1.0)
    with pytest.raises(PolicyError, match="episode starts"):
        fqe_values([Constant(0.0)], one_step_bandit(16), torch.zeros(0, dtype=torch.int64), FQEConfig(steps=1))
