"""ModelStack: K world models trained apart stepped as one model with all their heads."""

import pytest
import torch

from rwmu_models.config import WorldModelConfig
from rwmu_models.errors import ModelError
from rwmu_models.model import WorldModel
from rwmu_models.stack import ModelStack


def member(seed: int, *, ensemble_size: int, gru_hidden: int, state_dim: int = 5, aux_trunk: bool = False) -> WorldModel:
    torch.manual_seed(seed)
    model = WorldModel(WorldModelConfig(state_dim=state_dim, action_dim=2, privileged_dim=3, aux_trunk=aux_trunk,
                                        ensemble_size=ensemble_size, gru_hidden=gru_hidden, head_hidden=(8,)))
    g = torch.Generator().manual_seed(seed + 100)
    model.set_normalization({"state_mean": torch.randn(state_dim, generator=g),
                             "state_std": torch.rand(state_dim, generator=g) + 0.5,
                             "action_mean": torch.randn(2, generator=g), "action_std": torch.rand(2, generator=g) + 0.5})
    return model.eval()


@pytest.fixture
def pair():
    """Two members that differ in heads (3, 2), GRU width (16, 12), weights and normalization."""
    return member(0, ensemble_size=3, gru_hidden=16), member(1, ensemble_size=2, gru_hidden=12)


def history(batch=4, length=6):
    g = torch.Generator().manual_seed(7)
    return torch.randn(batch, length, 5, generator=g), torch.randn(batch, length, 2, generator=g)


@torch.no_grad()
def test_step_heads_runs_each_members_trajectories_on_its_own_gru_and_prices_all_heads(pair):
    a, b = pair
    stack = ModelStack([a, b])
    assert stack.config.ensemble_size == 5 and stack.init_hidden(4).shape == (2, 4, 28)
    states, actions = history()
    warm = stack.warmup(states[:, :-1], actions[:, :-1])
    torch.testing.assert_close(warm, torch.cat([a.warmup(states[:, :-1], actions[:, :-1]),
                                                b.warmup(states[:, :-1], actions[:, :-1])], dim=-1))
    heads = states[:, -1].expand(5, -1, -1).clone() + 0.1 * torch.arange(5.0)[:, None, None]  # parted trajectories
    hidden = warm[:, None].expand(-1, 5, -1, -1).reshape(2, 5 * 4, 28)
    pred, new = stack.step_heads(heads, actions[:, -1], hidden)
    pa, ha = a.step_heads(heads[:3], actions[:, -1], warm[..., :16][:, None].expand(-1, 3, -1, -1).reshape(2, 12, 16))
    pb, hb = b.step_heads(heads[3:], actions[:, -1], warm[..., 16:][:, None].expand(-1, 2, -1, -1).reshape(2, 8, 12))
    for key in ("head_states", "aleatoric_std", "privileged", "termination"):
        torch.testing.assert_close(pred[key], torch.cat([pa[key], pb[key]]))
    grid = new.view(2, 5, 4, 28)
    torch.testing.assert_close(grid[:, :3, :, :16].reshape(2, 12, 16), ha)
    torch.testing.assert_close(grid[:, 3:, :, 16:].reshape(2, 8, 12), hb)
    # u over all five heads in the first member's normalized units (default var-mean: population variance).
    z = (pred["head_states"] - a.state_mean) / a.state_std
    torch.testing.assert_close(pred["epistemic"], ((z - z.mean(0)) ** 2).mean(0).mean(-1))


@torch.no_grad()
def test_step_follows_one_of_all_heads_and_its_members_contacts(pair):
    a, b = pair
    stack = ModelStack([a, b])
    states, actions = history()
    hidden = stack.warmup(states[:, :-1], actions[:, :-1])
    head = torch.tensor([0, 2, 3, 4])
    pred, new = stack.step(states[:, -1], actions[:, -1], hidden, head)
    pa, _ = a.step(states[:, -1], actions[:, -1], hidden[..., :16])
    pb, _ = b.step(states[:, -1], actions[:, -1], hidden[..., 16:])
    every = torch.cat([pa["head_states"], pb["head_states"]])
    torch.testing.assert_close(pred["state"], every[head, torch.arange(4)])
    torch.testing.assert_close(pred["termination"], torch.cat([pa["termination"][:2], pb["termination"][2:]]))
    torch.testing.assert_close(pred["privileged"], torch.cat([pa["privileged"][:2], pb["privileged"][2:]]))
    mean, _ = stack.step(states[:, -1], actions[:, -1], hidden)
    torch.testing.assert_close(mean["state"], every.mean(0))
    assert new.shape == hidden.shape


@torch.no_grad()
def test_a_model_stacked_with_itself_keeps_its_mean_and_uncertainty(pair):
    # Duplicated heads have the same population variance: stacking adds nothing but the members' disagreement.
    a, _ = pair
    stack = ModelStack([a, a])
    states, actions = history()
    hidden = a.warmup(states[:, :-1], actions[:, :-1])
    solo, _ = a.step(states[:, -1], actions[:, -1], hidden)
    both, _ = stack.step(states[:, -1], actions[:, -1], torch.cat([hidden, hidden], dim=-1))
    torch.testing.assert_close(both["state"], solo["state"])
    torch.testing.assert_close(both["epistemic"], solo["epistemic"])


@torch.no_grad()
def test_a_member_with_its_own_aux_trunk_carries_both_trunks_in_its_slice(pair):
    a, _ = pair
    c = member(2, ensemble_size=2, gru_hidden=12, aux_trunk=True)
    stack = ModelStack([a, c])
    assert stack.init_hidden(4).shape == (2, 4, 16 + 24)
    states, actions = history()
    hidden = stack.warmup(states[:, :-1], actions[:, :-1])
    pred, new = stack.step(states[:, -1], actions[:, -1], hidden, torch.tensor([3, 4, 3, 4]))
    pc, hc = c.step(states[:, -1], actions[:, -1], hidden[..., 16:])
    torch.testing.assert_close(pred["termination"], pc["termination"])
    torch.testing.assert_close(new[..., 16:], hc)


def test_members_must_share_the_robot_layout(pair):
    a, _ = pair
    with pytest.raises(ModelError, match=r"stacked world model 1 has .* widths and domains \(6, 2, 3, 2, \(\)\)"):
        ModelStack([a, member(2, ensemble_size=2, gru_hidden=16, state_dim=6)])
    told = WorldModel(WorldModelConfig(state_dim=5, action_dim=2, privileged_dim=3, ensemble_size=2, gru_hidden=16,
                                       head_hidden=(8,), domains=("sim", "real")))
    with pytest.raises(ModelError, match=r"domains \(5, 2, 3, 2, \('sim', 'real'\)\).*same --domain-input"):
        ModelStack([a, told])
    with pytest.raises(ModelError, match="at least two"):
        ModelStack([a])
    with pytest.raises(ModelError, match="no teacher-forced pass"):
        ModelStack([a, a]).teacher_forced(*history())
