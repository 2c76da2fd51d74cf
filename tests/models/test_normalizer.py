"""The authors' fixed state normaliser and their Bessel-corrected uncertainty."""

import numpy as np
import pytest
import torch

from rwmu_models.config import TrainConfig, UncertaintyConfig
from rwmu_models.errors import ModelError
from rwmu_models.model import head_spread, normalization_stats
from rwmu_models.normalizer import authors_state_std, fixed_state_stats
from rwmu_models.train import build_trainer


def test_authors_stds_by_hand_in_the_anymal_d_order():
    std = authors_state_std(45)
    # base lin vel, ang vel, gravity: 0.5 0.5 0.1 | 0.3 0.3 0.5 | 0.02 0.02 0.04
    np.testing.assert_array_equal(std[:9], np.float32([0.5, 0.5, 0.1, 0.3, 0.3, 0.5, 0.02, 0.02, 0.04]))
    assert (std[9:21] == np.float32(0.15)).all()  # joint positions
    # joint velocities by joint type, legs LF RF LH RH each HAA HFE KFE
    np.testing.assert_array_equal(std[21:33], np.float32([1.0, 1.5, 2.5] * 4))
    assert (std[33:45] == 15.0).all()  # torques
    with pytest.raises(ModelError, match="anymal_d state \\(45 wide\\), the dataset's is 96 wide"):
        authors_state_std(96)


def test_fixed_stats_keep_the_data_means_and_replace_the_state_std():
    x = np.random.default_rng(0).normal(3.0, 2.0, size=(500, 45))
    stats = normalization_stats({"observation.state": x, "action": x[:, :12]})
    fixed = fixed_state_stats(stats, "authors")
    torch.testing.assert_close(fixed["state_mean"], stats["state_mean"])
    torch.testing.assert_close(fixed["state_std"], torch.from_numpy(authors_state_std(45)))
    torch.testing.assert_close(fixed["action_std"], stats["action_std"])  # actions keep the data's
    assert fixed_state_stats(stats, "data") is stats
    with pytest.raises(ModelError, match="`normalizer` must be one of data, authors"):
        fixed_state_stats(stats, "hand")
    with pytest.raises(ModelError, match="`normalizer` must be one of 'data', 'authors'"):
        TrainConfig(normalizer="hand")


def test_a_trainer_with_the_authors_normalizer_normalizes_by_their_stds():
    from tests.models.systems import oscillator_frames

    frames = oscillator_frames(num_episodes=3)
    small = {"ensemble_size": 2, "gru_hidden": 8, "head_hidden": (8,)}
    cfg = TrainConfig(iterations=2, batch_size=8, history=4, forecast=2, val_windows=8, precision="fp32")
    with pytest.raises(ModelError, match="anymal_d state"):  # the oscillator is 2 wide
        build_trainer(frames, dict(small), TrainConfig(**{**cfg.to_dict(), "normalizer": "authors"}))
    wide = frames.columns["observation.state"]
    frames.columns["observation.state"] = np.tile(wide, (1, 23))[:, :45].astype(np.float32)
    trainer = build_trainer(frames, dict(small), TrainConfig(**{**cfg.to_dict(), "normalizer": "authors"}))
    torch.testing.assert_close(trainer.model.state_std, torch.from_numpy(authors_state_std(45)))


def test_bessel_std_is_torch_std_over_heads():
    # Two heads at 0 and 2 in one dim: population std 1, Bessel std sqrt(2); summed over 3 such dims.
    means = torch.zeros(2, 1, 3)
    means[1] = 2.0
    pop = head_spread(means, UncertaintyConfig.parse("std-sum"), None)
    bessel = head_spread(means, UncertaintyConfig.parse("bstd-sum"), None)
    torch.testing.assert_close(pop, torch.tensor([3.0]))
    torch.testing.assert_close(bessel, torch.tensor([3 * 2 ** 0.5]))
    x = torch.randn(5, 7, 45)
    torch.testing.assert_close(head_spread(x, UncertaintyConfig.parse("bstd-sum"), None), x.std(dim=0).sum(-1))
