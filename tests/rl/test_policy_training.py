"""`rwmu-train policy` is a typed config and one library call: the flags' defaults are the config's, and the
decisions the CLI once made (default lambda, learner checks) hold when the library is called directly."""

from pathlib import Path

import pytest

from cli.imagination_args import RecipeDefault
from cli.train import build_parser, policy_config
from rwmu_data.catalog import Catalog
from rwmu_rl.errors import ImaginationError
from rwmu_rl.policy_training import PolicyTrainConfig, train_policy
from tests.factories import make_dataset


def test_every_policy_flag_defaults_to_the_configs_value():
    args = build_parser().parse_args(["policy", "--dataset", "d@v1", "--catalog", "c"])
    config = PolicyTrainConfig(dataset="d@v1", catalog=Path("c"))
    # A recipe may replace a marked default (RecipeDefault); the value it shows is the config's.
    shown = {k: getattr(args, k) for k in config.settings()}
    shown = {k: v.value if isinstance(v, RecipeDefault) else v for k, v in shown.items()}
    assert shown == config.settings()
    assert policy_config(args) == config


def test_the_default_lambda_follows_the_learner_and_bad_settings_fail_before_any_work(tmp_path):
    assert PolicyTrainConfig(dataset="d", algo="mopo-ppo").resolved_lambda() == 1.0
    assert PolicyTrainConfig(dataset="d", algo="mopo").resolved_lambda() == 1.0
    assert PolicyTrainConfig(dataset="d", algo="mbpo-ppo").resolved_lambda() == 0.0
    assert PolicyTrainConfig.from_settings(dataset="d", algo="mopo-ppo", penalty_lambda=0.5).resolved_lambda() == 0.5
    with pytest.raises(ImaginationError, match=r"`algo` \(--algo\) must be one of"):
        PolicyTrainConfig(dataset="d", algo="ppo")
    catalog = Catalog(tmp_path / "catalog")
    ref = make_dataset(catalog, "tiny", [6, 5])
    said = []
    base = {"dataset": str(ref), "catalog": str(catalog.root)}
    with pytest.raises(ImaginationError, match="give --world-model"):
        train_policy(PolicyTrainConfig(algo="mopo-ppo", **base), say=said.append)
    with pytest.raises(ImaginationError, match="has no uncertainty penalty"):  # raised before the model is read
        train_policy(PolicyTrainConfig.from_settings(algo="mbpo-ppo", world_model="missing.pt", penalty_lambda=1.0,
                                                     **base),
                     say=said.append)
    assert said == []


def test_the_library_call_trains_a_dataset_learner_and_reports_through_say(tmp_path):
    catalog = Catalog(tmp_path / "catalog")
    ref = make_dataset(catalog, "tiny", [6, 5], failed=[False, True])
    said = []
    policy = train_policy(PolicyTrainConfig.from_settings(algo="bc", dataset=str(ref), catalog=str(catalog.root),
                                                          gradient_steps=3, out=tmp_path / "bc"), say=said.append)
    assert policy == tmp_path / "bc" / "policy.pt" and policy.exists()
    assert said[0].startswith("training BC on tiny@v1: 9 transitions, 1 terminal; 3 gradient steps")
    assert said[-1].startswith(f"  policy {policy}")
