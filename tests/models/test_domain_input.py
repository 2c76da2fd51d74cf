"""A world model told which world a history comes from (``WorldModelConfig.domains``, ``--domain-input``)."""

import numpy as np
import pytest
import torch

from rwmu_data.dataset import Frames
from rwmu_data.windows import WindowConfig, WindowError, WindowSampler
from rwmu_models.checkpoint import load_checkpoint
from rwmu_models.config import TrainConfig
from rwmu_models.errors import ModelError
from rwmu_models.evaluate import termination_scores
from rwmu_models.train import build_trainer, train_world_model
from tests.models.systems import oscillator_frames
from tests.models.test_model import tiny_model, windows

M, N = 8, 4
SMALL = {"ensemble_size": 3, "gru_hidden": 32, "head_hidden": (32,)}
DOMAINS = ("sim", "real")


def small_config(**kw) -> TrainConfig:
    base = {"iterations": 300, "batch_size": 64, "history": M, "forecast": N, "lr": 3e-3, "val_windows": 256,
            "val_every": 100, "checkpoint_every": 100, "precision": "fp32", "loss": "mse", "feedback": "mean"}
    return TrainConfig(**{**base, **kw})


def two_worlds(sim_episodes: int = 12, real_episodes: int = 12, real_amplitude: float = 0.5) -> Frames:
    """Oscillators of stiffness 1 ("sim", amplitude 1) and 4 ("real", a smaller range, as an expert's logs): one
    gap that holds everywhere, seen on the real side only near the origin."""
    sim = oscillator_frames(num_episodes=sim_episodes, seed=0)
    real = oscillator_frames(num_episodes=real_episodes, seed=1, amplitude=real_amplitude, stiffness=4.0)
    cols = {k: np.concatenate([sim.columns[k], real.columns[k] + (sim_episodes if k == "episode_index" else 0)])
            for k in sim.columns}
    episodes = [{"episode_index": i, "length": 120, "domain": "sim" if i < sim_episodes else "real"}
                for i in range(sim_episodes + real_episodes)]
    return Frames(columns=cols, episodes=episodes)


def test_the_domain_is_a_one_hot_input_and_every_interface_takes_it():
    model = tiny_model(domains=DOMAINS)
    assert model.gru.input_size == 5 + 2 + 2 and model.domain_index("real") == 1
    s, a = windows(batch=6, length=10)
    per_row = torch.tensor([0, 1, 0, 1, 1, 0])
    mixed = model.forecast(s, a, history=6, domain=per_row)
    for d in (0, 1):
        rows = per_row == d
        alone = model.forecast(s[rows], a[rows], history=6, domain=d)
        torch.testing.assert_close(mixed["mean"][:, rows], alone["mean"], rtol=1e-5, atol=1e-6)
    sim, real = (model.forecast(s, a, history=6, domain=d)["mean"] for d in (0, 1))
    assert not torch.allclose(sim, real)  # the flag changes the prediction
    # Imagination as trained: warm up on M - 1 pairs, then every head on its own trajectory (step_heads) under the
    # logged actions gives the forecast's head means, one domain per row.
    hidden = model.warmup(s[:, :5], a[:, :5], domain=per_row).repeat(1, 4, 1)
    heads = s[:, 5].expand(4, -1, -1)
    for k in range(4):
        pred, hidden = model.step_heads(heads, a[:, 5 + k], hidden, domain=per_row)
        heads = pred["head_states"]
        torch.testing.assert_close(model.normalize_state(heads), mixed["mean"][:, :, k], rtol=1e-4, atol=1e-5)
    step = model.rollout(s[:, :6], a[:, :6], a[:, 6:9], domain=per_row)["state"]
    forced = model.teacher_forced(s[:, :6], a[:, :6], domain=per_row)["state"][:, -1]
    torch.testing.assert_close(step[:, 0], forced, rtol=1e-5, atol=1e-6)
    with pytest.raises(ModelError, match=r"reads the domain .*pass `domain` .*--imagine-domain"):
        model.forecast(s, a, history=6)
    with pytest.raises(ModelError, match=r"knows the domains \(sim, real\), not 'moon'"):
        model.domain_index("moon")
    with pytest.raises(ModelError, match="`domains` must be distinct"):
        tiny_model(domains=("sim", "sim"))


def test_windows_carry_each_episodes_domain_and_refuse_one_without():
    frames = two_worlds(sim_episodes=3, real_episodes=2)
    sampler = WindowSampler(frames, WindowConfig(history=M, forecast=N, batch_size=512, domains=DOMAINS))
    batch = sampler.sample()
    episode = frames.columns["episode_index"][batch["start"].numpy()]
    np.testing.assert_array_equal(batch["domain"].numpy(), (episode >= 3).astype(np.int64))
    assert set(batch["domain"].tolist()) == {0, 1}
    assert "domain" not in WindowSampler(frames, WindowConfig(history=M, forecast=N)).sample()
    frames.episodes[4] = {"episode_index": 4, "length": 120}
    with pytest.raises(WindowError, match=r"episode 4 has domain None, not one of \('sim', 'real'\).*--domain-input"):
        WindowSampler(frames, WindowConfig(history=M, forecast=N, domains=DOMAINS))


def test_init_adds_the_domain_input_at_zero_so_the_model_starts_as_the_checkpoint(tmp_path):
    frames = two_worlds(sim_episodes=3, real_episodes=2)
    base = train_world_model(frames, dict(SMALL), small_config(iterations=3, batch_size=8, val_windows=16),
                             out_dir=tmp_path / "base", progress=False)
    before = build_trainer(frames, dict(SMALL), small_config(batch_size=8), init=base.last).model
    tuned = build_trainer(frames, dict(SMALL) | {"domains": DOMAINS}, small_config(batch_size=8), init=base.last)
    w = tuned.model.gru.weight_ih_l0
    assert w.shape[1] == before.gru.weight_ih_l0.shape[1] + 2 and torch.all(w[:, -2:] == 0)
    assert tuned.lineage["init"]["domains_added"] == ["sim", "real"]
    s = torch.from_numpy(frames.columns["observation.state"][:40]).view(2, 20, -1)
    a = torch.from_numpy(frames.columns["action"][:40]).view(2, 20, -1)
    ref = before.forecast(s, a, history=M)["mean"]
    for d in (0, 1):
        torch.testing.assert_close(tuned.model.forecast(s, a, history=M, domain=d)["mean"], ref)
    # A domain model resumes and re-inits from itself; a domain model cannot become one without.
    run = train_world_model(frames, dict(SMALL) | {"domains": DOMAINS}, small_config(iterations=2, batch_size=8,
                            val_windows=16), out_dir=tmp_path / "dom", progress=False, init=base.last)
    assert load_checkpoint(run.last)["model_config"]["domains"] == ["sim", "real"]
    build_trainer(frames, dict(SMALL) | {"domains": DOMAINS}, small_config(batch_size=8), init=run.last)
    with pytest.raises(ModelError, match=r"--init .*model config differs .*domains: \['sim', 'real'\] -> \[\]"):
        build_trainer(frames, dict(SMALL), small_config(batch_size=8), init=run.last)


def _open_loop_error(model, frames: Frames, episodes: range, domain: int | None) -> float:
    """Mean |error| of 16-step open-loop forecasts from 8 history frames along the given episodes."""
    s = torch.from_numpy(frames.columns["observation.state"]).view(-1, 120, 2)[list(episodes)]
    a = torch.from_numpy(frames.columns["action"]).view(-1, 120, 1)[list(episodes)]
    errs = []
    with torch.no_grad():
        for lo in range(0, 96, 24):
            out = model.forecast(s[:, lo:lo + 24], a[:, lo:lo + 24], history=M, domain=domain)
            errs.append(float((model.denormalize_state(out["mean"].mean(0)) - s[:, lo + M:lo + 24]).abs().mean()))
    return float(np.mean(errs))


def test_one_model_learns_both_worlds_and_carries_the_gap_beyond_the_real_data():
    # Train on sim (k = 1, |x| <= 1) and real (k = 4, |x| <= 0.5) together. Told the domain, the model follows each
    # world; without the input it blends them. On real dynamics at twice the real data's amplitude (no such real
    # episode in training) the real flag still beats the sim flag: the gap carries past the data it was seen on.
    frames = two_worlds()
    told = build_trainer(frames, dict(SMALL) | {"domains": DOMAINS}, small_config(val_fraction=0.0))
    blind = build_trainer(frames, dict(SMALL), small_config(val_fraction=0.0))
    told.run(progress=False)
    blind.run(progress=False)
    sim, real = range(12), range(12, 24)
    err = {(w, d): _open_loop_error(told.model, frames, eps, d) for w, eps in (("sim", sim), ("real", real))
           for d in (0, 1)}
    blind_real = _open_loop_error(blind.model, frames, real, None)
    assert err["real", 1] < 0.6 * blind_real and err["sim", 0] < err["sim", 1]
    assert err["real", 1] < 0.5 * err["real", 0]
    far = oscillator_frames(num_episodes=6, seed=7, amplitude=1.0, stiffness=4.0)
    assert _open_loop_error(told.model, far, range(6), 1) < 0.7 * _open_loop_error(told.model, far, range(6), 0)


def test_termination_scores_read_each_windows_domain():
    frames = two_worlds(sim_episodes=2, real_episodes=2)
    frames.columns["next.done"][[119, 359]] = True  # a failure at the end of one sim and one real episode
    model = build_trainer(frames, dict(SMALL) | {"domains": DOMAINS}, small_config(batch_size=8)).model
    scores = termination_scores(model, frames, history=M, forecast=N)
    assert scores["failures"] == 2
