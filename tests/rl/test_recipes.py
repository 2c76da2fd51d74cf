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
    b, im = c.budget, c.imagination
    assert (b.num_envs, b.steps_per_env, b.iterations, im.exits.horizon, im.starts.restart_every) == (8192, 24, 500,
                                                                                                     256, 0)
    assert (im.starts.warmup, im.exits.rule, im.pushes.interval, im.noise.form, c.penalty.uncertainty) == (
        "cold", "termination_head", (48, 96), "uniform", "bstd-sum")
    assert (c.ppo.init_std, c.ppo.obs_normalization, c.recipe) == (1.0, False, "authors")
    # Given options win, also where they equal the paper's default (0.5 is init_std's default).
    c = parse("--recipe", "authors", "--num-envs", "64", "--init-std", "0.5", "--push-interval", "0", "0")
    assert (c.get("num_envs"), c.get("init_std"), c.get("push_interval"), c.get("steps_per_env")) == (64, 0.5, (0, 0), 24)


def test_the_cloning_recipe_is_a_departure_that_needs_its_behaviour_policy(tmp_path):
    assert RECIPES["bc-clone"].departure and not RECIPES["authors"].departure
    with pytest.raises(ImaginationError, match="--recipe bc-clone needs --behaviour-policy"):
        PolicyTrainConfig.from_recipe("bc-clone", dataset="d@v1")
    bc = tmp_path / "bc.pt"
    c = parse("--recipe", "bc-clone", "--behaviour-policy", str(bc))
    assert (c.behaviour.clone_epochs, c.behaviour.weight, c.penalty.lambda_) == (8, 0.0, 0.25)
    assert c.penalty.reference == str(bc) and c.behaviour.policy == bc


def test_unknown_recipes_and_bad_values_are_refused_before_any_model_loads():
    with pytest.raises(ImaginationError, match="`recipe` must be one of paper, authors, bc-clone"):
        PolicyTrainConfig.from_recipe("fast", dataset="d@v1")
    with pytest.raises(ImaginationError, match=r"`init_std` \(ppo.init_std, --init-std\) must be a finite number > 0"):
        PolicyTrainConfig.from_settings(dataset="d@v1", init_std=0.0)
    from rwmu_rl.policy_config import PPOSettings

    with pytest.raises(ImaginationError, match="must be a finite number > 0"):  # a group checks itself when built
        PPOSettings(init_std=float("nan"))


def test_help_shows_every_recipe_and_the_recipe_options_defaults(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["policy", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in RECIPES:
        assert f"{name}:" in text
    assert "--warmup {warm,cold}" in text and "(default: warm)" in text and "(default: termination_head)" in text


def test_a_runs_run_json_repeats_it_and_set_and_options_win(tmp_path):
    """--config takes a run.json (every setting, as train_policy writes it: the tree); --set wins over it, options
    over both; a flat run.json of the runs before the tree loads the same."""
    import json

    from rwmu_rl.policy_training import _write_run

    first = parse("--recipe", "authors", "--num-envs", "64", "--ensemble-with", "a.pt", "b.pt")
    _write_run(tmp_path, first)
    run = tmp_path / "run.json"
    assert json.loads(run.read_text())["imagination"]["pushes"]["interval"] == [48, 96]
    assert parse("--config", str(run)) == first  # the recipe too comes back from the file
    flat = tmp_path / "flat.json"
    flat.write_text(json.dumps(first.settings(), default=str))
    assert parse("--config", str(flat)) == first
    c = parse("--config", str(run), "--set", "exits=head_and_rules", "--set", "push_interval=[0,0]",
              "--set", "num_envs=128", "--num-envs", "32")
    assert [c.get(k) for k in ("exits", "push_interval", "num_envs", "recipe", "imagination.starts.warmup")] == [
        "head_and_rules", (0, 0), 32, "authors", "cold"]
    assert parse("--config", str(run), "--recipe", "paper").recipe == "paper"


def test_bad_config_and_set_values_are_one_error_naming_the_key(tmp_path):
    with pytest.raises(ImaginationError, match=r"--set: 'exit' is no setting .*did you mean 'exits'"):
        parse("--set", "exit=head_and_rules")
    with pytest.raises(ImaginationError, match="write KEY=VALUE"):
        parse("--set", "exits")
    with pytest.raises(ImaginationError, match=r"`exits` \(imagination.exits.rule, --exits\) must be one of"):
        parse("--set", "exits=everything")
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    with pytest.raises(ImaginationError, match="must hold a JSON object"):
        parse("--config", str(bad))
    with pytest.raises(ImaginationError, match="cannot read it as JSON"):
        parse("--config", str(tmp_path / "missing.json"))


def test_dotted_names_and_nested_files_set_the_same_fields_as_run_json_keys(tmp_path):
    import json

    from rwmu_rl.policy_config import SETTING_KEYS

    assert parse("--set", "imagination.exits.rule=head_and_rules", "--set", "penalty.lambda=0.5") == parse(
        "--set", "exits=head_and_rules", "--set", "penalty_lambda=0.5")
    first = parse("--recipe", "authors", "--num-envs", "64", "--ensemble-with", "a.pt")
    tree = first.to_dict()
    assert tree["imagination"]["exits"]["rule"] == "termination_head" and tree["budget"]["num_envs"] == 64
    assert tree["imagination"]["pushes"]["interval"] == [48, 96] and tree["algo"] == "mopo-ppo"
    nested = tmp_path / "nested.json"
    nested.write_text(json.dumps(tree))
    assert parse("--config", str(nested)) == first
    # every field but the per-run ones has one name in the tree or at its top, and no two names share a field
    assert len(set(SETTING_KEYS.values())) == len(SETTING_KEYS)
    assert set(SETTING_KEYS.values()) | {k for k in tree if not isinstance(tree[k], dict)} == set(first.settings())


def test_dotted_name_errors_say_what_to_name(tmp_path):
    with pytest.raises(ImaginationError, match=r"'imagination.exit.rule' is no setting .*did you mean 'imagination.exits.rule'"):
        parse("--set", "imagination.exit.rule=head_and_rules")
    with pytest.raises(ImaginationError, match=r"'imagination.exits' is a group.*imagination.exits.rule, imagination.exits.horizon"):
        parse("--set", "imagination.exits=head_and_rules")
    with pytest.raises(ImaginationError, match="sets `exits`, which is given twice"):
        parse("--set", "exits=head_and_rules", "--set", "imagination.exits.rule=termination_head")


def test_settings_lists_every_setting_and_exits(capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(["policy", "--settings"])  # no --dataset needed, as for --help
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert "imagination.exits.rule" in text and "--no-obs-normalization" in text and "1 for mopo-ppo" in text
    lines = text.splitlines()[1:]
    assert {line.split()[1] for line in lines} == set(PolicyTrainConfig(dataset="d").settings()) - {"out", "resume"}


def test_a_sweep_takes_dotted_names_as_the_fields_they_stand_for():
    from cli.sweep import sweep_grid

    args = build_parser().parse_args(["sweep", "--world-model", "w.pt", "--dataset", "d@v1", "--lambda", "0,1",
                                      "--sweep", "imagination.noise.obs=0.5,1", "--sweep", "push_interval=[48,96]"])
    assert sweep_grid(args) == {"penalty_lambda": [0.0, 1.0], "obs_noise": [0.5, 1], "push_interval": [(48, 96)]}
    args = build_parser().parse_args(["sweep", "--world-model", "w.pt", "--dataset", "d@v1", "--lambda", "0,1",
                                      "--sweep", "penalty.lambda=2,3"])
    with pytest.raises(ImaginationError, match="given twice"):
        sweep_grid(args)


def test_the_nested_config_gives_the_imagination_the_authors_recipe_names():
    """What the env receives, written out by hand: the nested config maps every group onto ImaginationConfig as the
    flat config did (checked against the flat config's code on five recipes and option sets when it was replaced)."""
    from rwmu_rl.imagination.config import ImaginationConfig
    from rwmu_rl.policy_training import imagination_config

    c = parse("--recipe", "authors", "--world-model", "w.pt", "--seed", "3")
    assert imagination_config(c, "d@v1", "cat") == ImaginationConfig(
        world_model="w.pt", dataset="d@v1", catalog="cat", num_envs=8192, history=32, max_episode_length=256,
        restart_every=0, penalty_lambda=1.0, uncertainty="bstd-sum", obs_noise=1.0, obs_noise_form="uniform",
        domain="real", gravity="predicted", warmup="cold", exits="termination_head", push_interval=(48, 96),
        push_speed=0.5, penalty_reference="none", head_mode="random_per_env", feedback="mean", seed=3)
    sac = parse("--algo", "mbpo", "--world-model", "w.pt", "--rollout-length", "7", "--penalty-reference", "data")
    im = imagination_config(sac, "d@v1", "cat")
    assert (im.max_episode_length, im.restart_every, im.penalty_lambda, im.penalty_reference) == (7, 0, 0.0, "none")
