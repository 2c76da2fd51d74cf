"""WorldModel: batched heads, head isolation, step/warmup/rollout consistency, uncertainty definitions."""

import pytest
import torch

from rwmu_models.config import UncertaintyConfig, WorldModelConfig
from rwmu_models.errors import ModelError
from rwmu_models.model import EnsembleLinear, WorldModel
from rwmu_models.reference import head_forward, naive_forecast


def tiny_model(ensemble_size=4, **kw) -> WorldModel:
    torch.manual_seed(0)
    cfg = WorldModelConfig(state_dim=5, action_dim=2, privileged_dim=3, ensemble_size=ensemble_size,
                           gru_hidden=16, head_hidden=(8, 8), **kw)
    model = WorldModel(cfg)
    g = torch.Generator().manual_seed(1)
    model.set_normalization({"state_mean": torch.randn(5, generator=g), "state_std": torch.rand(5, generator=g) + 0.5,
                             "action_mean": torch.randn(2, generator=g), "action_std": torch.rand(2, generator=g) + 0.5})
    return model


def windows(batch=6, length=10, seed=2):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, length, 5, generator=g), torch.randn(batch, length, 2, generator=g)


def test_ensemble_linear_equals_per_head_loop():
    torch.manual_seed(0)
    layer = EnsembleLinear(5, 7, 3)
    shared, per_head = torch.randn(11, 7), torch.randn(5, 11, 7)
    for b in range(5):
        ref_shared = shared @ layer.weight[b] + layer.bias[b]
        ref_own = per_head[b] @ layer.weight[b] + layer.bias[b]
        torch.testing.assert_close(layer(shared)[b], ref_shared, rtol=1e-6, atol=1e-6)
        torch.testing.assert_close(layer(per_head)[b], ref_own, rtol=1e-6, atol=1e-6)


def test_heads_as_one_op_equal_naive_loop_with_gru_rerun_per_head():
    model = tiny_model()
    states, actions = windows()
    with torch.no_grad():
        fast = model.forecast(states, actions, history=6)
        slow = naive_forecast(model, states, actions, history=6)
        features = torch.randn(9, 16)
        delta, log_std = model._heads(features)
        for b in range(4):
            d_b, l_b = head_forward(model, features, b)
            torch.testing.assert_close(delta[b], d_b, rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(log_std[b], l_b, rtol=1e-5, atol=1e-6)
    assert fast["mean"].shape == (4, 6, 4, 5) and fast["termination"].shape == (4, 6, 4)
    for key in slow:
        torch.testing.assert_close(fast[key], slow[key], rtol=1e-5, atol=1e-5)


def test_perturbing_one_heads_feedback_changes_no_other_head():
    """Head 2's fed-back predictions change (its output bias moves); heads 0, 1, 3 must not move at all."""
    model = tiny_model()
    states, actions = windows()
    with torch.no_grad():
        before = model.forecast(states, actions, history=6)
        model.head_out.bias[2] += 0.5
        after = model.forecast(states, actions, history=6)
    others = [0, 1, 3]
    for key in ("mean", "log_std", "privileged", "termination"):
        torch.testing.assert_close(after[key][others], before[key][others], rtol=0, atol=1e-6)
    assert (after["mean"][2] - before["mean"][2]).abs().min() > 1e-3  # every step of head 2 moved
    # Its later-step contact/termination outputs moved too: they read head 2's own GRU state.
    assert (after["termination"][2, :, 1:] - before["termination"][2, :, 1:]).abs().max() > 1e-4


def test_warmup_then_step_equals_teacher_forced_first_prediction():
    model = tiny_model()
    states, actions = windows()
    with torch.no_grad():
        ref = model.forecast(states, actions, history=6)
        hidden = model.warmup(states[:, :5], actions[:, :5])
        pred, new_hidden = model.step(states[:, 5], actions[:, 5], hidden)
    assert new_hidden.shape == (2, 6, 16) and hidden.shape == (2, 6, 16)
    torch.testing.assert_close(model.normalize_state(pred["head_states"]), ref["mean"][:, :, 0], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(pred["state"], pred["head_states"].mean(dim=0))
    torch.testing.assert_close(pred["termination"], torch.sigmoid(ref["termination"][0, :, 0]))
    assert pred["privileged"].shape == (6, 3) and pred["epistemic"].shape == (6,)
    assert pred["aleatoric_std"].shape == (6, 5) and (pred["aleatoric_std"] > 0).all()


def test_single_head_rollout_equals_forecast():
    """With B = 1 the ensemble mean is the head's mean, so imagination's rollout equals training's forecast."""
    model = tiny_model(ensemble_size=1)
    states, actions = windows()
    with torch.no_grad():
        ref = model.forecast(states, actions, history=6)
        roll = model.rollout(states[:, :6], actions[:, :6], actions[:, 6:9])
    torch.testing.assert_close(model.normalize_state(roll["state"]), ref["mean"][0], rtol=1e-5, atol=1e-5)
    assert roll["head_states"].shape == (1, 6, 4, 5)
    assert torch.equal(roll["epistemic"], torch.zeros(6, 4))  # one head: no disagreement


def test_per_env_head_selects_that_heads_mean_and_std():
    model = tiny_model()
    states, actions = windows()
    head = torch.tensor([0, 1, 2, 3, 0, 1])
    with torch.no_grad():
        hidden = model.warmup(states[:, :5], actions[:, :5])
        mean_pred, _ = model.step(states[:, 5], actions[:, 5], hidden)
        own, _ = model.step(states[:, 5], actions[:, 5], hidden, head=head)
    rows = torch.arange(6)
    torch.testing.assert_close(own["state"], mean_pred["head_states"][head, rows])
    torch.testing.assert_close(own["epistemic"], mean_pred["epistemic"])  # always over all heads


@pytest.mark.parametrize(("stat", "reduce", "space", "expected"), [
    # head means (normalized) [[0, 0], [2, 4]]: per-dim population variance [1, 4], std [1, 2]
    ("var", "mean", "normalized", 2.5),   # (1 + 4) / 2
    ("var", "sum", "normalized", 5.0),    # 1 + 4
    ("std", "mean", "normalized", 1.5),   # (1 + 2) / 2
    ("std", "sum", "normalized", 3.0),    # 1 + 2
    # raw = normalized * std [3, 0.5] + mean: raw spread [6, 2] -> variance [9, 1], std [3, 1]
    ("var", "mean", "raw", 5.0),          # (9 + 1) / 2
    ("std", "sum", "raw", 4.0),           # 3 + 1
])
def test_epistemic_definitions_by_hand(stat, reduce, space, expected):
    cfg = WorldModelConfig(state_dim=2, action_dim=1, ensemble_size=2, gru_hidden=4, head_hidden=(4,),
                           uncertainty=UncertaintyConfig(stat=stat, reduce=reduce, space=space))
    model = WorldModel(cfg)
    model.set_normalization({"state_mean": torch.tensor([1.0, -1.0]), "state_std": torch.tensor([3.0, 0.5])})
    means = torch.tensor([[[0.0, 0.0]], [[2.0, 4.0]]])  # (B=2, n=1, S=2)
    assert model.epistemic(means).item() == pytest.approx(expected)


def test_config_errors_name_the_field():
    with pytest.raises(ModelError, match="`ensemble_size` must be an integer >= 1, got 0"):
        WorldModelConfig(state_dim=3, action_dim=1, ensemble_size=0)
    with pytest.raises(ModelError, match="`stat` must be one of 'var', 'std', 'bstd', got 'max'"):
        UncertaintyConfig(stat="max")
    with pytest.raises(ModelError, match="`log_std_min` must be below `log_std_max`"):
        WorldModelConfig(state_dim=3, action_dim=1, log_std_min=1.0, log_std_max=0.0)
    model = tiny_model()
    with pytest.raises(ModelError, match="normalization `state_mean` has shape"):
        model.set_normalization({"state_mean": torch.zeros(4)})


def test_config_round_trips_through_dict():
    cfg = WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8,
                           uncertainty=UncertaintyConfig(stat="std", reduce="sum"))
    assert WorldModelConfig.from_dict(cfg.to_dict()) == cfg


def test_aux_trunk_is_teacher_forced_in_training_and_carried_in_imagination():
    """With its own trunk the termination head reads the true frames in training, whatever the heads feed back, and
    imagination (warmup + step, step_heads) carries both trunks' states and reproduces those logits on true frames."""
    model = tiny_model(aux_trunk=True)
    plain = tiny_model()
    assert sum(p.numel() for p in model.parameters()) > sum(p.numel() for p in plain.parameters())
    states, actions = windows()
    with torch.no_grad():
        out = model.forecast(states, actions, history=6)
        tf = model.teacher_forced(states, actions)
        # frames 6..9 labelled from the true frames 0..8: the teacher-forced one-step predictions 6..9
        torch.testing.assert_close(torch.sigmoid(out["termination"]), tf["termination"][None, :, 5:9].expand(4, -1, -1),
                                   rtol=1e-5, atol=1e-6)
        model.head_out.bias.add_(3.0)  # every head now feeds back something else; the labels' logits must not move
        moved = model.forecast(states, actions, history=6)
        assert not torch.allclose(moved["mean"], out["mean"])
        torch.testing.assert_close(moved["termination"], out["termination"])
        torch.testing.assert_close(moved["privileged"], out["privileged"])
        model.head_out.bias.sub_(3.0)
        hidden = model.warmup(states[:, :5], actions[:, :5])
        assert hidden.shape == (2, 6, 32) and model.init_hidden(6).shape == (2, 6, 32) and model.hidden_width == 32
        pred, hidden = model.step(states[:, 5], actions[:, 5], hidden)
        torch.testing.assert_close(model.normalize_state(pred["head_states"]), out["mean"][:, :, 0], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(pred["termination"], tf["termination"][:, 5], rtol=1e-5, atol=1e-6)
        pred, _ = model.step(states[:, 6], actions[:, 6], hidden)  # a true frame in: the second label as trained
        torch.testing.assert_close(pred["termination"], tf["termination"][:, 6], rtol=1e-5, atol=1e-6)
        heads, h2 = model.step_heads(states[:, 6].expand(4, -1, -1), actions[:, 6], hidden.repeat(1, 4, 1))
        assert h2.shape == (2, 24, 32)
        torch.testing.assert_close(heads["termination"], tf["termination"][None, :, 6].expand(4, -1), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="aux_trunk"):
        naive_forecast(model, states, actions, history=6)
    assert WorldModelConfig.from_dict(model.config.to_dict()).aux_trunk
    old = plain.config.to_dict()
    del old["aux_trunk"]  # a checkpoint written before the setting existed loads as the shared trunk
    assert not WorldModelConfig.from_dict(old).aux_trunk
