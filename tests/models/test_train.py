"""Training: learns a known system, uncertainty off-distribution, checkpoints, exact resume, configs."""

import numpy as np
import pytest
import torch

from rwmu_models.checkpoint import load_checkpoint, load_world_model
from rwmu_models.config import TrainConfig
from rwmu_models.errors import ModelError
from rwmu_models.loss import _weighted_mean, forecast_loss
from rwmu_models.train import build_trainer, train_world_model
from tests.models.systems import oscillator_frames

M, N = 8, 4
SMALL = {"ensemble_size": 3, "gru_hidden": 32, "head_hidden": (32,)}


def small_config(**kw) -> TrainConfig:
    # NLL with mean feedback: these tests check the aleatoric std and the machinery; the default (mse) has its own.
    base = {"iterations": 300, "batch_size": 64, "history": M, "forecast": N, "lr": 3e-3, "val_windows": 256,
            "val_every": 100, "checkpoint_every": 100, "precision": "fp32", "loss": "nll", "feedback": "mean"}
    return TrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def trained():
    """A small RWM-U trained for 300 steps (about 3 s) on the oscillator, amplitude ~1."""
    trainer = build_trainer(oscillator_frames(), dict(SMALL), small_config())
    trainer.run(progress=False)
    return trainer


def test_the_default_mse_loss_learns_the_oscillator_too():
    assert (TrainConfig().loss, TrainConfig().feedback) == ("mse", "sample")  # the authors', best measured here
    trainer = build_trainer(oscillator_frames(), dict(SMALL), small_config(loss="mse", feedback="sample"))
    trainer.run(progress=False)
    vb, model = trainer.val_batch, trainer.model
    states, actions = vb["observation.state"], vb["action"]
    with torch.no_grad():
        roll = model.rollout(states[:, :M], actions[:, :M], actions[:, M:M + N - 1])
    model_mse = float((roll["state"] - states[:, M:]).square().mean())
    constant_mse = float((states[:, M - 1:M] - states[:, M:]).square().mean())
    assert model_mse < 0.1 * constant_mse, (model_mse, constant_mse)


def test_learns_damped_oscillator_far_below_constant_state_baseline(trained):
    vb, model = trained.val_batch, trained.model
    states, actions = vb["observation.state"], vb["action"]
    with torch.no_grad():  # imagination-style rollout (ensemble mean fed back) over the N forecast frames
        roll = model.rollout(states[:, :M], actions[:, :M], actions[:, M:M + N - 1])
    truth = states[:, M:]
    model_mse = float((roll["state"] - truth).square().mean())
    constant_mse = float((states[:, M - 1:M] - truth).square().mean())  # "nothing moves" baseline
    assert model_mse < 0.05 * constant_mse, (model_mse, constant_mse)
    assert trained.metrics["rel_l1"] < 0.1


def test_epistemic_uncertainty_grows_off_distribution(trained):
    model = trained.model
    inside = oscillator_frames(num_episodes=4, length=20, seed=11)
    outside = oscillator_frames(num_episodes=4, length=20, seed=12, amplitude=6.0)  # 6x the training range

    def mean_epistemic(frames):
        s = torch.from_numpy(frames.columns["observation.state"]).view(4, 20, 2)
        a = torch.from_numpy(frames.columns["action"]).view(4, 20, 1)
        with torch.no_grad():
            return float(model.rollout(s[:, :M], a[:, :M], a[:, M:M + 3])["epistemic"].mean())

    u_in, u_out = mean_epistemic(inside), mean_epistemic(outside)
    assert u_out > 10 * u_in, (u_in, u_out)


def test_bootstrap_weighted_mean_by_hand():
    per_sample = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])  # (B=2, batch=3)
    weights = torch.tensor([[2.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    # head 0: (2*1 + 1*3) / 3 = 5/3; head 1: 5 / 1 = 5; mean over heads = (5/3 + 5) / 2 = 10/3
    assert float(_weighted_mean(per_sample, weights)) == pytest.approx(10 / 3)
    assert float(_weighted_mean(per_sample, None)) == pytest.approx(3.5)


@pytest.mark.parametrize(("loss", "feedback", "bootstrap", "precision"), [
    ("nll", "sample", True, "fp32"), ("mse", "sample", False, "fp32"), ("nll", "mean", True, "bf16")])
def test_every_loss_and_feedback_variant_steps_and_lowers_loss(loss, feedback, bootstrap, precision):
    cfg = small_config(iterations=40, loss=loss, feedback=feedback, bootstrap=bootstrap, precision=precision)
    trainer = build_trainer(oscillator_frames(num_episodes=4), dict(SMALL), cfg)
    first = trainer.train_step()
    for _ in range(39):
        last = trainer.train_step()
    assert np.isfinite(last["loss"]) and last["mse"] < first["mse"]


def test_termination_head_sees_failures_at_window_ends():
    """Episodes that fail when x > 0.8: the last window transition is a positive target, so loss falls."""
    frames = oscillator_frames(num_episodes=8, length=60)
    cols = frames.columns
    # Truncate each episode at the first x > 0.8 and mark that frame as the failure.
    keep, done = [], []
    for e in range(8):
        rows = np.flatnonzero(cols["episode_index"] == e)
        hit = np.flatnonzero(cols["observation.state"][rows, 0] > 0.8)
        end = hit[0] + 1 if len(hit) and hit[0] + 1 >= M + N else len(rows)
        keep.extend(rows[:end])
        d = np.zeros(end, dtype=bool)
        d[-1] = end < len(rows)
        done.extend(d)
    keep = np.asarray(keep)
    frames.columns = {k: v[keep] for k, v in cols.items()}
    frames.columns["next.done"] = np.asarray(done)
    frames._bounds = None
    assert frames.columns["next.done"].sum() >= 2
    trainer = build_trainer(frames, dict(SMALL), small_config(iterations=1, val_fraction=0.0))
    batch = trainer.train_sampler.sample(256, generator=torch.Generator().manual_seed(0))
    assert batch["next.done"][:, -1].any() and not batch["next.done"][:, :-1].any()
    _, metrics = forecast_loss(trainer.model, batch, trainer.config)
    assert metrics["termination"] > 0


def test_checkpoint_round_trip_with_weights_only(tmp_path, trained):
    trained.out_dir = tmp_path
    path = trained.save("last.pt")
    raw = torch.load(path, weights_only=True)  # data only, no pickled code
    assert raw["format"] == "rwmu-world-model/1" and raw["iteration"] == 300
    model, ckpt = load_world_model(path)
    assert ckpt["model_config"]["ensemble_size"] == 3 and ckpt["lineage"]["train_episodes"]
    assert ckpt["train_config"]["loss"] == "nll" and ckpt["model_config"]["uncertainty"]["stat"] == "var"
    s = torch.randn(5, M, 2)
    a = torch.randn(5, M + 2, 1)
    with torch.no_grad():
        ours = trained.model.eval().rollout(s, a[:, :M], a[:, M:])
        theirs = model.rollout(s, a[:, :M], a[:, M:])
    for k in ours:
        assert torch.equal(ours[k], theirs[k]), k
    assert (tmp_path / "run.json").exists()
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary file was renamed


def test_damaged_or_foreign_checkpoint_is_a_user_error(tmp_path):
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match="is not a readable checkpoint"):
        load_checkpoint(tmp_path / "bad.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ModelError, match="not an rwmu world-model checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(ModelError, match="no checkpoint at"):
        load_checkpoint(tmp_path / "missing.pt")


@pytest.mark.parametrize("feedback", ["mean", "sample"])
def test_resume_equals_uninterrupted_run(tmp_path, feedback):
    frames = oscillator_frames(num_episodes=4)
    cfg = {"iterations": 6, "val_every": 3, "checkpoint_every": 3, "batch_size": 16, "val_windows": 32,
           "feedback": feedback}
    whole = train_world_model(frames, dict(SMALL), small_config(**cfg), out_dir=tmp_path / "whole", progress=False)
    train_world_model(frames, dict(SMALL), small_config(**{**cfg, "iterations": 3}), out_dir=tmp_path / "cut",
                      progress=False)
    resumed = train_world_model(frames, dict(SMALL), small_config(**cfg), out_dir=tmp_path / "cut", resume=True,
                                progress=False)
    a, b = load_checkpoint(whole.last), load_checkpoint(resumed.last)
    assert a["iteration"] == b["iteration"] == 6
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert torch.equal(a["rng"]["sample"], b["rng"]["sample"]) and torch.equal(a["rng"]["noise"], b["rng"]["noise"])
    assert whole.metrics == resumed.metrics


def test_resume_refuses_other_config_or_missing_run(tmp_path):
    frames = oscillator_frames(num_episodes=4)
    cfg = small_config(iterations=2, batch_size=8, val_windows=16)
    train_world_model(frames, dict(SMALL), cfg, out_dir=tmp_path, progress=False)
    with pytest.raises(ModelError, match="already holds a run"):
        train_world_model(frames, dict(SMALL), cfg, out_dir=tmp_path, progress=False)
    with pytest.raises(ModelError, match=r"different training config \(lr: 0.003 -> 0.01\)"):
        train_world_model(frames, dict(SMALL), small_config(iterations=2, batch_size=8, val_windows=16, lr=0.01),
                          out_dir=tmp_path, resume=True, progress=False)
    with pytest.raises(ModelError, match="no .*last.pt to continue from"):
        train_world_model(frames, dict(SMALL), cfg, out_dir=tmp_path / "new", resume=True, progress=False)


def test_init_fine_tunes_from_a_checkpoint_with_another_forecast(tmp_path):
    frames = oscillator_frames(num_episodes=4)
    base = train_world_model(frames, dict(SMALL), small_config(iterations=3, batch_size=8, val_windows=16),
                             out_dir=tmp_path / "base", progress=False)
    start = load_checkpoint(base.last)
    # Before a step the new run's model is the checkpoint's, normalisation included, whatever its forecast.
    tuned = build_trainer(frames, dict(SMALL), small_config(batch_size=8, val_windows=16, forecast=6), init=base.last)
    got = tuned.model.state_dict()
    for k in start["model"]:
        assert torch.equal(start["model"][k], got[k]), k
    init = tuned.lineage["init"]
    assert init["checkpoint"] == str(base.last.resolve()) and init["iterations"] == 3 and init["forecast"] == N
    assert tuned.iteration == 0 and tuned.config.forecast == 6
    # Training on from it moves the weights; a checkpoint of another model config is refused by name.
    more = train_world_model(frames, dict(SMALL), small_config(iterations=2, batch_size=8, val_windows=16, forecast=6),
                             out_dir=tmp_path / "f6b", progress=False, init=base.last)
    after = load_checkpoint(more.last)
    assert after["lineage"]["init"]["checkpoint"] == str(base.last.resolve())
    assert not torch.equal(after["model"]["gru.weight_hh_l0"], start["model"]["gru.weight_hh_l0"])
    with pytest.raises(ModelError, match=r"--init .*model config differs .*ensemble_size: 3 -> 2"):
        train_world_model(frames, dict(SMALL) | {"ensemble_size": 2}, small_config(iterations=1, batch_size=8),
                          out_dir=tmp_path / "bad", progress=False, init=base.last)


def test_presets_and_validation():
    paper = TrainConfig.preset("paper")
    assert (paper.batch_size, paper.lr, paper.weight_decay, paper.iterations) == (1024, 1e-4, 1e-5, 2500)
    assert (paper.history, paper.forecast, paper.decay, paper.grad_clip) == (32, 8, 1.0, 1.0)
    cpu = TrainConfig.preset("cpu", iterations=4000)
    assert cpu.iterations == 4000 and cpu.lr_schedule == "cosine" and cpu.effective_warmup == 200
    assert cpu.lr_at(0) == pytest.approx(cpu.lr / 200)  # linear warm-up: (0 + 1) / 200
    assert cpu.lr_at(200) == pytest.approx(cpu.lr)  # warm-up done, cosine starts at the peak
    assert cpu.lr_at(4000) == pytest.approx(cpu.lr * 0.1)  # cosine ends at lr_final_fraction
    assert TrainConfig.preset("cpu", iterations=100).effective_warmup == 10  # a short run warms up for a tenth
    with pytest.raises(ModelError, match="unknown training preset 'gpu'; presets: paper, cpu"):
        TrainConfig.preset("gpu")
    with pytest.raises(ModelError, match="`loss` must be one of 'nll', 'mse', got 'l1'"):
        TrainConfig(loss="l1")
    assert TrainConfig(precision="fp32").resolved_precision() == "fp32"
