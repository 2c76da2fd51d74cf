"""Every task through the whole pipeline at a tiny budget, as a user runs it: collect (with a real robot's habits) ->
ingest -> world model -> MOPO-PPO and MOPO (SAC) in imagination, BC and CQL on the data -> the gate -> score on the
MuJoCo "real" robot."""

import json

import pytest

from cli.data import main as data_main
from cli.eval import main as eval_main
from cli.train import main as train_main
from rwmu_rl.behaviour.ppo import BehaviourConfig, load_policy, train_behaviour
from rwmu_rl.tasks.registry import TASKS


@pytest.mark.parametrize("task", ["anymal-velocity", "g1-velocity", "reach-franka"])
def test_collect_to_imagination_policy_to_real_score(task, tmp_path, monkeypatch):
    monkeypatch.setenv("RWMU_CATALOG", str(tmp_path / "catalog"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.chdir(tmp_path)
    info = TASKS[task]
    train_behaviour(BehaviourConfig(task=task, num_envs=2, iterations=0), tmp_path / "behaviour")
    behaviour = str(tmp_path / "behaviour" / "policy_00000.pt")
    assert data_main(["collect", "--task", task, "--tier", "random", "--domain", "real", "--transitions", "240",
                      "--num-envs", "2", "--policy", behaviour, "--out", "logs", "--ingest", "data",
                      "--min-frames", "20"]) == 0
    assert train_main(["world-model", "--dataset", "data@v1", "--iterations", "3", "--batch-size", "8",
                       "--history", "8", "--out", "wm"]) == 0
    assert train_main(["policy", "--algo", "mopo-ppo", "--world-model", "wm/best.pt", "--dataset", "data@v1",
                       "--iterations", "2", "--num-envs", "8", "--steps-per-env", "5", "--history", "8",
                       "--out", "ppo"]) == 0
    policy = load_policy(tmp_path / "ppo" / "policy.pt")
    assert policy.meta["task"] == task and policy.meta["action_scale"] == info.action_scale
    assert (policy.meta["obs_dim"], policy.meta["num_actions"]) == (info.obs_dim, info.num_actions)
    assert train_main(["policy", "--algo", "bc", "--dataset", "data@v1", "--gradient-steps", "5", "--out", "bc"]) == 0
    assert train_main(["policy", "--algo", "cql", "--dataset", "data@v1", "--gradient-steps", "3", "--batch-size", "8",
                       "--out", "cql"]) == 0
    assert train_main(["policy", "--algo", "mopo", "--world-model", "wm/best.pt", "--dataset", "data@v1",
                       "--iterations", "2", "--num-envs", "4", "--steps-per-env", "4", "--history", "8",
                       "--rollout-length", "2", "--out", "mopo"]) == 0
    for run in ("bc", "cql", "mopo"):  # the dataset learners and SAC in imagination read the same registry
        learned = load_policy(tmp_path / run / "policy.pt")
        assert (learned.meta["task"], learned.meta["action_scale"], learned.meta["obs_dim"]) == \
            (task, info.action_scale, info.obs_dim), run
    assert eval_main(["imagination", "--world-model", "wm/best.pt", "--dataset", "data@v1", "--policy",
                      "ppo/policy.pt", "--episodes", "4", "--steps", "10", "--history", "8", "--json", "gate.json",
                      "--compare", "real", "--true-episodes", "2"]) == 0
    gate = json.loads((tmp_path / "gate.json").read_text())["policies"][0]
    assert 0.0 <= gate["failure_rate"] <= 1.0 and gate["epistemic"] > 0
    assert gate["true"]["domain"] == "real" and 0.0 <= gate["true"]["failure_rate"] <= 1.0
    assert eval_main(["policy", "--domain", "real", "--policy", "mopo/policy.pt", "--episodes", "2",
                      "--out", "score_sac.json"]) == 0  # a SAC checkpoint finds its task's robot by itself
    assert eval_main(["policy", "--domain", "real", "--policy", "ppo/policy.pt", "--episodes", "2",
                      "--out", "score.json"]) == 0
    score = json.loads((tmp_path / "score.json").read_text())
    assert score["domain"] == "real" and score["episodes"] == 2
    if info.kind == "reach":  # the arm has no failures; its score says how far from the target it ends
        assert gate["failure_rate"] == 0.0 and score["final_position_error_m"] > 0
    else:
        assert 0.0 <= score["failure_rate"] <= 1.0 and score["mean_length_s"] > 0
