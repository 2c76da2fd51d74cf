"""The kick test (``rwmu-eval world-model --kick``): which falls count, and what a model that always or never
fires calls."""

from pathlib import Path

import pytest
import torch

from rwmu_models.checkpoint import save_checkpoint
from rwmu_models.config import WorldModelConfig
from rwmu_models.model import WorldModel
from rwmu_rl.diagnostics.kick import KickConfig, KickRuns, format_kick, kick_report, true_runs
from rwmu_rl.errors import PolicyError

BC = Path(__file__).parents[2] / "results" / "anymal-velocity" / "bc.pt"


def test_a_fall_counts_when_only_the_kicked_run_ends_in_the_window():
    # 3 envs, 10 frames, first kicked target 4, window to frame 8.
    alive = torch.ones(3, 10, dtype=torch.bool)
    kicked = alive.clone()
    kicked[0, 6:] = False  # env 0 falls: frames 4 and 5 still run, 5 is its last
    plain = alive.clone()
    plain[2, 7:] = False  # env 2's plain run ends too: not the kick's fall
    kicked[2, 7:] = False
    z = torch.zeros(3, 10, 1)
    runs = KickRuns(z, z, plain, z, z, kicked, first=4, end=8)
    assert runs.fell.tolist() == [True, False, False]
    assert runs.last.tolist() == [5, 0, 0]
    assert runs.identical_before_kick == 0.0


def fixed_model(termination_logit: float) -> WorldModel:
    """A tiny anymal_d-wide model whose heads predict no change and whose termination head always says p."""
    torch.manual_seed(0)
    model = WorldModel(WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8, ensemble_size=2,
                                        gru_hidden=8, head_hidden=(8,)))
    with torch.no_grad():
        model.head_out.weight.zero_()
        model.head_out.bias.zero_()
        model.aux[-1].weight.zero_()
        model.aux[-1].bias.fill_(-20.0)
        model.aux[-1].bias[-1] = termination_logit
    return model.eval()


@pytest.fixture(scope="module")
def runs():
    config = KickConfig(policy=str(BC), domain="sim", episodes=16, kick=3.0, length=10, window=25)
    return config, true_runs(config)


def test_true_runs_are_identical_before_the_kick_and_some_fall(runs):
    config, r = runs
    assert r.identical_before_kick == 0.0  # same seed, same walk to the bit
    assert r.plain_states.shape == (16, config.at + config.window + 5, 45)
    assert 0 < int(r.fell.sum()) < 16


@pytest.mark.parametrize("logit, expected", [(20.0, 1.0), (-20.0, 0.0)])
def test_a_model_that_always_or_never_fires_calls_all_or_none(runs, logit, expected):
    config, r = runs
    report = kick_report(fixed_model(logit), r, config)
    assert report["falls"] == int(r.fell.sum()) and len(report["rows"]) == 4
    assert {(row["start"], row["trajectory"]) for row in report["rows"]} == {
        (s, t) for s in ("warm", "cold") for t in ("ensemble mean", "random head")}
    for row in report["rows"]:
        assert row["termination_calls"] == expected and row["termination_false_alarms"] == expected
        assert [c["calls"] for c in row["curve"]] == [expected] * len(config.thresholds)
        assert row["either_calls"] >= row["termination_calls"]
    # The model holds the standing state still: the tilt rule never fires on it.
    assert all(row["rule_calls"] == 0.0 for row in report["rows"])
    text = format_kick(report, config)
    assert "termination head" in text and f"{report['falls']} of 16 robots fell" in text


def test_kick_config_errors_name_the_field(tmp_path):
    with pytest.raises(PolicyError, match="legged task"):
        KickConfig(policy=str(BC), task="reach-franka")
    with pytest.raises(PolicyError, match="`at` must be an integer above `history`"):
        KickConfig(policy=str(BC), at=10)
    with pytest.raises(PolicyError, match="no such file"):
        KickConfig(policy=str(tmp_path / "missing.pt"))


def test_cli_prints_both_start_modes_and_saves_json(tmp_path, capsys):
    from cli.eval import main

    ckpt = tmp_path / "wm.pt"
    model = fixed_model(20.0)
    save_checkpoint(ckpt, {"model_config": model.config.to_dict(), "model": model.state_dict(), "lineage": {}})
    out = tmp_path / "kick.json"
    assert main(["world-model", "--world-model", str(ckpt), str(ckpt), "--kick", str(BC), "--kick-domain", "sim",
                 "--kick-episodes", "8", "--kick-std", "3.0", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.count("warm   ensemble mean") == 4 and text.count("cold   random head") == 4  # table, curve x 2
    import json

    saved = json.loads(out.read_text())
    assert len(saved["models"]) == 2 and saved["config"]["kick"] == 3.0


def test_the_failure_rule_is_refused_where_a_task_has_no_failures():
    from rwmu_rl.behaviour.evaluate import evaluate_policy
    from rwmu_rl.collect.config import CollectConfig, CollectError

    arm = Path(__file__).parents[2] / "rwmu_rl" / "behaviour" / "checkpoints" / "reach-franka" / "policy_00000.pt"
    with pytest.raises(PolicyError, match="has no failures"):
        evaluate_policy(arm, "sim", episodes=1, steps=1, failure_rule="thigh")
    with pytest.raises(CollectError, match="has no failures"):
        CollectConfig(task="reach-franka", tier="random", domain="sim", transitions=10, policies=[str(arm)],
                      failure_rule="thigh")
    assert CollectConfig(tier="random", domain="sim", transitions=10, policies=[str(BC)],
                         failure_rule="thigh").log_metadata()["failure_rule"] == "thigh"
