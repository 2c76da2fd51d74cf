"""Named recipes of ``rwmu-train policy --recipe``: what each sets, and that options given win."""

import pytest

from cli.train import build_parser, policy_config
from rwmu_rl.errors import ImaginationError
from rwmu_rl.policy_training import PolicyTrainConfig
from rwmu_rl.recipes import RECIPES


def parse(*argv: str) -> PolicyTrainConfig:
    return policy_config(build_parser().parse_args(["policy", "--dataset", "d@v1", *argv]))


def test_no_recipe_is_the_paper_recipe_with_todays_defaults():
    assert parse() == PolicyTrainConfig(dataset="d@v1")
    assert PolicyTrainConfig(dataset="d@v1").recipe == "paper" and not RECIPES["paper"].settings


def test_the_authors_recipe_sets_their_offline_settings_and_options_win():
    c = parse("--recipe", "authors")
    assert (c.num_envs, c.steps_per_env, c.iterations, c.horizon, c.restart_every) == (8192, 24, 500, 256, 0)
    assert (c.warmup, c.exits, c.push_interval, c.obs_noise_form, c.uncertainty) == (
        "cold", "termination_head", (48, 96), "uniform", "bstd-sum")
    assert (c.init_std, c.obs_normalization, c.recipe) == (1.0, False, "authors")
    # Given options win, also where they equal the paper's default (0.5 is init_std's default).
    c = parse("--recipe", "authors", "--num-envs", "64", "--init-std", "0.5", "--push-interval", "0", "0")
    assert (c.num_envs, c.init_std, c.push_interval, c.steps_per_env) == (64, 0.5, (0, 0), 24)


def test_the_cloning_recipe_is_a_departure_that_needs_its_behaviour_policy(tmp_path):
    assert RECIPES["bc-clone"].departure and not RECIPES["authors"].departure
    with pytest.raises(ImaginationError, match="--recipe bc-clone needs --behaviour-policy"):
        PolicyTrainConfig.from_recipe("bc-clone", dataset="d@v1")
    bc = tmp_path / "bc.pt"
    c = parse("--recipe", "bc-clone", "--behaviour-policy", str(bc))
    assert (c.behaviour_clone_epochs, c.behaviour_weight, c.penalty_lambda) == (8, 0.0, 0.25)
    assert c.penalty_reference == str(bc) and c.behaviour_policy == bc


def test_unknown_recipes_and_bad_values_are_refused_before_any_model_loads():
    with pytest.raises(ImaginationError, match="`recipe` must be one of paper, authors, bc-clone"):
        PolicyTrainConfig.from_recipe("fast", dataset="d@v1")
    with pytest.raises(ImaginationError, match="`init_std` must be a finite number > 0"):
        PolicyTrainConfig(dataset="d@v1", init_std=0.0)


def test_help_shows_every_recipe_and_the_recipe_options_defaults(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["policy", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in RECIPES:
        assert f"{name}:" in text
    assert "--warmup {warm,cold}" in text and "(default: warm)" in text and "(default: termination_head)" in text
