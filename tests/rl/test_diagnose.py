"""``rwmu-eval diagnose``: the open-loop and latent checks on a tiny dataset with logged falls, and the verdicts'
bars."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from rwmu_data.catalog import Catalog
from rwmu_data.dataset import read_frames
from rwmu_data.profile import load_profile
from rwmu_models.checkpoint import load_world_model, save_checkpoint
from rwmu_models.config import WorldModelConfig
from rwmu_models.model import WorldModel, normalization_stats
from rwmu_rl.diagnostics import verdicts
from rwmu_rl.diagnostics.open_loop import failed_windows, integrated_tilt, open_loop_report
from rwmu_rl.errors import PolicyError
from tests.rl.test_imagination import healthy_episode

pytestmark = pytest.mark.usefixtures("one_torch_thread")
M, H, FRAMES = 6, 8, 40
ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Six anymal_d episodes; 1, 3 and 5 end in a fall whose gravity tips over the last H frames."""
    root = tmp_path_factory.mktemp("diagnose")
    catalog = Catalog(root / "catalog")
    profile = load_profile("anymal_d")
    rng = np.random.default_rng(0)
    eps = []
    for i in range(6):
        ep = healthy_episode(profile, FRAMES, rng, first_row=i * FRAMES, failed=i % 2 == 1)
        if i % 2:
            angle = np.linspace(0.0, 1.0, H)  # rad: |g_xy| reaches sin(1) = 0.84 on the failure frame
            ep.data["observation.state"][-H:, 6:9] = np.stack([np.sin(angle), 0 * angle, -np.cos(angle)], 1)
        eps.append(ep)
    ref = catalog.create("falls", profile, eps, {"kind": "ingest", "sources": [], "parameters": {}, "seed": None})
    frames = read_frames(catalog.path(ref))
    torch.manual_seed(0)
    model = WorldModel(WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8, ensemble_size=3, gru_hidden=16,
                                        head_hidden=(16,)))
    model.set_normalization(normalization_stats(frames.columns))
    with torch.no_grad():  # "nothing changes", and the termination head always fires
        model.head_out.weight.zero_()
        model.head_out.bias.zero_()
        model.aux[-1].weight.zero_()
        model.aux[-1].bias.fill_(-20.0)
        model.aux[-1].bias[-1] = 20.0
    ckpt = root / "still.pt"
    save_checkpoint(ckpt, {"model_config": model.config.to_dict(), "model": model.state_dict(), "lineage": {}})
    return {"catalog": catalog, "ref": str(ref), "frames": frames, "ckpt": ckpt}


def test_failed_windows_end_on_the_tilted_failure_frames(world):
    s, a = failed_windows(world["frames"], M, H, episodes=10, tilt=0.3)
    assert s.shape == (3, M + H, 45) and a.shape == (3, M + H, 12)
    assert torch.allclose(s[:, -1, 6:8].norm(dim=-1), torch.full((3,), float(np.sin(1.0))), atol=1e-6)
    with pytest.raises(PolicyError, match="no failed episode of 14 frames that ends tilted"):
        failed_windows(world["frames"], M, H, episodes=10, tilt=0.9)


def test_integrated_tilt_turns_gravity_by_the_angular_velocity():
    w = torch.zeros(1, 50, 3)
    w[..., 1] = 1.0  # 1 rad/s pitch for 50 steps of 0.02 s: 1 rad
    tilt = integrated_tilt(torch.tensor([[0.0, 0.0, -1.0]]), w, 0.02)
    assert tilt[0, -1] == pytest.approx(np.sin(1.0), abs=0.02)


def test_a_model_that_holds_still_does_not_see_the_falls_coming(world):
    model, _ = load_world_model(world["ckpt"])
    report = open_loop_report(model, world["frames"], dt=0.02, history=M, horizon=H, episodes=10)
    assert report["episodes"] == 3 and len(report["true_tilt"]) == H
    assert report["true_tilt"][-1] == pytest.approx(np.sin(1.0), abs=1e-5)
    # It holds the last history frame's tilt (the fall starts after it): far below the true one.
    assert report["tilt_ratio"] < 0.2 and report["termination_at_fall"] == pytest.approx(1.0)
    verdict = verdicts.open_loop_verdict(report)
    assert not verdict.passed and "flattens" in verdict.line and str(verdict).startswith("FAIL  open-loop falls")


def test_the_verdicts_bars():
    row = {"start": "cold", "trajectory": "random head", "termination_calls": 0.6, "termination_false_alarms": 0.05}
    assert verdicts.kick_verdict({"falls": 31, "rows": [row]}).passed
    fooled = row | {"termination_calls": 0.9, "termination_false_alarms": 0.3}  # calls bought with false alarms
    assert not verdicts.kick_verdict({"falls": 31, "rows": [fooled, row | {"termination_calls": 0.2}]}).passed
    assert "--log-history" in verdicts.kick_verdict({"falls": 31, "rows": [row | {"termination_calls": 0.1}]}).line
    assert not verdicts.kick_verdict({"falls": 0, "rows": []}).passed
    ok = {"episodes": 5, "tilt_ratio": 0.8, "termination_at_fall": 0.7}
    assert verdicts.open_loop_verdict(ok).passed
    assert not verdicts.open_loop_verdict(ok | {"termination_at_fall": 0.2}).passed
    latent = {"data": 1.0, "policies": {"w": {"distance": {1: 1.0, 99: 1.2}}, "r": {"distance": {1: 3.0, 99: 2.5}}}}
    assert verdicts.latent_verdict(latent, "w", "r").passed
    latent["policies"]["r"]["distance"][99] = 1.5
    assert not verdicts.latent_verdict(latent, "w", "r").passed
    penalty = {"recipe": "authors", "lambda": 1.0, "reward_per_step": 0.0129, "penalty_per_step": 0.0369,
               "epistemic": 1.85, "uncertainty": "bstd-sum", "break_even_lambda": 0.3496}
    fails = verdicts.penalty_verdict(penalty)
    assert not fails.passed and "-0.024 per step" in fails.line and "learns to fall" in fails.line
    assert verdicts.penalty_verdict(penalty | {"lambda": 0.25}).passed  # 0.0129 - 0.25 * 0.0369 = +0.0037


def test_cli_prints_one_verdict_per_check_and_exits_1_on_a_failure(world, tmp_path, capsys):
    from cli.eval import main

    bc = ROOT / "results" / "anymal-velocity" / "bc.pt"
    out = tmp_path / "diagnose.json"
    code = main(["--catalog", str(world["catalog"].root), "diagnose", "--world-model", str(world["ckpt"]),
                 "--dataset", world["ref"], "--policy", str(bc), "--checks", "open-loop", "latent", "--history",
                 str(M), "--horizon", str(H), "--episodes", "8", "--latent-steps", "5", "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 1 and "FAIL  open-loop falls" in text and "latent distance" in text
    saved = json.loads(out.read_text())["models"][0]
    assert [v["check"] for v in saved["verdicts"]] == ["open-loop falls", "latent distance"]
    assert saved["latent"]["steps"] == [1, 5] and set(saved["latent"]["policies"]) == {"walker", "random:1.0"}
    # The penalty check: the walker in the recipe's imagination, at the lambda given.
    code = main(["--catalog", str(world["catalog"].root), "diagnose", "--world-model", str(world["ckpt"]),
                 "--dataset", world["ref"], "--policy", str(bc), "--checks", "penalty", "--recipe", "authors",
                 "--lambda", "0.5", "--episodes", "4", "--penalty-steps", "6", "--json", str(out)])
    text = capsys.readouterr().out
    assert "penalty: in the authors recipe's imagination" in text and " 0.5 x " in text
    report = json.loads(out.read_text())["models"][0]["penalty"]
    assert (report["lambda"], report["uncertainty"], report["steps"]) == (0.5, "bstd-sum", 6)
    assert (code == 0) == (report["reward_per_step"] > 0.5 * report["penalty_per_step"])
