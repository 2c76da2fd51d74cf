"""Policy evaluation and the collect / eval commands on tiny budgets."""

import json

import pytest

from cli import data as data_cli
from cli import eval as eval_cli
from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.behaviour.ppo import BehaviourConfig, load_policy, train_behaviour


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    out = tmp_path_factory.mktemp("policy")
    train_behaviour(BehaviourConfig(num_envs=4, iterations=0), out)
    return out / "policy_00000.pt"


def test_policy_checkpoint_round_trip_is_weights_only(policy):
    import torch

    p = load_policy(policy)
    assert p.meta["obs_dim"] == 48 and p(torch.zeros(2, 48)).shape == (2, 12)


def test_standing_policy_scores_between_zero_and_one(policy):
    score = evaluate_policy(policy, "sim", episodes=4, steps=50)
    # The initial policy's mean action is ~0: the robot stands, earning part of the tracking reward, no failure.
    assert 0.0 < score.normalized_return_mean < 1.0 and score.failure_rate == 0.0
    assert score.mean_length_s == pytest.approx(50 * 0.02)


def test_eval_cli_prints_and_saves(policy, tmp_path, capsys):
    out = tmp_path / "score.json"
    assert eval_cli.main(["policy", "--policy", str(policy), "--episodes", "2", "--domain", "real",
                          "--out", str(out)]) == 0
    assert "real: normalized return" in capsys.readouterr().out
    assert json.loads(out.read_text())["episodes"] == 2


def test_collect_cli_with_ingest(policy, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RWMU_CATALOG", str(tmp_path / "catalog"))
    code = data_cli.main(["collect", "--tier", "expert", "--domain", "sim", "--transitions", "120",
                          "--out", str(tmp_path / "logs"), "--policy", str(policy), "--num-envs", "2",
                          "--deterministic", "--ingest", "tiny-sim"])
    out = capsys.readouterr().out
    assert code == 0 and "recorded 120 transitions" in out and "created tiny-sim@v1" in out


def test_collect_without_shipped_tiers_says_what_to_do(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("rwmu_rl.behaviour.tiers.shipped_dir", lambda task="anymal-velocity": tmp_path)
    code = data_cli.main(["collect", "--tier", "expert", "--domain", "sim", "--transitions", "10",
                          "--out", str(tmp_path / "logs")])
    assert code == 2 and "tiers.json does not exist" in capsys.readouterr().err


def test_behaviour_then_tiers_cli(tmp_path, capsys):
    from cli import train as train_cli
    from rwmu_rl.behaviour.tiers import tier_policies

    run, ship = tmp_path / "run", tmp_path / "ship"
    assert train_cli.main(["behaviour", "--out", str(run), "--num-envs", "4", "--iterations", "2",
                           "--save-interval", "1", "--steps-per-env", "8"]) == 0
    curve = [json.loads(line) for line in (run / "curve.jsonl").read_text().splitlines()]
    assert curve[-1]["env_steps"] == 2 * 8 * 4  # iterations x --steps-per-env x envs
    assert sorted(p.name for p in run.glob("policy_*.pt")) == ["policy_00000.pt", "policy_00001.pt",
                                                               "policy_00002.pt"]
    assert train_cli.main(["tiers", "--run", str(run), "--out", str(ship), "--episodes", "2", "--eval-steps", "10"]) == 0
    index = json.loads((ship / "tiers.json").read_text())
    assert index["tiers"]["random"] == ["policy_00000.pt"] and index["tiers"]["expert"] == ["policy_00002.pt"]
    assert index["tiers"]["medium"][0] != "policy_00002.pt" and "real_score" in index and len(index["curve"]) == 2
    assert tier_policies("expert", ship) == [str(ship / "policy_00002.pt")]
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_export_matches_the_policy(policy, tmp_path, capsys, fmt):
    import numpy as np
    import torch

    from cli import export as export_cli

    out = tmp_path / ("policy.onnx" if fmt == "onnx" else "policy.ts.pt")
    assert export_cli.main(["--policy", str(policy), "--format", fmt, "--out", str(out)]) == 0
    obs = torch.randn(5, 48)
    expected = load_policy(policy)(obs).numpy()
    if fmt == "onnx":
        import onnxruntime

        got = onnxruntime.InferenceSession(str(out)).run(None, {"obs": obs.numpy()})[0]
    else:
        got = torch.jit.load(str(out))(obs).detach().numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    layout = json.loads((tmp_path / (out.name + ".json")).read_text())
    assert layout["obs_dim"] == 48 and layout["observation"]["last_action"] == [36, 48]
    assert layout["action_scale"] == 0.5 and "exported" in capsys.readouterr().out


def test_any_policy_callable_scores_like_its_checkpoint():
    """A policy from another library is scored by passing a callable (observations -> actions) and the task."""
    import numpy as np

    from rwmu_rl.behaviour.ppo import PolicyError, load_policy
    from rwmu_rl.behaviour.tiers import tier_policies

    path = tier_policies("expert")[0]
    by_path = evaluate_policy(path, "real", episodes=4, steps=30)
    policy = load_policy(path)
    as_numpy = evaluate_policy(lambda obs: np.asarray(policy(obs)), "real", episodes=4, steps=30,
                               task="anymal-velocity")  # e.g. a d3rlpy algo's predict on numpy arrays
    assert as_numpy == by_path
    with pytest.raises(PolicyError, match="carries no task"):
        evaluate_policy(lambda obs: obs[:, :12] * 0, "sim", episodes=1, steps=1)


def test_random_policy_spec_scores_as_the_floor_of_a_ranking():
    """``random:STD`` stands for a policy anywhere a checkpoint does: seeded Gaussian actions of that std."""
    import torch

    from rwmu_rl.behaviour.ppo import PolicyError, RandomPolicy
    from rwmu_rl.behaviour.tiers import tier_policies

    p = load_policy("random:1.0")
    assert isinstance(p, RandomPolicy) and p.meta["task"] == "anymal-velocity" and p.meta["num_actions"] == 12
    a = p(torch.zeros(4096, 48))
    assert a.shape == (4096, 12) and abs(float(a.std()) - 1.0) < 0.02 and abs(float(a.mean())) < 0.02
    torch.testing.assert_close(load_policy("random:1.0")(torch.zeros(4096, 48)), a)  # seeded: the same draws
    assert load_policy("random:0.5:g1-velocity").meta["num_actions"] == 29
    for bad in ("random:0", "random:x", "random:1:no-such-task", "random:1:a:b"):
        with pytest.raises(PolicyError):
            load_policy(bad)
    random = evaluate_policy("random:1.0", "sim", episodes=4, steps=100)
    expert = evaluate_policy(tier_policies("expert")[0], "sim", episodes=4, steps=100)
    assert random.normalized_return_mean < expert.normalized_return_mean


def test_every_task_names_builders_that_exist_and_fit_its_family():
    from rwmu_rl.tasks.reach.config import ReachTaskConfig
    from rwmu_rl.tasks.registry import TASKS
    from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

    family = {"velocity": VelocityTaskConfig, "reach": ReachTaskConfig}
    for name, info in TASKS.items():
        task = info.resolve("task_config")()
        assert isinstance(task, family[info.kind]), name
        if info.kind == "velocity":
            assert task.robot == info.profile, name  # its rewards read the profile's layout
        world = info.resolve("world")("real", num_envs=1, seed=0)
        assert type(world).__name__.endswith("EnvConfig"), name


def test_behaviour_training_envs_and_recipes_come_from_the_registry():
    from rwmu_rl.behaviour.ppo import PPOConfig, training_env
    from rwmu_rl.envs.batched import QuadrupedEnvConfig
    from rwmu_rl.envs.domains import sim_domain
    from rwmu_rl.envs.velocity_env import VelocityEnvConfig, world_config
    from rwmu_rl.tasks.registry import TASKS

    for name, info in TASKS.items():
        env = training_env(BehaviourConfig.for_task(name, num_envs=2))
        assert env.get_observations()["policy"].shape == (2, info.obs_dim), name
        assert (env.num_actions, env.cfg.action_scale) == (info.num_actions, info.action_scale), name
    # The quadruped trains on the world it always trained on (the shipped tiers' recipe), the arm on Isaac Lab's
    # Franka reach agent with its time-outs spread.
    assert world_config("sim", num_envs=4, randomize=True, seed=1) == VelocityEnvConfig(
        env=QuadrupedEnvConfig(num_envs=4, domain=sim_domain(randomize=True), seed=1), seed=1)
    quadruped = BehaviourConfig.for_task("anymal-velocity")
    assert (quadruped.num_envs, quadruped.iterations, quadruped.penalty_start, quadruped.ppo) == (
        1024, 400, 0.1, PPOConfig(init_std=1.0))
    assert BehaviourConfig(task="reach-franka").resolved_ppo == PPOConfig(
        hidden_dims=(64, 64), init_std=1.0, num_learning_epochs=8, entropy_coef=0.001)
    arm = training_env(BehaviourConfig.for_task("reach-franka", num_envs=64))
    assert len(set(arm.episode_length_buf.tolist())) > 16


def test_eval_imagination_takes_a_policys_stored_imagination_settings(tmp_path):
    """--settings-from fills the options not given from the checkpoint's imagination settings; given ones win."""
    import json

    import torch

    from cli.eval import build_parser, resolve_imagination_options
    from rwmu_rl.errors import PolicyError

    stored = {"warmup": "cold", "exits": "head_and_rules", "push_interval": [48, 96], "obs_noise_form": "uniform",
              "domain": "sim", "ensemble_with": ["b.pt"], "uncertainty": "std-sum", "history": 8}
    ckpt = tmp_path / "p.pt"
    torch.save({"meta": json.dumps({"algorithm": "MOPO-PPO", "imagination": stored}), "actor": {}}, ckpt)
    parse = build_parser().parse_args
    base = ["imagination", "--world-model", "w.pt", "--dataset", "d@v1", "--policy", "x.pt"]
    args = parse([*base, "--settings-from", str(ckpt), "--warmup", "warm"])
    taken = resolve_imagination_options(args)
    assert (args.warmup, args.exits, args.push_interval, args.imagine_domain, args.ensemble_with, args.history) == (
        "warm", "head_and_rules", (48, 96), "sim", ("b.pt",), 8)
    assert "warmup" not in taken and taken["uncertainty"] == "std-sum"
    plain = parse(base)
    assert resolve_imagination_options(plain) == {}
    assert (plain.warmup, plain.exits, plain.push_interval, plain.history) == ("warm", "termination_head", (0, 0), 32)
    torch.save({"meta": json.dumps({"algorithm": "BC"}), "actor": {}}, ckpt)
    with pytest.raises(PolicyError, match="was not trained in imagination"):
        resolve_imagination_options(parse([*base, "--settings-from", str(ckpt)]))
